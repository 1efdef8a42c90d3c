"""The board firmware in a real MicroPython: compile it with mpy-cross, run scripts on the
emulated Cortex-M4F (``../shared/tools/micropython-m4f``, README there).

``compile_board(out_dir)`` writes one ``.mpy`` per firmware module (and per extra file given),
for the nRF52840's core (``-march=armv7emsp``: Cortex-M4F, the native and viper emitters);
``find_m4f_runner()`` locates the emulator's ``run`` script (``$SPMCTL_M4F_RUN``, else a
``shared/tools/micropython-m4f/run`` beside or above the project); ``run_on_m4f(folder,
script)`` runs a script there with ``folder`` mounted and returns its output.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

from spmctl.device.board_runtime import BOARD_DIR, BOARD_MODULES
from spmctl.errors import SpmError

__all__ = ["MPY_ARCH", "compile_board", "find_m4f_runner", "run_on_m4f", "mpy_cross_command"]

MPY_ARCH = "armv7emsp"
"""mpy-cross architecture of the nRF52840 (Cortex-M4 with single-precision FPU)."""


def mpy_cross_command() -> list[str] | None:
    """How to start mpy-cross: the PyPI package's module, else an executable on PATH."""
    try:
        import mpy_cross  # noqa: F401
    except ImportError:
        exe = shutil.which("mpy-cross")
        return [exe] if exe else None
    return [sys.executable, "-m", "mpy_cross"]


def compile_board(out_dir: str | Path, extra: tuple[Path, ...] = ()) -> list[Path]:
    """Compile every firmware module (and ``extra`` files) to ``out_dir``; SpmError with the
    compiler's message when one does not compile."""
    cmd = mpy_cross_command()
    if cmd is None:
        raise SpmError("mpy-cross is not installed (pip install mpy-cross)")
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    written = []
    for src in [BOARD_DIR / f"{m}.py" for m in BOARD_MODULES] + [Path(p) for p in extra]:
        dst = out_dir / (src.stem + ".mpy")
        proc = subprocess.run([*cmd, f"-march={MPY_ARCH}", "-o", str(dst), str(src)],
                              capture_output=True, text=True)
        if proc.returncode != 0:
            raise SpmError(f"mpy-cross failed on {src.name}: "
                           f"{(proc.stderr or proc.stdout).strip()}")
        written.append(dst)
    return written


def find_m4f_runner() -> Path | None:
    env = os.environ.get("SPMCTL_M4F_RUN")
    if env:
        return Path(env) if Path(env).exists() else None
    here = Path(__file__).resolve()
    for parent in here.parents:
        cand = parent / "shared" / "tools" / "micropython-m4f" / "run"
        if cand.exists():
            return cand
    return None


def run_on_m4f(folder: str | Path, script: str | Path, timeout_s: float = 300.0) -> str:
    """Run ``script`` on the emulated M4F with ``folder`` mounted; its output (SpmError when
    the emulator is missing or the script fails)."""
    runner = find_m4f_runner()
    if runner is None or shutil.which("qemu-system-arm") is None:
        raise SpmError("the emulated Cortex-M4F is not available (qemu-system-arm and "
                       "shared/tools/micropython-m4f)")
    proc = subprocess.run([str(runner), "--mount", str(folder), str(script)],
                          capture_output=True, text=True, timeout=timeout_s)
    if proc.returncode != 0:
        raise SpmError(f"MicroPython on the M4F failed ({proc.returncode}): "
                       f"{(proc.stdout + proc.stderr).strip()[-2000:]}")
    return proc.stdout
