"""One twin session's CPU time: this tree against a baseline commit, same numbers out.

The session the sweep runs per build, twice: the calibration session (``calibrate_twin``, our
firmware, open loop, the calibration sweep) and then YPRT on the `thesis` preset with our
firmware and that calibration, external closed loop (``run_twin_session``), seed 3. Each side
runs in a fresh process: this tree's ``src/`` and the baseline commit's ``src/`` (exported with
``git archive`` into a temporary folder, default the commit named in ``BASELINE``), alternated
``repeats`` times; a row gives the median CPU seconds (``time.process_time``) and the ratio. The
two sides must record the same session: the SHA-1 of every file of the session's run folder
(``meta.json`` aside: it carries the wall-clock date), the calibration identified (its wall time
and folder aside) and the error summary are compared, and
the "same result" row is met only when all of them are equal, bit for bit.

Run alone: ``.venv/bin/python benchmarks/bench_session.py [--quick] [--baseline COMMIT]``.
"""

from __future__ import annotations

import hashlib
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

TITLE = "One twin session: CPU seconds against the commit before the session speed-ups"
BASELINE = "d7c49c1"
"""main before the second round of session speed-ups (perf2 branch): bit-identity is checked
against it."""
_ROOT = Path(__file__).resolve().parents[1]


def _session(out: Path, duration: float | None) -> dict:
    """Calibrate and run the session into ``out`` with whatever ``spmctl`` is importable."""
    import spmctl
    from spmctl.experiments import calibrate_twin, run_twin_session

    c0 = time.process_time()
    cal = calibrate_twin("thesis", 3, out / "cal", duration_s=duration)
    c1 = time.process_time()
    cal_dict = cal.to_dict()
    (out / "cal.json").write_text(json.dumps(cal_dict))
    res = run_twin_session("thesis", "spmctl+cal", "closed", "YPRT", 3, out / "s",
                           calibration=str(out / "cal.json"), duration_s=duration)
    c2 = time.process_time()
    files = {str(p.relative_to(out)): hashlib.sha1(p.read_bytes()).hexdigest()
             for p in sorted(out.rglob("*"))
             if p.is_file() and p.name not in ("meta.json", "cal.json")}
    # the calibration as identified (its wall time and the folder it was read from aside)
    cal_dict.pop("meta", None)
    cal_dict.get("fit", {}).pop("wall_s", None)
    return {"cal_cpu_s": c1 - c0, "session_cpu_s": c2 - c1, "files": files,
            "errors": json.loads(json.dumps(res.errors, default=float)),
            "calibration": json.loads(json.dumps(cal_dict, default=float)),
            "outcome": res.outcome, "spmctl": spmctl.__file__}


def _run_side(src: Path, duration: float | None) -> dict:
    with tempfile.TemporaryDirectory(prefix="spmctl-bench-session-") as tmp:
        env = dict(os.environ, PYTHONPATH=str(src))
        args = [sys.executable, __file__, "--worker", tmp, "" if duration is None else
                str(duration)]
        proc = subprocess.run(args, env=env, capture_output=True, text=True, check=False)
        if proc.returncode:
            raise RuntimeError(f"session under {src} failed: {proc.stderr.strip()[-400:]}")
        res = json.loads(Path(tmp, "result.json").read_text())
        if not Path(res["spmctl"]).resolve().is_relative_to(src.resolve()):
            raise RuntimeError(f"the session imported {res['spmctl']}, not the code in {src}")
        return res


def run(quick: bool = False, baseline: str = BASELINE) -> list[dict]:
    duration, repeats = (4.0, 1) if quick else (None, 3)
    load0 = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(prefix="spmctl-baseline-") as tmp:
        tar = subprocess.run(["git", "-C", str(_ROOT), "archive", baseline, "src"],
                             capture_output=True, check=True).stdout
        subprocess.run(["tar", "-x", "-C", tmp], input=tar, check=True)
        sides = {"baseline": Path(tmp) / "src", "this tree": _ROOT / "src"}
        got = {k: [] for k in sides}
        for _ in range(repeats):
            for k, src in sides.items():
                got[k].append(_run_side(src, duration))
    note = (f"median of {repeats}; load average {load0:.2f} -> {os.getloadavg()[0]:.2f}"
            + (f"; YPRT shortened to {duration} s" if duration else "; full YPRT"))
    rows = []
    for key, what in (("cal_cpu_s", "calibration session"), ("session_cpu_s",
                                                             "closed-loop YPRT session")):
        old = statistics.median(r[key] for r in got["baseline"])
        new = statistics.median(r[key] for r in got["this tree"])
        rows.append({"name": f"{what}: CPU time", "value": new, "unit": "CPU s",
                     "baseline": f"{baseline}, {old:.2f} CPU s", "ratio": old / new,
                     "note": note})
    old_sum = statistics.median(r["cal_cpu_s"] + r["session_cpu_s"] for r in got["baseline"])
    new_sum = statistics.median(r["cal_cpu_s"] + r["session_cpu_s"] for r in got["this tree"])
    rows.append({"name": "both sessions: CPU time", "value": new_sum, "unit": "CPU s",
                 "baseline": f"{baseline}, {old_sum:.2f} CPU s", "ratio": old_sum / new_sum,
                 "note": note})
    ref = got["baseline"][0]
    keys = ("files", "errors", "outcome", "calibration")
    same = all(r[k] == ref[k] for side in got.values() for r in side for k in keys)
    rows.append({"name": "same result (every recorded file and the error summary)",
                 "value": float(same), "unit": "bool", "target": "bit for bit",
                 "met": same,
                 "note": f"{len(ref['files'])} files and the calibration compared"})
    return rows


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[1] == "--worker":
        out = Path(sys.argv[2])
        res = _session(out, float(sys.argv[3]) if sys.argv[3] else None)
        (out / "result.json").write_text(json.dumps(res))
    else:
        base = sys.argv[sys.argv.index("--baseline") + 1] if "--baseline" in sys.argv \
            else BASELINE
        for row in run("--quick" in sys.argv, base):
            print(row)
