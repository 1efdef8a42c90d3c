"""Peak memory on 50 MB hostile files (issue 12): every command that reads a file stays under
1 GB and answers with one line of error.

One subprocess imports the CLI once, then forks a child per case; ``os.wait4`` gives each
child's peak resident memory (``ru_maxrss``, which includes the ~0.2 GB the imports take).
The files are large and wrong: one line without an end, millions of short lines that are no
table (a VICON export's data section, a trajectory, a vehicle recording), binary junk, a TOML
that is not UTF-8, a junk .mat file. (The content-driven blow-ups, frame numbers that jump by
10^9 and times in nanoseconds, are in ``test_hostile_inputs.py``: they need no large file.)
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


def _fill(path, head: bytes, block: bytes, tail: bytes = b""):
    """``head``, then ``block`` repeated until the file holds SIZE bytes, then ``tail``."""
    with open(path, "wb") as fh:
        fh.write(head)
        chunk = block * max(1, 2**20 // len(block))
        for _ in range(SIZE // len(chunk) + 1):
            fh.write(chunk)
        fh.write(tail)
    return path


@pytest.fixture(scope="module")
def hostile(tmp_path_factory):
    """50 MB files a reader must refuse: one line without an end (a field far past any
    limit), millions of short lines that are no table, binary junk."""
    d = tmp_path_factory.mktemp("big")
    f = {}
    f["one_line"] = _fill(d / "one_line.csv", b"t,w,x,y,z\n1,", b"9" * 4096)
    f["short_lines"] = _fill(d / "short_lines.csv", b"", b"1,2\n")
    f["binary"] = _fill(d / "binary.csv", b"", bytes(range(256)))
    f["toml"] = _fill(d / "big.toml", b'name = "', b"\xff\xfe" * 2048, b'"\n')
    f["vicon_lines"] = _fill(d / "vicon.csv", b"Trajectories\n100\n,,SPM:Center,,,SPM:+Y\n"
                             b"Frame,Sub Frame,X,Y,Z,X,Y,Z\n,,mm,mm,mm,mm,mm,mm\n",
                             b"1,0,1,2,3,4,5,6\n")
    (d / "broad").mkdir()
    f["mat"] = _fill(d / "broad" / "01_junk.mat", b"MATLAB 5.0 MAT-file, junk" + b" " * 100,
                     bytes(range(256)))
    (d / "run").mkdir()
    for name in ("telemetry.csv", "clock.csv"):
        (d / "run" / name).write_bytes((d / "short_lines.csv").read_bytes()[:2**20])
    return d, f


def test_each_command_stays_under_1_gb_on_a_50_mb_hostile_file(hostile):
    d, f = hostile
    cases = [
        ("analyze vicon", ["analyze", "--reference", "YPRT", "--mocap", str(f["vicon_lines"]),
                           "--out", str(d / "a1")]),
        ("analyze one line", ["analyze", "--reference", "YPRT", "--mocap", str(f["one_line"]),
                              "--out", str(d / "a2")]),
        ("analyze short lines", ["analyze", "--reference", str(f["short_lines"]), "--mocap",
                                 str(f["binary"]), "--out", str(d / "a3")]),
        ("calibrate", ["calibrate", "--run", str(d / "run"), "--mocap", str(f["one_line"]),
                       "--out", str(d / "cal.json")]),
        ("stream", ["stream", "--port", "loop://", "--trajectory", str(f["one_line"])]),
        ("simulate", ["simulate", "--out", str(d / "s1"), "--trajectory",
                      str(f["short_lines"])]),
        ("simulate preset", ["simulate", "--out", str(d / "s2"), "--preset", str(f["toml"])]),
        ("run preset", ["run", "--out", str(d / "r"), "--preset", str(f["toml"])]),
        ("device preset", ["device", "--preset", str(f["toml"])]),
        ("cue short lines", ["cue", str(f["short_lines"]), "--out", str(d / "c.csv")]),
        ("cue one line", ["cue", str(f["one_line"]), "--out", str(d / "c.csv")]),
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
    print("peak RSS (MB):", {k: round(v) for k, v in rss.items()})
    assert max(rss.values()) < LIMIT_MB, rss
