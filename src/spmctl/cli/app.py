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


def _register() -> None:
    # imported here so that `import spmctl` stays free of CLI work
    from spmctl.cli import analyze  # noqa: F401
    from spmctl.cli import calibrate  # noqa: F401
    from spmctl.cli import cue  # noqa: F401
    from spmctl.cli import design  # noqa: F401
    from spmctl.cli import device  # noqa: F401
    from spmctl.cli import estimation  # noqa: F401
    from spmctl.cli import run  # noqa: F401
    from spmctl.cli import simulate  # noqa: F401


def main() -> None:
    _register()
    app()
