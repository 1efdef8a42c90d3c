"""Attitude estimators behind one interface (docs/estimation.md).

``estimate(t, gyro, accel, yaw=None, method="mekf", **settings) -> Rotation`` runs one method
over a recording; ``make_estimator(method, **settings)`` gives the per-sample object
(``update(t, gyro, accel, yaw=None) -> Rotation``, ``reset(...)``). Methods: ``seed-ekf``
(the seed's EKF, kept to reproduce its failure), ``mekf`` (ours), and the baselines
``imufusion`` and ``vqf`` (the ``baselines`` extra).
"""

from __future__ import annotations

from scipy.spatial.transform import Rotation

from spmctl.errors import ConfigError
from spmctl.estimation.base import Estimator, check_batch
from spmctl.estimation.baselines import ImuFusion, ImuFusionSettings, Vqf, VqfSettings
from spmctl.estimation.mekf import Mekf, MekfSettings, MekfStep
from spmctl.estimation.seed_ekf import SeedEkf, SeedEkfSettings

__all__ = [
    "METHODS",
    "Estimator",
    "estimate",
    "make_estimator",
    "Mekf",
    "MekfSettings",
    "MekfStep",
    "SeedEkf",
    "SeedEkfSettings",
    "ImuFusion",
    "ImuFusionSettings",
    "Vqf",
    "VqfSettings",
]

METHODS: dict[str, type[Estimator]] = {
    "seed-ekf": SeedEkf,
    "mekf": Mekf,
    "imufusion": ImuFusion,
    "vqf": Vqf,
}
"""Estimator classes by method name."""


def make_estimator(method: str = "mekf", **settings) -> Estimator:
    """A fresh estimator of ``method`` with settings overrides (unknown names are rejected)."""
    try:
        cls = METHODS[method]
    except (KeyError, TypeError):
        raise ConfigError(f"unknown estimation method {method!r}; known: "
                          f"{sorted(METHODS)}") from None
    return cls(**settings)


def estimate(t, gyro, accel, yaw=None, method: str = "mekf", **settings) -> Rotation:
    """Estimate the attitude (body -> base) at every sample of a recording.

    t: sample times (s), shape (N,), strictly increasing (intervals are taken from it).
    gyro: body-frame angular velocity (rad/s), (N, 3). accel: body-frame specific force
    (m/s^2), (N, 3), reading +g along the body's up axis at rest. yaw: ZYX yaw (rad), (N,),
    NaN where there is no measurement, or None. settings: fields of the method's settings
    dataclass. Returns a stacked ``Rotation`` of N estimates.
    """
    est = make_estimator(method, **settings)
    t, gyro, accel, yaw = check_batch(t, gyro, accel, yaw)
    return est.run(t, gyro, accel, yaw)
