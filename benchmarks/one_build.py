"""One build of the yield study, timed: the calibration session + fit
(``experiments.calibrate_twin``), then YPRT closed loop with ``spmctl`` and with ``spmctl+cal``
(``thesis`` hardware), writing the twin's files that the sweep writes (``--all-files``: all,
as ``spmctl run``). Prints the CPU seconds of each part and the sessions' p95 errors; with
``--prof`` a cProfile listing. To compare two trees in one run, alternate
``PYTHONPATH=<tree>/src`` between calls (docs/sweep.md).

Usage: ``.venv/bin/python benchmarks/one_build.py [--seed 3] [--cal-duration 10] [--prof]
[--only yprt|cal|calyprt] [--exact] [--all-files]``"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import tempfile
import time
from pathlib import Path


def main() -> int:
    from spmctl.cli.app import one_blas_thread
    from spmctl.experiments import calibrate_twin, run_twin_session

    one_blas_thread()  # as spmctl's commands and the sweep's Dask workers run

    ap = argparse.ArgumentParser()
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--cal-duration", type=float, default=None,
                    help="calibration sweep length (s; default the suite's)")
    ap.add_argument("--prof", action="store_true")
    ap.add_argument("--only", default="", choices=("", "yprt", "cal", "calyprt"))
    ap.add_argument("--top", type=int, default=45)
    ap.add_argument("--all-files", action="store_true",
                    help="write every file of the twin's recording (spmctl run), not only the "
                         "sweep's (sweep.tasks.TWIN_FILES)")
    ap.add_argument("--exact", action="store_true",
                    help="print every p95 in full and a digest of the calibration identified")
    a = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="spmctl-build-"))
    try:  # the twin's files a sweep writes (a tree from before sweep.tasks.TWIN_FILES: all)
        from spmctl.sweep.tasks import TWIN_FILES
        files = {} if a.all_files else {"twin_files": TWIN_FILES}
    except ImportError:
        files = {}
    prof = cProfile.Profile() if a.prof else None

    def timed(label, fn):
        if prof:
            prof.enable()
        c0 = time.process_time()
        out = fn()
        cpu = time.process_time() - c0
        if prof:
            prof.disable()
        print(f"{label:>12}: {cpu:6.2f} CPU s", flush=True)
        return out

    calpath = None
    if a.only in ("", "cal", "calyprt"):
        cal = timed("cal+fit", lambda: calibrate_twin("thesis", a.seed, tmp / "cal",
                                                       duration_s=a.cal_duration, **files))
        calpath = cal.save(tmp / "cal.json")
        if a.exact:
            import hashlib
            import json

            d = cal.to_dict()
            d["fit"].pop("wall_s", None)
            d["meta"].pop("run_dir", None)
            d["meta"].pop("mocap", None)
            print("   calibration sha1:", hashlib.sha1(json.dumps(d, sort_keys=True).encode())
                  .hexdigest()[:16], "alpha1:", d["alpha1_rad"])
    for fw, on in (("spmctl", a.only in ("", "yprt")), ("spmctl+cal", a.only in ("", "calyprt"))):
        if not on:
            continue
        out = timed(fw, lambda fw=fw: run_twin_session(
            "thesis", fw, "closed", "YPRT", a.seed, tmp / fw,
            calibration=calpath if fw == "spmctl+cal" else None, **files))
        p95 = {m: (e["geodesic"]["p95"] if a.exact else round(e["geodesic"]["p95"], 5))
               if e else None for m, e in out.errors.items()}
        print("   outcome:", out.outcome, out.message[:80], "p95:", p95)
    if prof:
        pstats.Stats(prof).sort_stats("cumulative").print_stats(a.top)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
