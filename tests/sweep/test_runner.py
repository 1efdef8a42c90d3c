"""The sweep's acceptance: one table wherever it runs (in this process, on a LocalCluster of 2
workers, on a cluster started by hand with ``dask scheduler`` + 2 ``dask worker``), resumable,
and complete when a worker is killed mid-sweep. Sessions are short (0.5 s trials, a 3 s
calibration sweep) so the whole file costs little CI time."""

import importlib.util
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request

import pandas as pd
import pytest

from spmctl.errors import ConfigError
from spmctl.sweep import ResultStore, plan_sweep, read_results, run_sweep, spec_from_dict

distributed = pytest.importorskip("distributed")

SPEC = {
    "name": "tiny", "seed": 7, "builds": 2, "preset": "thesis", "trials": ["YPRT"],
    "modes": ["external-closed"], "firmwares": ["spmctl", "spmctl+cal"],
    "duration_s": 0.5, "calibration_duration_s": 3.0,
    # beta = 170 deg cannot be built: its tasks raise, and must be recorded, not fatal; a
    # controller gain travels with every task to whichever worker runs it
    "vary": {"mechanism.beta_deg": [100.0, 170.0], "control.kd": [0.2]},
}


@pytest.fixture(scope="module")
def plan():
    return plan_sweep(spec_from_dict(SPEC))


def _sweep(plan, out, **kw):
    with ResultStore(out, plan, resume=kw.pop("resume", False),
                     parquet=kw.pop("parquet", False)) as store:
        run = run_sweep(store, **kw)
    return run, read_results(out, plan)


