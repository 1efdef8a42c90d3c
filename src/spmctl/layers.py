"""The layer order of spmctl, bottom to top: the one place it is written down.

A module may import modules of its own layer or of a layer below it, never one above, not even
inside a function (``tests/structure/test_layers.py`` walks the import graph and enforces it;
the CLI's command registration in ``cli/app.py`` is the one allowed exception). Each entry names
a module or a package (a package covers everything inside it). docs/architecture.md draws it.
"""

from __future__ import annotations

__all__ = ["LAYERS", "layer_of"]

LAYERS: tuple[tuple[str, ...], ...] = (
    ("spmctl.errors", "spmctl.layers", "spmctl.units", "spmctl.config", "spmctl.files",
     "spmctl.rotations", "spmctl.hardware"),
    ("spmctl.kinematics",),
    ("spmctl.trajectory",),
    ("spmctl.estimation", "spmctl.control", "spmctl.twin", "spmctl.runfolder"),
    ("spmctl.analysis", "spmctl.cueing"),
    ("spmctl.calibration",),
    ("spmctl.protocol",),
    ("spmctl.device",),
    ("spmctl.host",),
    ("spmctl.experiments",),
    ("spmctl.sweep",),
    ("spmctl.cli", "spmctl.__main__", "spmctl"),
)
"""Layers, bottom (0) to top. ``analysis`` (metrics, mocap import, time alignment, reports)
works on trajectories and measurements only, so it sits under ``calibration``, which pairs a
session with its mocap through it, and under the firmware that runs a calibration. ``spmctl``
itself (the package's ``__init__``) re-exports a few names for users and sits on top."""


def layer_of(module: str) -> int | None:
    """The layer index of a dotted module name (``spmctl.twin.imu`` -> the twin's), or None."""
    best, best_len = None, -1
    for i, layer in enumerate(LAYERS):
        for name in layer:
            if (module == name or module.startswith(name + ".")) and len(name) > best_len:
                best, best_len = i, len(name)
    return best
