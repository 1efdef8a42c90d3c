"""``spmctl sweep``: Monte Carlo studies (yield, sensitivity, geometry) over built devices, one
twin session per task, on a Dask cluster (a ``LocalCluster`` of this machine by default).

``spec`` reads and checks SPEC.toml; ``plan`` turns it into tasks with their seeds; ``tasks``
is what a worker runs; ``runner`` drives Dask; ``store`` keeps the rows (resumable);
``report`` turns the table into yield curves, sensitivity tables and figures.

The names below are imported when first used: a worker imports only ``spmctl.sweep.tasks``
and what a session needs, not the report's matplotlib and pandas (~1.5 CPU s per worker).
"""

from importlib import import_module

__all__ = ["Plan", "ResultStore", "SweepRun", "SweepSpec", "load_spec", "plan_sweep",
           "read_results", "run_sweep", "spec_from_dict", "write_sweep_report"]

_HOME = {"Plan": "plan", "plan_sweep": "plan", "write_sweep_report": "report",
         "SweepRun": "runner", "run_sweep": "runner", "SweepSpec": "spec", "load_spec": "spec",
         "spec_from_dict": "spec", "ResultStore": "store", "read_results": "store"}


def __getattr__(name: str):
    if name in _HOME:
        return getattr(import_module(f"spmctl.sweep.{_HOME[name]}"), name)
    raise AttributeError(f"module 'spmctl.sweep' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(__all__)
