"""The command line pins BLAS to one thread, for itself and for the session processes it forks
(``spmctl.cli.app.one_blas_thread``): checked in a fresh interpreter through threadpoolctl's
own view of the loaded BLAS libraries."""

import json
import subprocess
import sys

_PROBE = r"""
import json, multiprocessing as mp, os
import numpy, scipy.linalg  # the BLAS libraries spmctl loads
from threadpoolctl import threadpool_info
from spmctl.cli.app import one_blas_thread

def blas_threads():
    return sorted({lib["num_threads"] for lib in threadpool_info() if lib["user_api"] == "blas"})

one_blas_thread()
ctx = mp.get_context("fork") if hasattr(os, "fork") else mp.get_context()
with ctx.Pool(1) as pool:
    child = pool.apply(blas_threads)
print(json.dumps({"parent": blas_threads(), "child": child}))
"""


def test_the_cli_and_its_forked_workers_use_one_blas_thread():
    env = {k: v for k, v in __import__("os").environ.items()
           if k not in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}
    out = subprocess.run([sys.executable, "-c", _PROBE], capture_output=True, text=True,
                         env=env, timeout=120, check=True)
    got = json.loads(out.stdout.strip().splitlines()[-1])
    assert got["parent"] == [1], got
    assert got["child"] == [1], got
