"""Running a sweep: in this process, on a ``LocalCluster`` of this machine, or on an existing
Dask cluster (``tcp://HOST:8786``).

Every task is submitted with a key of its own and its inputs only (a ``SessionTask`` carries its
twin settings and seed), so a task gives the same rows on any worker. A ``spmctl+cal`` session
depends on its build's calibration future; Dask runs the calibration first, wherever it likes.
The client writes each row when its future completes, so a worker that dies takes no row with
it: the scheduler re-runs its tasks elsewhere (``retries`` and the scheduler's
``allowed-failures``), and the store ignores a row it already holds.
"""

from __future__ import annotations

from dataclasses import dataclass

from spmctl.config import usable_cores
from spmctl.errors import ConfigError, Interrupted
from spmctl.host.session import stop_requested
from spmctl.sweep.store import ResultStore
from spmctl.sweep.tasks import run_calibration_task, run_session_task

__all__ = ["LOCAL_CLUSTER_CONFIG", "SweepRun", "local_workers", "run_sweep"]

RETRIES = 3
"""Attempts Dask gives a task beyond the first (tasks themselves never raise)."""

LOCAL_CLUSTER_CONFIG = {
    # the workers' statistical profiler (the dashboard's profile page) walks the running
    # task's stack every 10 ms: a session's stack is ~40 frames deep, and this cost it
    # 9-18 % of its CPU (one 6 s YPRT session on a 1-worker cluster, on and off alternated)
    "distributed.worker.profile.enabled": False,
    # the scheduler's and nannies' housekeeping, in this process: 20 ms event-loop ticks, a
    # 0.5 s system monitor (disk and network counters), 0.1 s memory polls of each worker;
    # ~7 % of a core taken from the workers on a 2-core machine, ~1 % at these intervals
    "distributed.admin.tick.interval": "1s",
    "distributed.admin.system-monitor.interval": "5s",
    "distributed.admin.system-monitor.disk": False,
    "distributed.worker.memory.monitor-interval": "1s",
}
"""Dask settings of the ``LocalCluster`` a sweep starts (a cluster started by hand keeps its
own: set them there with ``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False`` and so on).
None of them changes what a task computes."""


@dataclass
class SweepRun:
    """What a sweep did: rows written now, rows already there (resume), failures, where."""

    written: int
    resumed: int
    failed: int
    planned: int
    scheduler: str
    dashboard: str | None
    workers: int
    dashboard_note: str = ""  # why the dashboard's page does not load, if it does not


def local_workers() -> int:
    """One worker per core of this machine."""
    return usable_cores()


def _in_process(store: ResultStore, sessions, progress) -> int:
    cal_needed = {s.calibration for s in sessions if s.calibration}
    failed = 0
    for cal in store.plan.calibrations:
        if cal.key in cal_needed and cal.key not in store.calibrations:
            res = run_calibration_task(cal)
            _stop_if_signalled()
            store.add_calibration(res)
            store.add_timing(res)
    for task in sessions:
        res = run_session_task(task, store.calibrations.get(task.calibration))
        _stop_if_signalled()
        failed += _take(store, res, progress)
    return failed


def _stop_if_signalled() -> None:
    """A stop signal during a task in this process stopped its session, which returned
    ``interrupted``: that is no measurement, so it is not stored (``--resume`` runs it again),
    and the sweep stops."""
    name = stop_requested()
    if name is not None:
        raise Interrupted(name)


def _take(store: ResultStore, res: dict, progress) -> int:
    new = store.add_rows(res["rows"])
    store.add_timing(res)
    if progress and new:
        progress(len(store.done), res)
    return sum(1 for r in res["rows"] if r["status"] != "ok") if new else 0


def _dashboard(client) -> tuple[str | None, str]:
    """The scheduler's dashboard address and, if its page does not load from here, why. The
    scheduler serves HTTP either way; the dashboard's pages need bokeh >= 3.1 on the
    scheduler's side (the ``sweep`` extra; without it the page only says so) and a scheduler
    not started with ``--no-dashboard`` (then it answers 404)."""
    import urllib.error
    import urllib.request

    if "dashboard" not in client.scheduler_info().get("services", {}):
        return None, "the scheduler serves none"
    link = client.dashboard_link
    try:
        with urllib.request.urlopen(link, timeout=5) as page:
            body = page.read(4096)
    except urllib.error.HTTPError as exc:
        return link, (f"its page answers HTTP {exc.code}: the scheduler was started with "
                      f"--no-dashboard")
    except (OSError, ValueError) as exc:
        return link, f"its page does not answer from here ({' '.join(str(exc).split())})"
    if b"needs bokeh" in body:
        return link, ("its page only says that Dask needs bokeh >= 3.1 on the scheduler: "
                      "pip install 'spmctl[sweep]'")
    return link, ""


