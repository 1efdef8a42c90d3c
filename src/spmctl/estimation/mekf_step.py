"""What one MEKF update did: ``MekfStep``, an immutable record kept on plain floats (the
filter in ``estimation.mekf`` builds one per sample; the arrays are built when read)."""

from __future__ import annotations

import math
from operator import itemgetter

import numpy as np

from spmctl.estimation.mekf_math import cov_matrix

__all__ = ["MekfStep"]


_NAN3 = (math.nan, math.nan, math.nan)
_STEP_FIELDS = ("t", "dt", "accel_innovation", "accel_nis", "accel_sigma", "accel_status",
                "yaw_innovation", "yaw_nis", "yaw_status", "at_rest", "covariance", "bias",
                "pose_innovation", "pose_nis", "pose_status")


def _step_from_raw(raw) -> MekfStep:
    return tuple.__new__(MekfStep, raw)


def _vec_property(i: int, doc: str) -> property:
    return property(lambda self: np.array(self[i], dtype=float), doc=doc)


class MekfStep(tuple):
    """What one MEKF update did (immutable).

    t: sample time (s); dt: interval used (s, 0 for the first sample).
    accel_innovation: f_c - g R^T e_z (3,), m/s^2; accel_nis: its normalised innovation
    squared; accel_sigma: noise used (m/s^2 per axis); accel_status: "accepted",
    "norm-gate", "chi2-gate" or "initial".
    yaw_innovation: wrapped innovation (rad, NaN without a measurement); yaw_nis;
    yaw_status: "accepted", "absent", "chi2-gate", "singular" or "initial".
    at_rest: whether the rest detector fired (and a zero-rate update was made).
    pose_innovation: log(R^T R_pose) (3,) rad, body frame, of a ``fuse_pose`` at this sample
        (NaN without); pose_nis; pose_status: "accepted", "chi2-gate" or "absent".
    covariance: error-state covariance after the update (6, 6): rad^2 and (rad/s)^2 blocks.
    bias: gyro-bias estimate after the update (rad/s, body frame).

    The filter keeps its floats as they are and builds the arrays (``accel_innovation``,
    ``pose_innovation``, ``covariance``, ``bias``) when they are read, a new array each read.
    """

    __slots__ = ()

    def __new__(cls, t, dt, accel_innovation, accel_nis, accel_sigma, accel_status,
                yaw_innovation, yaw_nis, yaw_status, at_rest, covariance, bias,
                pose_innovation=_NAN3, pose_nis=math.nan, pose_status="absent"):
        def vec(x):
            return tuple(float(v) for v in np.asarray(x, dtype=float).reshape(3))
        return tuple.__new__(cls, (
            float(t), float(dt), vec(accel_innovation), float(accel_nis), float(accel_sigma),
            str(accel_status), float(yaw_innovation), float(yaw_nis), str(yaw_status),
            bool(at_rest), np.array(covariance, dtype=float).reshape(6, 6), vec(bias),
            vec(pose_innovation), float(pose_nis), str(pose_status)))

    def __reduce__(self):
        return _step_from_raw, (tuple(self),)

    def __repr__(self) -> str:
        shown = ", ".join(f"{n}={getattr(self, n)!r}" for n in _STEP_FIELDS
                          if n not in ("covariance", "bias"))
        return f"MekfStep({shown})"

    t = property(itemgetter(0))
    dt = property(itemgetter(1))
    accel_innovation = _vec_property(2, "f_c - g R^T e_z (3,), m/s^2")
    accel_nis = property(itemgetter(3))
    accel_sigma = property(itemgetter(4))
    accel_status = property(itemgetter(5))
    yaw_innovation = property(itemgetter(6))
    yaw_nis = property(itemgetter(7))
    yaw_status = property(itemgetter(8))
    at_rest = property(itemgetter(9))
    bias = _vec_property(11, "gyro-bias estimate after the update (3,), rad/s")
    pose_innovation = _vec_property(12, "log(R^T R_pose) (3,), rad, NaN without a pose")
    pose_nis = property(itemgetter(13))
    pose_status = property(itemgetter(14))

    @property
    def covariance(self) -> np.ndarray:
        """Error-state covariance after the update (6, 6)."""
        c = self[10]
        return cov_matrix(c) if type(c) is tuple else c.copy()

    def log_fields(self) -> tuple:
        """The innovations as a log row on plain floats, without the arrays the properties
        build: (accel_innovation x, y, z, accel_status, pose_innovation x, y, z (NaN when
        the pose is absent), pose_nis, pose_status)."""
        pose = self[12] if self[14] != "absent" else _NAN3
        return (*self[2], self[5], *pose, self[13], self[14])

    @property
    def accel_rejected(self) -> bool:
        return self[5] in ("norm-gate", "chi2-gate")

    @property
    def yaw_rejected(self) -> bool:
        return self[8] in ("chi2-gate", "singular")
