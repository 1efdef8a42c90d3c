"""Kinematics of the coaxial 3-RRR SPM: the model, workspace analysis and the yaw lookup table."""

from spmctl.kinematics.spm import CoaxialSPM

__all__ = ["CoaxialSPM"]