@pytest.fixture(scope="module")
def baseline(plan, tmp_path_factory):
    """In this process; interrupted after the first rows, then resumed (with a duplicated row
    and a torn last line in the file, as a crash could leave them); the Parquet copy of the
    table holds what the journal held at each stop."""
    out = tmp_path_factory.mktemp("inproc")

    class Stop(Exception):
        pass

    def stop_after_3(done, res):
        if done >= 3:
            raise Stop

    with pytest.raises(Stop):
        _sweep(plan, out, workers=0, progress=stop_after_3, parquet=True)
    lines = (out / "results.csv").read_text().splitlines(keepends=True)
    assert len(lines) == 1 + 3
    pd.testing.assert_frame_equal(read_results(out, plan, parquet=True), read_results(out, plan))
    with (out / "results.csv").open("a") as fh:
        fh.write(lines[1])               # a row twice
        fh.write(lines[2][: len(lines[2]) // 2])  # a torn write
    with pytest.raises(ConfigError, match="--resume"):
        ResultStore(out, plan)
    other = plan_sweep(spec_from_dict({**SPEC, "seed": 8}))
    with pytest.raises(ConfigError, match="different sweep"):
        ResultStore(out, other, resume=True)
    run, table = _sweep(plan, out, workers=0, resume=True, parquet=True)
    assert run.resumed == 3 and run.written == len(plan.row_keys) - 3
    pd.testing.assert_frame_equal(read_results(out, plan, parquet=True), table)  # bit for bit
    return table


def _check_complete(table, plan):
    assert list(table.key) == plan.row_keys          # every planned row, once, in order
    assert (table["control.kd"] == 0.2).all()
    ok = table[table["mechanism.beta_deg"] == 100.0]
    bad = table[table["mechanism.beta_deg"] == 170.0]
    assert (ok.status == "ok").all() and ok.geodesic_p95.notna().all()
    assert (bad.status == "failed").all()
    assert bad.message.str.contains("cannot be built").all()
    # our calibrated firmware is the better one on the same builds
    cal = ok[ok.firmware == "spmctl+cal"].geodesic_p95.to_numpy()
    nom = ok[ok.firmware == "spmctl"].geodesic_p95.to_numpy()
    assert (cal < nom).all()


def test_in_process_table_complete_after_resume(baseline, plan):
    _check_complete(baseline, plan)


def _profiler_enabled() -> bool:
    import dask

    return bool(dask.config.get("distributed.worker.profile.enabled"))


def test_local_cluster_of_two_gives_the_same_table(baseline, plan, tmp_path):
    pages = []

    def open_dashboard(addr, dashboard, n, client, note):
        # the workers run without the statistical profiler (runner.LOCAL_CLUSTER_CONFIG)
        assert set(client.run(_profiler_enabled).values()) == {False}
        try:
            with urllib.request.urlopen(dashboard, timeout=20) as page:
                pages.append((page.status, page.read()))
        except urllib.error.HTTPError as exc:
            pages.append((exc.code, b""))
        pages.append(note)

    run, table = _sweep(plan, tmp_path / "local", workers=2, on_start=open_dashboard)
    assert run.workers == 2 and run.scheduler.startswith("tcp://")
    assert run.dashboard.startswith("http://127.0.0.1:") and run.dashboard.endswith("/status")
    (status, body), note = pages
    assert status == 200
    if importlib.util.find_spec("bokeh") is not None:   # the sweep extra: the dashboard
        assert b"<title>Dask" in body and b"needs bokeh" not in body and note == ""
    else:                                              # the address, and why it won't load
        assert b"needs bokeh" in body and "bokeh >= 3.1" in note
    pd.testing.assert_frame_equal(table, baseline)
    workers = pd.read_csv(tmp_path / "local" / "timings.csv").worker
    assert workers.nunique() == 2


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture
def hand_cluster():
    """``dask scheduler`` and two ``dask worker`` processes (no nanny: a killed worker stays
    dead) on 127.0.0.1."""
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    dask = [sys.executable, "-m", "dask"]
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    procs = [subprocess.Popen([*dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                               "--no-dashboard"], **quiet)]
    workers = {}
    for name in ("w0", "w1"):
        p = subprocess.Popen([*dask, "worker", address, "--nthreads", "1", "--no-nanny",
                              "--name", name, "--no-dashboard", "--host", "127.0.0.1"], **quiet)
        procs.append(p)
        workers[name] = p
    try:
        with distributed.Client(address, timeout="60s") as c:
            c.wait_for_workers(2, timeout=90)
        yield address, workers
    finally:
        for p in procs[::-1]:
            if p.poll() is None:
                p.kill()
            p.wait(10)


def test_hand_started_cluster_same_table_even_when_a_worker_is_killed(baseline, plan, tmp_path,
                                                                      hand_cluster):
    address, workers = hand_cluster
    killed = {}

    def on_start(addr, dashboard, n, client, note):
        assert n == 2 and "--no-dashboard" in note    # how this scheduler was started
        killed["client"] = client

    def kill_a_busy_worker(done, res):
        if killed.get("name"):
            killed["after"] = killed.get("after", 0) + 1
            return
        client = killed["client"]
        busy = [a for a, keys in client.processing().items() if keys]
        info = client.scheduler_info()["workers"]
        name = info[busy[0]]["name"] if busy else "w1"
        os.kill(workers[name].pid, signal.SIGKILL)
        workers[name].wait(10)
        killed["name"] = name
        killed["busy"] = bool(busy)

    run, table = _sweep(plan, tmp_path / "killed", scheduler=address, on_start=on_start,
                        progress=kill_a_busy_worker)
    assert killed["name"] and killed["busy"] and killed["after"] >= 1
    assert workers[killed["name"]].poll() is not None
    pd.testing.assert_frame_equal(table, baseline)
    rows = pd.read_csv(tmp_path / "killed" / "results.csv")
    assert len(rows) == len(plan.row_keys) and rows.key.is_unique


def test_a_stop_signal_in_process_stores_no_interrupted_row(plan, tmp_path, monkeypatch):
    """SIGTERM while a task runs in this process: its session stops and returns (as
    ``interrupted``), which is no measurement; the sweep stores the rows before it, not that
    one, and raises ``Interrupted`` (the CLI says so in one line; ``--resume`` runs it again).
    Before, the sweep went on and journaled the interrupted session as a result."""
    from spmctl.errors import Interrupted
    from spmctl.host.session import stop_on_signals
    from spmctl.sweep import runner

    real = runner.run_session_task
    calls = []

    def signalled_second(task, cal):
        calls.append(task)
        if len(calls) == 2:
            try:  # what a session does with the signal: stop the device, return
                os.kill(os.getpid(), signal.SIGTERM)
                time.sleep(1.0)  # the handler raises here
            except Interrupted:
                pass
        return real(task, cal)

    monkeypatch.setattr(runner, "run_session_task", signalled_second)
    with stop_on_signals(), pytest.raises(Interrupted, match="SIGTERM"):
        _sweep(plan, tmp_path / "out", workers=0)
    assert len(calls) == 2
    lines = (tmp_path / "out" / "results.csv").read_text().splitlines()
    assert len(lines) == 1 + 1  # the header and the first task's row only
