"""The typer application; each command group lives in its own module and registers here."""

from __future__ import annotations

import typer

app = typer.Typer(
    name="spmctl",
    help="Run, simulate and evaluate coaxial 3-RRR spherical parallel manipulators.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def main() -> None:
    app()


# Command registration: each command module adds its commands to ``app`` on import. This is the
# one place a layer imports upward-looking modules of its own package (see spmctl.layers).
from spmctl.cli import analyze  # noqa: E402,F401
from spmctl.cli import board  # noqa: E402,F401
from spmctl.cli import calibrate  # noqa: E402,F401
from spmctl.cli import cue  # noqa: E402,F401
from spmctl.cli import design  # noqa: E402,F401
from spmctl.cli import device  # noqa: E402,F401
from spmctl.cli import estimation  # noqa: E402,F401
from spmctl.cli import run  # noqa: E402,F401
from spmctl.cli import simulate  # noqa: E402,F401
from spmctl.cli import sweep  # noqa: E402,F401
