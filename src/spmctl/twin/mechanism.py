"""The true (as built) mechanism of the twin: a ``GeneralSPM`` (per-limb geometry errors).

The model itself lives in ``spmctl.kinematics.general`` so that a firmware can use the same
per-limb model once it has been calibrated against motion capture.
"""

from spmctl.kinematics.general import GeneralSPM, TrueMechanism

__all__ = ["GeneralSPM", "TrueMechanism"]