def _client(scheduler: str | None, workers: int):
    try:
        from distributed import Client, LocalCluster
    except ImportError:  # pragma: no cover - declared in pyproject
        raise ConfigError("spmctl sweep needs dask.distributed: pip install "
                          "'dask[distributed]'") from None
    if scheduler:
        try:
            return Client(scheduler, timeout="10s"), None
        except (OSError, TimeoutError, ValueError) as exc:
            raise ConfigError(f"cannot reach the Dask scheduler at {scheduler}: "
                              f"{' '.join(str(exc).split())}") from None
    import dask

    with dask.config.set(LOCAL_CLUSTER_CONFIG):  # read as the cluster's servers start
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=":0", host="127.0.0.1")
    return Client(cluster), cluster


def run_sweep(store: ResultStore, *, scheduler: str | None = None, workers: int | None = None,
              progress=None, on_start=None) -> SweepRun:
    """Run the tasks the store still lacks.

    ``workers=0`` runs them in this process, one after the other (no Dask); otherwise on
    ``scheduler`` or on a new ``LocalCluster`` of ``workers`` processes (default one per core).
    ``progress(rows_done, result)`` follows every new result (``result["rows"]``,
    ``["worker"]``, ``["elapsed_s"]``); ``on_start(scheduler, dashboard, workers, client,
    note)`` is called once the cluster is up (``note``: why the dashboard's page does not
    load, or "").
    """
    planned = len(store.plan.row_keys)
    resumed = len(store.done)
    sessions = store.pending_sessions()
    before = len(store.done)
    if workers == 0 and not scheduler:
        if on_start:
            on_start("in-process", None, 1, None, "")
        failed = _in_process(store, sessions, progress)
        return SweepRun(len(store.done) - before, resumed, failed, planned, "in-process",
                        None, 1)
    n = workers or local_workers()
    client, cluster = _client(scheduler, n)
    try:
        from distributed import as_completed

        address = client.scheduler.address
        client.run(_warm_up)
        info = client.scheduler_info()
        dashboard, note = _dashboard(client)
        n_workers = len(info.get("workers", {})) or n
        if on_start:
            on_start(address, dashboard, n_workers, client, note)
        failed = _on_cluster(client, store, sessions, progress, as_completed)
        return SweepRun(len(store.done) - before, resumed, failed, planned, address,
                        dashboard, n_workers, note)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


def _warm_up() -> None:
    """Import the session code on a worker before the first task (not counted as a task),
    the parts a session imports when it first runs included."""
    import spmctl.analysis.external  # noqa: F401
    import spmctl.calibration  # noqa: F401
    import spmctl.device.board_runtime  # noqa: F401
    import spmctl.device.emulator  # noqa: F401
    import spmctl.host.hosted  # noqa: F401
    import spmctl.host.session  # noqa: F401
    import spmctl.sweep.tasks  # noqa: F401


def _on_cluster(client, store: ResultStore, sessions, progress, as_completed) -> int:
    digest = store.plan.spec.digest()
    cal_futures = {}
    futures = []
    needed = {s.calibration for s in sessions if s.calibration}
    for cal in store.plan.calibrations:
        if cal.key not in needed:
            continue
        if cal.key in store.calibrations:
            cal_futures[cal.key] = client.scatter(store.calibrations[cal.key], hash=False)
        else:
            fut = client.submit(run_calibration_task, cal, key=f"{digest}-{cal.key}",
                                retries=RETRIES, pure=False)
            cal_futures[cal.key] = fut
            futures.append(fut)
    for task in sessions:
        dep = cal_futures.get(task.calibration) if task.calibration else None
        futures.append(client.submit(run_session_task, task, dep, key=f"{digest}-{task.key}",
                                     retries=RETRIES, pure=False))
    failed = 0
    for fut in as_completed(futures):
        res = fut.result()
        if "rows" in res:
            failed += _take(store, res, progress)
        else:
            store.add_calibration(res)
            store.add_timing(res)
        fut.release()
    return failed
