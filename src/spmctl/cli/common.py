"""What several commands share: one-line failures, recording folders, hardware settings."""

from __future__ import annotations

import contextlib
import shutil
from pathlib import Path

import typer
from rich.console import Console

from spmctl.errors import SpmError

__all__ = ["fail", "fresh_run_folder", "discard_folder", "hardware_settings", "output_folder",
           "output_file"]

_err = Console(stderr=True)


def fail(message: str, code: int = 2):
    """``Error: message`` on one line of stderr, then exit with ``code`` (2: bad input)."""
    typer.echo(f"Error: {' '.join(str(message).split())}", err=True)
    raise typer.Exit(code)


def fresh_run_folder(path: Path, hint: str = "--out") -> Path:
    """A new, empty folder for a recording (``files.fresh_folder``: one that holds a recording
    is never written into; the next free PATH-2, PATH-3, ... is used and said), made before
    anything moves. A path that cannot be written is a bad ``hint`` option."""
    from spmctl.files import OutputError, fresh_folder

    try:
        folder = fresh_folder(path)
    except OutputError as exc:
        raise typer.BadParameter(str(exc), param_hint=hint) from None
    if folder != Path(path):
        _err.print(f"{path} holds a recording; writing into {folder}")
    return folder


def discard_folder(folder: Path) -> None:
    """Remove a folder this command made for output it could not finish (it was empty when
    made, so nothing of anyone else's is in it)."""
    shutil.rmtree(folder, ignore_errors=True)


def hardware_settings(spec: str, config: Path | None = None):
    """The twin's settings from ``--preset`` (a preset name or a hardware description TOML
    file) and ``--config`` (TOML settings over it)."""
    from spmctl.twin.settings import hardware, load_settings

    try:
        settings = hardware(spec)
    except SpmError as exc:
        raise typer.BadParameter(str(exc), param_hint="--preset") from None
    if config is not None:
        try:
            settings = load_settings(config, base=settings)
        except SpmError as exc:
            raise typer.BadParameter(str(exc), param_hint="--config") from None
    return settings


@contextlib.contextmanager
def output_folder(path: Path, hint: str = "--out"):
    """A folder for a command's results (tables, figures), checked writable before the work
    (nothing is made yet); when the work fails, the folders it made are removed again, so a
    failed command leaves nothing behind. The files in it are written whole (``files``)."""
    from spmctl.files import OutputError, check_file_target

    path = Path(path)
    if path.exists() and not path.is_dir():
        raise typer.BadParameter(f"{path} exists and is not a folder", param_hint=hint)
    try:
        check_file_target(path / "report")
    except OutputError as exc:
        raise typer.BadParameter(str(exc).replace(str(path / "report"), str(path)),
                                 param_hint=hint) from None
    top = None  # the highest folder the work will make
    if not path.exists():
        top = path
        while not top.parent.exists():
            top = top.parent
    try:
        yield path
    except BaseException:
        if top is not None:
            discard_folder(top)
        raise


def output_file(path: Path, hint: str = "--out") -> Path:
    """Check before the work that ``path`` can be written as a file (``files``)."""
    from spmctl.files import OutputError, check_file_target

    try:
        return check_file_target(path)
    except OutputError as exc:
        raise typer.BadParameter(str(exc), param_hint=hint) from None
