"""``spmctl sweep``: Monte Carlo studies (yield, sensitivity, geometry) over built devices, one
twin session per task, on a Dask cluster (a ``LocalCluster`` of this machine by default).

``spec`` reads and checks SPEC.toml; ``plan`` turns it into tasks with their seeds; ``tasks``
is what a worker runs; ``runner`` drives Dask; ``store`` keeps the rows (resumable);
``report`` turns the table into yield curves, sensitivity tables and figures.
"""

from spmctl.sweep.plan import Plan, plan_sweep
from spmctl.sweep.report import write_sweep_report
from spmctl.sweep.runner import SweepRun, run_sweep
from spmctl.sweep.spec import SweepSpec, load_spec, spec_from_dict
from spmctl.sweep.store import ResultStore, read_results

__all__ = ["SweepSpec", "load_spec", "spec_from_dict", "Plan", "plan_sweep", "ResultStore",
           "read_results", "SweepRun", "run_sweep", "write_sweep_report"]
