"""The ``spmctl`` command line: thin, it parses options and calls the layers.

Importing the package registers every command on ``app`` (the command modules import their
layers inside the commands, so this stays cheap)."""

from spmctl.cli.app import app, main
from spmctl.cli import (  # noqa: F401
    analyze, calibrate, cue, design, device, estimation, run, simulate)

__all__ = ["app", "main"]
