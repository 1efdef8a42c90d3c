"""The typer application; each command group lives in its own module and registers here.

Errors reach the user as one line on stderr, never as a traceback: a bad option or argument
(``typer.BadParameter`` and every other usage error) prints ``Error: ...`` and exits with 2;
an error a command reports itself exits with the code it names (2 for bad input, 1 for a
session that did not complete); anything unexpected prints ``Error: internal error: ...`` and
exits with 3 (a bug: please report it with the command line).
"""

from __future__ import annotations

import sys

import typer
from typer.core import TyperGroup

# the click exceptions typer raises (its own vendored copy in recent typer, click otherwise)
_exc = sys.modules[typer.BadParameter.__module__]
_NoArgsIsHelp = getattr(_exc, "NoArgsIsHelpError", ())

EXIT_BAD_INPUT = 2
EXIT_INTERNAL = 3


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _echo(text: str) -> None:
    typer.echo(text, err=True)


class OneLineErrors(TyperGroup):
    """A typer group whose errors are one line (see the module docstring)."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True,
             **extra):
        try:
            rv = super().main(args=args, prog_name=prog_name, complete_var=complete_var,
                              standalone_mode=False, **extra)
        except _NoArgsIsHelp as exc:
            exc.show()
            rv = exc.exit_code
        except _exc.ClickException as exc:
            _echo(f"Error: {_one_line(exc.format_message())}")
            rv = exc.exit_code
        except typer.Abort:
            _echo("Error: aborted")
            rv = 1
        except MemoryError:
            _echo("Error: out of memory (the input is too large)")
            rv = EXIT_INTERNAL
        except Exception as exc:  # noqa: BLE001 - the last net: one line, never a traceback
            _echo(f"Error: internal error: {type(exc).__name__}: {_one_line(exc)}")
            rv = EXIT_INTERNAL
        if not standalone_mode:
            return rv
        sys.exit(rv if isinstance(rv, int) else 0)


app = typer.Typer(
    name="spmctl",
    cls=OneLineErrors,
    help="Run, simulate and evaluate coaxial 3-RRR spherical parallel manipulators.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)


def one_blas_thread() -> None:
    """Pin numpy's and scipy's BLAS to one thread, in this process and in the processes it
    forks (``spmctl run``'s session pool; Dask's workers pin themselves). spmctl's arrays are
    small (3x3 per pose; the calibration fit's Jacobian, a few thousand rows by 34), and the
    suite and the sweep run one session per core: OpenBLAS's own threads on top only
    oversubscribe the cores. Measured on this 2-core machine: the calibration fit of one
    30 s session took 5-7 CPU s with OpenBLAS's default threads and 1.2-1.3 s with one
    (its SVDs: 0.22 s against 0.009 s each), with the same result to the last bit."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1, user_api="blas")


def main() -> None:
    one_blas_thread()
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
