"""Peak memory on 50 MB hostile files (issue 12): every command that reads a file stays under
1 GB and answers with one line of error.

One subprocess imports the CLI once, then forks a child per case; ``os.wait4`` gives each
child's peak resident memory (``ru_maxrss``, which includes the ~0.2 GB the imports take).
The files are hostile in the ways the issue found: VICON frame numbers that jump by 10^9
(once a 24 GB grid), orientation times in nanoseconds (once 7 TiB), a trajectory and a vehicle
recording with a bad row at the very end, a TOML with a million markers, a junk .mat file.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

LIMIT_MB = 1024
SIZE = 50 * 2**20

_CHILDREN = r"""
import json, os, sys
from typer.testing import CliRunner
from spmctl.cli import app
import spmctl.analysis.align, spmctl.analysis.markers, spmctl.analysis.report  # noqa
import spmctl.cueing, spmctl.estimation.broad, spmctl.twin, spmctl.host.session  # noqa
out = {}
for name, args in json.loads(sys.argv[1]):
    pid = os.fork()
    if pid == 0:
        res = CliRunner().invoke(app, args)
        sys.stdout.write(json.dumps([res.exit_code, res.output[-400:]]) + "\n")
        sys.stdout.flush()
        os._exit(0)
    _, status, usage = os.wait4(pid, 0)
    out[name] = usage.ru_maxrss / 1024.0
sys.stdout.write("RSS " + json.dumps(out) + "\n")
"""


def _fill(path, head: bytes, row, tail: bytes = b""):
    """``head``, then rows ``row(k)`` (bytes) until the file holds SIZE bytes, then ``tail``."""
    with open(path, "wb") as fh:
        fh.write(head)
        n, k = len(head), 0
        while n < SIZE:
            block = b"".join(row(k + j) for j in range(4096))
            fh.write(block)
            n += len(block)
            k += 4096
        fh.write(tail)
    return path


@pytest.fixture(scope="module")
def hostile(tmp_path_factory):
    d = tmp_path_factory.mktemp("big")
    f = {}
    names = ",,SPM:Center,,,SPM:+Y,,,SPM:+X,,\n"
    head = (b"Trajectories\n100\n" + names.encode() + b"Frame,Sub Frame,X,Y,Z,X,Y,Z,X,Y,Z\n"
            + b",,mm,mm,mm,mm,mm,mm,mm,mm,mm\n")
    f["vicon"] = _fill(d / "jump.csv", head, lambda k: b"%d,0,500.1,-200.2,800.3,500.1,-115.2,"
                       b"800.3,570.1,-200.2,800.3\n" % (k + 1 + (10**9 if k > 300_000 else 0)))
    f["ns"] = _fill(d / "ns.csv", b"t,w,x,y,z\n",
                    lambda k: b"%.12g,1,0,0,%.6f\n" % (k * 1e-11, (k % 100) * 1e-3))
    f["traj"] = _fill(d / "traj.csv", b"t,yaw,pitch,roll\n",
                      lambda k: b"%.2f,0.001,0.002,0.003\n" % (k * 0.02), b"1.0,x,0,0\n")
    f["vehicle"] = _fill(d / "vehicle.csv", b"t,ax,ay,az,wx,wy,wz\n",
                         lambda k: b"%.3f,0.1,0.2,9.81,0.01,0.02,0.03\n" % (k * 0.01),
                         b"1.0,x,0,0,0,0,0\n")
    f["toml"] = _fill(d / "big.toml", b'name = "big"\n[mocap]\nmarkers = [\n',
                      lambda k: b'["m%d", 0.01, 0.02, 0.0],\n' % k,
                      b'["Center", 0, 0, 0], ["+Y", 0, 0.08, 0]]\n')
    (d / "broad").mkdir()
    f["mat"] = _fill(d / "broad" / "01_junk.mat", b"MATLAB 5.0 MAT-file, junk" + b" " * 100,
                     lambda k: bytes([(k * 7 + j) % 256 for j in range(64)]))
    return d, f


def test_each_command_stays_under_1_gb_on_a_50_mb_hostile_file(hostile):
    d, f = hostile
    cases = [
        ("analyze vicon", ["analyze", "--reference", "YPRT", "--mocap", str(f["vicon"]),
                           "--out", str(d / "a1")]),
        ("analyze ns", ["analyze", "--reference", "YPRT", "--mocap", str(f["ns"]),
                        "--out", str(d / "a2")]),
        ("analyze reference", ["analyze", "--reference", str(f["traj"]), "--mocap",
                               str(f["ns"]), "--out", str(d / "a3")]),
        ("calibrate", ["calibrate", "--run", str(d), "--mocap", str(f["vicon"])]),
        ("stream", ["stream", "--port", "loop://", "--trajectory", str(f["traj"])]),
        ("simulate trajectory", ["simulate", "--out", str(d / "s1"), "--trajectory",
                                 str(f["traj"])]),
        ("simulate preset", ["simulate", "--out", str(d / "s2"), "--preset", str(f["toml"])]),
        ("run preset", ["run", "--out", str(d / "r"), "--preset", str(f["toml"])]),
        ("device preset", ["device", "--preset", str(f["toml"])]),
        ("cue", ["cue", str(f["vehicle"]), "--out", str(d / "c.csv")]),
        ("broad", ["broad", "--data", str(d / "broad")]),
    ]
    proc = subprocess.run([sys.executable, "-c", _CHILDREN, json.dumps(cases)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    lines = proc.stdout.strip().splitlines()
    rss = json.loads(lines[-1][4:])
    results = [json.loads(ln) for ln in lines[:-1]]
    assert len(results) == len(cases) == len(rss)
    for (name, _), (code, output) in zip(cases, results):
        assert code == 2, (name, output)
        assert "Traceback" not in output and output.strip().count("\n") == 0, (name, output)
        assert output.startswith("Error: "), (name, output)
    assert max(rss.values()) < LIMIT_MB, rss
