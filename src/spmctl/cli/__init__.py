"""The ``spmctl`` command line: thin, it parses options and calls the layers."""

from spmctl.cli.app import app, main

__all__ = ["app", "main"]
