"""Kinematic calibration: the as-built geometry identified from a recorded session against
motion capture (``spmctl calibrate``, docs/calibration.md).

The firmware knows its actuator angles only as counts since homing,
``theta_fw = actuator_origin + counts * step_rad`` (rad, the nominal convention of
``CoaxialSPM``). The model identified here maps them to what the motion capture sees::

    R_mocap = F . GeneralSPM(alpha1_i, alpha2_i, beta_i, eta_i).fpk(theta_fw + zero) . G

* ``alpha1_i, alpha2_i, beta_i`` (rad, 9 numbers): per-limb link angles;
  ``eta_1, eta_2`` (rad): platform-joint azimuths of limbs 1 and 2 (``eta_0`` stays at 0: a
  common azimuth error is a turn of the platform about its own z, which ``G`` takes);
* ``zero`` (rad, (3,)): where the actuators physically are when the count is 0 minus where
  the firmware thinks they are (``actuator_origin``). Homing ends where the IMU says "level",
  so this carries the IMU's mounting and bias error as well as the pulleys' zero errors; both
  are constant for one device, so calibration absorbs them. The common part of ``zero`` is a
  turn about the actuator axis and trades exactly with the yaw of ``F`` (a gauge): a weak prior
  fixes it;
* ``F`` = ``mocap_from_base``: the motion capture's analysis frame (lab vertical, yaw from the
  markers) from the mechanism's base frame; ``G`` = ``platform_from_markers``: the mechanism's
  platform frame from the frame the marker layout defines.

The fit (``calibrate``): telemetry ticks (counts at device times) are paired with the mocap
orientation interpolated at each tick's mocap time; device time maps to host time by a linear
fit of the clock queries, host time to mocap time by a polynomial whose coefficients are fitted
together with the geometry (the MCU clock's warming is not linear; the coarse start comes from
cross-correlating angular speed, which neither ``F`` nor ``G`` changes). Robust nonlinear least
squares (``scipy.optimize.least_squares``, soft-L1) on the rotation-vector residuals
``log(R_mocap^-1 . model)`` with an analytic Jacobian (implicit differentiation of the loop
closures), plus a weak Tikhonov prior towards the nominal geometry.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
from scipy.ndimage import median_filter
from scipy.signal import correlate
from scipy.spatial.transform import Rotation

from spmctl.analysis.markers import orientation_from_markers
from spmctl.analysis.mocap import is_vicon_csv, read_orientation_csv, read_vicon_csv
from spmctl.analysis.runfolder import read_run_folder
from spmctl.errors import KinematicsError, SpmError, UnreachableError
from spmctl.kinematics.general import GeneralSPM
from spmctl.kinematics.spm import CoaxialSPM, newton_update_scalar, quat_xyzw_from_matrix

__all__ = [
    "STEP_RAD",
    "CalibrationError",
    "CalibrationSettings",
    "SessionData",
    "Calibration",
    "read_session",
    "calibrate",
    "calibrate_session",
    "evaluate",
    "theta_from_counts",
]

STEP_RAD = 2.0 * math.pi / (200 * 4 * 5.2)
"""One actuator microstep (rad): 200 steps/rev, 4 microsteps, pulley ratio 5.2."""

FORMAT = "spmctl-calibration"
VERSION = 1
_ETA = 2.0 * np.pi * np.arange(3) / 3.0
_HOME_STATE = 1  # protocol.DeviceState.HOME
_N_GEOM = 14  # a1 (3), a2 (3), beta (3), eta_1, eta_2, zero (3)
_GEOM_NAMES = ("alpha1", "alpha2", "beta", "eta", "zero_offset")


class CalibrationError(SpmError, ValueError):
    """Input that cannot be calibrated from (missing files, too little data, no motion), or a
    calibration file that cannot be read."""


@dataclass(frozen=True)
class CalibrationSettings:
    """How ``calibrate`` pairs and fits.

    max_pairs: most telemetry ticks used (evenly subsampled in time beyond it).
    min_pairs: fewest paired ticks for a fit (a 20 s session gives ~1200).
    max_gap_s: ticks whose mocap time falls in a gap between orientation samples longer than
        this (s) are left out (dropouts, frames with too few markers).
    time_degree: degree of the host time -> mocap time polynomial (1: offset and rate; 2 also
        takes the MCU clock's warming drift that a linear clock fit leaves).
    link_prior_deg: 1-sigma of the prior on each link angle and azimuth around nominal (deg):
        weak (4x the 0.5 deg build tolerance of the worst preset), so the data decide wherever
        they carry information; it only settles combinations the session does not excite.
    zero_prior_deg: 1-sigma of the prior on each actuator zero offset (deg); it fixes the
        common part, which trades exactly with the yaw of F.
    loss: ``least_squares`` loss ("soft_l1" against mocap outliers, "linear" for plain LSQ).
    f_scale_rad: residual (rad) beyond which the loss discounts; None: 3x the robust residual
        sigma of the previous pass (0.01 rad in the first pass).
    sigma_floor_rad: lower bound of the residual sigma (rad) that scales the prior rows.
    bound_deg: box bound on every geometric parameter's distance from nominal (deg).
    mocap_vertical, mocap_layout, center_marker, plus_y_marker: how marker exports become
        orientations (``analysis.markers.orientation_from_markers``: ``vertical``,
        ``reference``, ``center``, ``plus_y``); they define the frame F maps into, so the
        analysis that judges the calibrated firmware must use the same ones.
    """

    max_pairs: int = 1500
    min_pairs: int = 100
    max_gap_s: float = 0.05
    time_degree: int = 2
    link_prior_deg: float = 2.0
    zero_prior_deg: float = 2.0
    loss: str = "soft_l1"
    f_scale_rad: float | None = None
    sigma_floor_rad: float = 1e-5
    bound_deg: float = 10.0
    mocap_vertical: str = "lab"
    mocap_layout: str = "median"
    center_marker: str = "Center"
    plus_y_marker: str = "+Y"

    def __post_init__(self):
        if not isinstance(self.max_pairs, int) or self.max_pairs < 10:
            raise ValueError(f"max_pairs must be an integer >= 10, got {self.max_pairs!r}")
        if not isinstance(self.min_pairs, int) or not 10 <= self.min_pairs <= self.max_pairs:
            raise ValueError(f"min_pairs must be an integer in [10, max_pairs], got "
                             f"{self.min_pairs!r}")
        if not self.max_gap_s > 0:
            raise ValueError(f"max_gap_s must be positive (s), got {self.max_gap_s!r}")
        if self.time_degree not in (1, 2, 3):
            raise ValueError(f"time_degree must be 1, 2 or 3, got {self.time_degree!r}")
        for name in ("link_prior_deg", "zero_prior_deg", "sigma_floor_rad", "bound_deg"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}")
        if self.f_scale_rad is not None and not self.f_scale_rad > 0:
            raise ValueError(f"f_scale_rad must be positive (rad) or None, got "
                             f"{self.f_scale_rad!r}")
        if self.loss not in ("linear", "soft_l1", "huber", "cauchy"):
            raise ValueError(f"unknown loss {self.loss!r}")
        if self.mocap_vertical not in ("lab", "markers"):
            raise ValueError(f"mocap_vertical must be 'lab' or 'markers', got "
                             f"{self.mocap_vertical!r}")
        if self.mocap_layout not in ("median", "first"):
            raise ValueError(f"mocap_layout must be 'median' or 'first', got "
                             f"{self.mocap_layout!r}")


def theta_from_counts(counts, origin: float, step_rad: float = STEP_RAD) -> np.ndarray:
    """The firmware's actuator angles (rad): ``origin + counts * step_rad``; counts (3,) or
    (N, 3) microsteps since homing."""
    c = np.asarray(counts, dtype=float)
    if c.shape[-1:] != (3,) or c.ndim > 2:
        raise ValueError(f"counts must have shape (3,) or (N, 3), got {c.shape}")
    return origin + c * step_rad


# ------------------------------------------------------------------------ SO(3) helpers
def _hat(v: np.ndarray) -> np.ndarray:
    """Skew matrices (N, 3, 3) of vectors (N, 3)."""
    k = np.zeros(v.shape[:-1] + (3, 3))
    k[..., 0, 1], k[..., 0, 2] = -v[..., 2], v[..., 1]
    k[..., 1, 0], k[..., 1, 2] = v[..., 2], -v[..., 0]
    k[..., 2, 0], k[..., 2, 1] = -v[..., 1], v[..., 0]
    return k


def _exp(v: np.ndarray) -> np.ndarray:
    """exp(hat(v)) for rotation vectors (N, 3) -> (N, 3, 3)."""
    th2 = np.einsum("...i,...i->...", v, v)
    small = th2 < 1e-12
    th = np.sqrt(np.where(small, 1.0, th2))
    a = np.where(small, 1.0 - th2 / 6.0, np.sin(th) / th)
    b = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(th)) / (th * th))
    k = _hat(v)
    return np.eye(3) + a[..., None, None] * k + b[..., None, None] * (k @ k)


def _log(m: np.ndarray) -> np.ndarray:
    """Rotation vectors (N, 3) of rotation matrices (N, 3, 3)."""
    return Rotation.from_quat(quat_xyzw_from_matrix(m)).as_rotvec().reshape(-1, 3)


def _jl(v: np.ndarray) -> np.ndarray:
    """Left Jacobian of SO(3): exp(hat(v + d)) ~ exp(hat(J_l(v) d)) exp(hat(v))."""
    th2 = np.einsum("...i,...i->...", v, v)
    small = th2 < 1e-8
    th = np.sqrt(np.where(small, 1.0, th2))
    a = np.where(small, 0.5 - th2 / 24.0, (1.0 - np.cos(th)) / (th * th))
    b = np.where(small, 1.0 / 6.0 - th2 / 120.0, (th - np.sin(th)) / (th * th * th))
    k = _hat(v)
    return np.eye(3) + a[..., None, None] * k + b[..., None, None] * (k @ k)


def _jl_inv(v: np.ndarray) -> np.ndarray:
    """Inverse left Jacobian: log(exp(hat(d)) exp(hat(v))) ~ v + J_l^-1(v) d."""
    th2 = np.einsum("...i,...i->...", v, v)
    small = th2 < 1e-8
    th = np.sqrt(np.where(small, 1.0, th2))
    c = np.where(small, 1.0 / 12.0 + th2 / 720.0,
                 1.0 / (th * th) - (1.0 + np.cos(th)) / (2.0 * th * np.sin(th)))
    k = _hat(v)
    return np.eye(3) - 0.5 * k + c[..., None, None] * (k @ k)


def _project_so3(m: np.ndarray) -> np.ndarray:
    """Nearest rotation matrix (Frobenius) to a 3x3 matrix."""
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    return u @ np.diag([1.0, 1.0, d]) @ vt


# ------------------------------------------------------------------------ the model
def _check_rotation(rot, name: str) -> Rotation:
    if not isinstance(rot, Rotation):
        raise TypeError(f"{name} must be a scipy Rotation, got {type(rot).__name__}")
    return rot


def _vec3(x, name: str) -> np.ndarray:
    a = np.asarray(x, dtype=float)
    if a.shape != (3,):
        a = np.broadcast_to(a, (3,)).copy() if a.ndim == 0 else a
    if a.shape != (3,) or not np.all(np.isfinite(a)):
        raise ValueError(f"{name} must be 3 finite numbers (rad), got {x!r}")
    return a.copy()


@dataclass(frozen=True, eq=False)
class Calibration:
    """An identified (or nominal) kinematic model of one device.

    alpha1, alpha2, beta, eta: per-limb link angles and platform-joint azimuths (rad, (3,));
    zero_offset: actuator zero offsets (rad, (3,)), physical minus firmware angle;
    mocap_from_base (F), platform_from_markers (G): constant rotations (see the module doc);
    nominal: the nominal link angles (alpha1, alpha2, beta) (rad) the firmware was built with;
    actuator_origin: the firmware's actuator angle at count 0 (rad); step_rad: one microstep
    (rad); std: 1-sigma of each identified parameter (same keys and units as the values, rad;
    F and G as rotation vectors); fit: figures of the fit (residual RMS before and after, rad;
    time alignment); meta: where the data came from.
    """

    alpha1: np.ndarray
    alpha2: np.ndarray
    beta: np.ndarray
    eta: np.ndarray
    zero_offset: np.ndarray
    mocap_from_base: Rotation
    platform_from_markers: Rotation
    nominal: tuple[float, float, float]
    actuator_origin: float
    step_rad: float = STEP_RAD
    std: dict = field(default_factory=dict)
    fit: dict = field(default_factory=dict)
    meta: dict = field(default_factory=dict)

    def __post_init__(self):
        for name in _GEOM_NAMES:
            object.__setattr__(self, name, _vec3(getattr(self, name), name))
        for name in ("mocap_from_base", "platform_from_markers"):
            r = _check_rotation(getattr(self, name), name)
            if not r.single:
                raise ValueError(f"{name} must be a single rotation")
        nom = tuple(float(x) for x in self.nominal)
        if len(nom) != 3 or not all(math.isfinite(x) for x in nom):
            raise ValueError(f"nominal must be (alpha1, alpha2, beta) in rad, got "
                             f"{self.nominal!r}")
        object.__setattr__(self, "nominal", nom)
        if not (math.isfinite(self.actuator_origin) and self.step_rad > 0):
            raise ValueError(f"actuator_origin ({self.actuator_origin!r}) must be finite and "
                             f"step_rad ({self.step_rad!r}) positive")

    # ---------------------------------------------------------------- construction
    @classmethod
    def from_nominal(cls, spm: CoaxialSPM | None = None, step_rad: float = STEP_RAD
                     ) -> "Calibration":
        """The model the firmware has without calibration: nominal geometry, no zero offsets,
        F = G = identity."""
        spm = CoaxialSPM.device() if spm is None else spm
        a1, a2, b = spm.link_angles
        return cls(np.full(3, a1), np.full(3, a2), np.full(3, b), _ETA.copy(), np.zeros(3),
                   Rotation.identity(), Rotation.identity(), (a1, a2, b),
                   float(spm.actuator_origin), step_rad, meta={"kind": "nominal"})

    @classmethod
    def from_mechanism(cls, mech: GeneralSPM, nominal: CoaxialSPM, zero_offset=None,
                       mocap_from_base: Rotation | None = None,
                       platform_from_markers: Rotation | None = None,
                       step_rad: float = STEP_RAD) -> "Calibration":
        """A model from a known per-limb geometry (for example a twin's truth)."""
        return cls(mech.alpha1, mech.alpha2, mech.beta, mech.eta,
                   np.zeros(3) if zero_offset is None else zero_offset,
                   mocap_from_base or Rotation.identity(),
                   platform_from_markers or Rotation.identity(), nominal.link_angles,
                   float(nominal.actuator_origin), step_rad, meta={"kind": "given"})

    @cached_property
    def mechanism(self) -> GeneralSPM:
        """The identified geometry as a ``GeneralSPM`` (its ``zero_offset`` is informative:
        ``model`` adds the offsets to the firmware's angles itself)."""
        return GeneralSPM(self.alpha1, self.alpha2, self.beta, self.eta, self.zero_offset)

    @cached_property
    def _fmat(self) -> np.ndarray:
        return self.mocap_from_base.as_matrix()

    @cached_property
    def _scalar(self) -> tuple:
        m = self.mechanism
        return (m._s1.tolist(), m._c1.tolist(), m._c2.tolist(), _ETA.tolist(),
                [tuple(r) for r in m.v_home.tolist()], m._home_det_sign)

    # ---------------------------------------------------------------- the pose map
    def theta_from_counts(self, counts) -> np.ndarray:
        """Firmware actuator angles (rad) of step counts since homing, (3,) or (N, 3)."""
        return theta_from_counts(counts, self.actuator_origin, self.step_rad)

    def base_pose(self, theta_fw, guess: Rotation | None = None) -> Rotation:
        """The mechanism's own pose (platform -> base, no F, G) for firmware angles (rad)."""
        t = np.asarray(theta_fw, dtype=float)
        if t.shape[-1:] != (3,) or t.ndim > 2:
            raise ValueError(f"theta_fw must have shape (3,) or (N, 3), got {t.shape}")
        phys = t + self.zero_offset
        if t.ndim == 1:
            g = None if guess is None else _check_rotation(guess, "guess").as_matrix()
            if g is not None and g.ndim == 2:
                m = _newton_scalar(self._scalar, phys.tolist(), g.ravel().tolist())
                if m is not None:
                    return Rotation.from_quat(quat_xyzw_from_matrix(np.reshape(m, (3, 3))))
            return self.mechanism.fpk(phys)
        return self.mechanism.fpk(phys, guess=guess)

    def model(self, theta_fw, guess: Rotation | None = None) -> Rotation:
        """The platform orientation as the motion capture sees it, ``F . fpk(theta_fw +
        zero) . G``, for firmware actuator angles ``theta_fw`` (rad, (3,) -> single Rotation,
        (N, 3) time-ordered -> stacked).

        ``guess``: for one set of angles, the previous output of ``model`` (warm start: a
        control loop's tick costs a few tens of µs); a far or missing guess falls back to the
        global solve. Raises ``KinematicsError`` where the identified mechanism has no pose.
        """
        g = None
        if guess is not None:
            g = _check_rotation(guess, "guess")
            g = self.mocap_from_base.inv() * g * self.platform_from_markers.inv()
        base = self.base_pose(theta_fw, g)
        return self.mocap_from_base * base * self.platform_from_markers

    def model_counts(self, counts, guess: Rotation | None = None) -> Rotation:
        """``model`` of step counts since homing."""
        return self.model(self.theta_from_counts(counts), guess)

    def ipk(self, rot: Rotation, reference=None) -> np.ndarray:
        """Firmware actuator angles (rad, (3,) or (N, 3)) that put the platform at ``rot`` (as
        the motion capture sees it): the inverse of ``model``. ``reference``: firmware angles
        near which to pick the representative (default the actuator origin)."""
        _check_rotation(rot, "rot")
        base = self.mocap_from_base.inv() * rot * self.platform_from_markers.inv()
        theta = self.mechanism.ipk(base) - self.zero_offset
        ref = np.broadcast_to(np.full(3, self.actuator_origin) if reference is None
                              else np.asarray(reference, dtype=float), theta.shape)
        return ref + (theta - ref + np.pi) % (2.0 * np.pi) - np.pi

    def jacobian(self, rot: Rotation) -> np.ndarray:
        """J with ``theta_fw_dot = J @ omega`` (rad/s), ``omega`` the platform's angular
        velocity in the motion-capture frame; (3, 3) or (N, 3, 3). Per limb the closure
        gives ``((u x w_i) . v_i) theta_i_dot = (w_i x v_i) . omega_base``, and
        ``omega_base = F^T omega``. Raises ``UnreachableError`` outside the workspace."""
        _check_rotation(rot, "rot")
        theta = np.asarray(self.ipk(rot), dtype=float).reshape(-1, 3)
        base = self.mocap_from_base.inv() * rot * self.platform_from_markers.inv()
        m = base.as_matrix().reshape(-1, 3, 3)
        mech = self.mechanism
        v = np.einsum("nij,kj->nki", m, mech.v_home)
        w = mech.intermediate_axes(theta + self.zero_offset)
        a = np.cross(w, v)
        b = w[..., 1] * v[..., 0] - w[..., 0] * v[..., 1]  # (u x w) . v with u = -z
        j = a / b[..., None] @ self._fmat.T
        return j[0] if rot.single else j

    def residuals(self, theta_fw, rot_mocap: Rotation) -> np.ndarray:
        """Rotation vectors (N, 3) of ``R_mocap^-1 . model(theta_fw)`` (rad), body frame."""
        _check_rotation(rot_mocap, "rot_mocap")
        t = np.asarray(theta_fw, dtype=float).reshape(-1, 3)
        if len(t) != len(rot_mocap):
            raise ValueError(f"{len(t)} actuator sets for {len(rot_mocap)} orientations")
        return (rot_mocap.inv() * self.model(t)).as_rotvec().reshape(-1, 3)

    # ---------------------------------------------------------------- files
    def to_dict(self) -> dict:
        """A JSON-ready dict; every field names its unit."""
        d = {"format": FORMAT, "version": VERSION,
             "units": "angles in rad; rotations as quaternions (x, y, z, w)",
             "model": "R_mocap = F * GeneralSPM(alpha1, alpha2, beta, eta).fpk(theta_fw + "
                      "zero_offset) * G; theta_fw = actuator_origin + counts * step",
             "nominal_rad": {"alpha1": self.nominal[0], "alpha2": self.nominal[1],
                             "beta": self.nominal[2]},
             "actuator_origin_rad": self.actuator_origin, "step_rad": self.step_rad}
        for name in _GEOM_NAMES:
            d[f"{name}_rad"] = getattr(self, name).tolist()
        d["mocap_from_base_quat_xyzw"] = self.mocap_from_base.as_quat().tolist()
        d["platform_from_markers_quat_xyzw"] = self.platform_from_markers.as_quat().tolist()
        d["std_rad"] = _jsonable(self.std)
        d["fit"] = _jsonable(self.fit)
        d["meta"] = _jsonable(self.meta)
        return d

    @classmethod
    def from_dict(cls, d: dict, source: str = "calibration") -> "Calibration":
        """Inverse of ``to_dict``; raises ``CalibrationError`` naming a missing or bad key."""
        if not isinstance(d, dict) or d.get("format") != FORMAT:
            raise CalibrationError(f"{source}: not a {FORMAT} file (format "
                                   f"{d.get('format') if isinstance(d, dict) else None!r})")
        if d.get("version") != VERSION:
            raise CalibrationError(f"{source}: version {d.get('version')!r} is not "
                                   f"{VERSION}")

        def get(key):
            if key not in d:
                raise CalibrationError(f"{source}: missing key {key!r}")
            return d[key]

        try:
            nom = get("nominal_rad")
            kw = {name: np.asarray(get(f"{name}_rad"), dtype=float) for name in _GEOM_NAMES}
            f = Rotation.from_quat(np.asarray(get("mocap_from_base_quat_xyzw"), dtype=float))
            g = Rotation.from_quat(np.asarray(get("platform_from_markers_quat_xyzw"),
                                              dtype=float))
            return cls(**kw, mocap_from_base=f, platform_from_markers=g,
                       nominal=(nom["alpha1"], nom["alpha2"], nom["beta"]),
                       actuator_origin=float(get("actuator_origin_rad")),
                       step_rad=float(get("step_rad")), std=dict(d.get("std_rad", {})),
                       fit=dict(d.get("fit", {})), meta=dict(d.get("meta", {})))
        except (TypeError, ValueError, KeyError) as exc:
            if isinstance(exc, CalibrationError):
                raise
            raise CalibrationError(f"{source}: bad value: {exc}") from None

    def save(self, path: str | Path) -> Path:
        """Write the calibration as JSON (``to_dict``)."""
        from spmctl.files import OutputError, write_text

        try:
            return write_text(path, json.dumps(self.to_dict(), indent=2) + "\n")
        except OutputError as exc:
            raise CalibrationError(str(exc)) from None

    @classmethod
    def load(cls, path: str | Path) -> "Calibration":
        """Read a file written by ``save``."""
        path = Path(path)
        try:
            d = json.loads(path.read_text(encoding="utf-8"))
        except OSError as exc:
            raise CalibrationError(f"cannot read {path}: {exc.strerror}") from None
        except json.JSONDecodeError as exc:
            raise CalibrationError(f"{path}: not JSON ({exc})") from None
        return cls.from_dict(d, str(path))

    def parameter_table(self) -> list[dict]:
        """One row per identified parameter: name, value, nominal, delta, std (rad)."""
        nominal = {"alpha1": np.full(3, self.nominal[0]), "alpha2": np.full(3, self.nominal[1]),
                   "beta": np.full(3, self.nominal[2]), "eta": _ETA, "zero_offset": np.zeros(3)}
        rows = []
        for name in _GEOM_NAMES:
            std = self.std.get(name)
            for i in range(3):
                val, nom = float(getattr(self, name)[i]), float(nominal[name][i])
                rows.append({"name": f"{name}[{i}]", "value_rad": val, "nominal_rad": nom,
                             "delta_rad": val - nom,
                             "std_rad": None if std is None else std[i]})
        for name in ("mocap_from_base", "platform_from_markers"):
            rv = getattr(self, name).as_rotvec()
            std = self.std.get(name)
            for i, ax in enumerate("xyz"):
                rows.append({"name": f"{name}.rotvec_{ax}", "value_rad": float(rv[i]),
                             "nominal_rad": 0.0, "delta_rad": float(rv[i]),
                             "std_rad": None if std is None else std[i]})
        return rows


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.floating, np.integer)):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _newton_scalar(consts: tuple, theta: list, m: list) -> list | None:
    """Newton on SO(3) for one pose of a per-limb geometry in plain floats (numpy's per-call
    cost dominates at 3x3); the same iteration and acceptance as ``GeneralSPM._newton``.
    Returns the matrix (9 floats, row-major) in the device's assembly mode, or None."""
    s1, c1, c2, eta, vh, det_sign = consts
    phis = [e - t for e, t in zip(eta, theta)]
    w = [(s1[i] * math.cos(phis[i]), s1[i] * math.sin(phis[i]), -c1[i]) for i in range(3)]
    for _ in range(21):
        v = [(m[0] * a + m[1] * b + m[2] * c, m[3] * a + m[4] * b + m[5] * c,
              m[6] * a + m[7] * b + m[8] * c) for a, b, c in vh]
        r = [w[i][0] * v[i][0] + w[i][1] * v[i][1] + w[i][2] * v[i][2] - c2[i] for i in range(3)]
        j = [(vi[1] * wi[2] - vi[2] * wi[1], vi[2] * wi[0] - vi[0] * wi[2],
              vi[0] * wi[1] - vi[1] * wi[0]) for vi, wi in zip(v, w)]
        det = (j[0][0] * (j[1][1] * j[2][2] - j[1][2] * j[2][1])
               - j[0][1] * (j[1][0] * j[2][2] - j[1][2] * j[2][0])
               + j[0][2] * (j[1][0] * j[2][1] - j[1][1] * j[2][0]))
        if max(abs(r[0]), abs(r[1]), abs(r[2])) < 1e-13:
            break
        if abs(det) < 1e-14:
            return None
        m, _ = newton_update_scalar(j, r, det, m, 0.3)  # 0.3 rad, as the batch solver
    else:
        return None
    if max(abs(r[0]), abs(r[1]), abs(r[2])) > 1e-10 or m[8] <= 0.0:
        return None
    for i in range(3):  # working mode: B_i = (u x w_i) . v_i < 0
        if w[i][1] * v[i][0] - w[i][0] * v[i][1] >= 0.0:
            return None
    if math.copysign(1.0, -det) != det_sign:  # det A = -det(v_i x w_i): home side
        return None
    return m


# ------------------------------------------------------------------------ session data
@dataclass(frozen=True)
class SessionData:
    """One recorded session, ready to pair.

    t_device: telemetry tick times (s, MCU clock) after homing (N,); t_host: the same ticks on
    the host clock (s) through ``host_from_device`` (N,); counts: step counts since homing
    (N, 3); measured: the motion capture's orientation (``analysis.mocap``);
    host_from_device: (offset s, rate) of ``t_host = offset + rate * t_device``; info: how the
    data were read (rows used, the clock source, the mocap file).
    """

    t_device: np.ndarray
    t_host: np.ndarray
    counts: np.ndarray
    measured: object
    host_from_device: tuple[float, float]
    info: dict = field(default_factory=dict)


def _fit_host_from_device(t_dev: np.ndarray, t_host: np.ndarray) -> tuple[float, float]:
    """Robust line t_host = a + b t_device (two passes, residuals beyond 5 MAD dropped)."""
    keep = np.ones(len(t_dev), dtype=bool)
    coef = None
    for _ in range(2):
        coef = np.polyfit(t_dev[keep], t_host[keep], 1)
        r = t_host - np.polyval(coef, t_dev)
        mad = float(np.median(np.abs(r[keep] - np.median(r[keep])))) * 1.4826
        keep = np.abs(r - np.median(r[keep])) <= max(5.0 * mad, 1e-4)
        if keep.sum() < 2:
            break
    return float(coef[1]), float(coef[0])


def read_session(run_dir: str | Path, mocap: str | Path,
                 settings: CalibrationSettings | None = None) -> SessionData:
    """Read a host run folder (telemetry.csv, clock.csv) and a motion-capture file (VICON
    Nexus CSV or a CSV of time and orientation). Raises ``CalibrationError`` (or the readers'
    ``RunFolderError`` / ``MocapFormatError``, all ``ValueError``) naming what is wrong."""
    s = settings or CalibrationSettings()
    run_dir, mocap = Path(run_dir), Path(mocap)
    if not run_dir.is_dir():
        raise CalibrationError(f"run folder {run_dir} is not a folder")
    if not (run_dir / "telemetry.csv").is_file():
        raise CalibrationError(f"{run_dir} has no telemetry.csv: not a host run folder")
    if not mocap.is_file():
        raise CalibrationError(f"motion-capture file {mocap} does not exist")
    rf = read_run_folder(run_dir)
    tel = rf.telemetry
    if len(tel) == 0:
        raise CalibrationError(f"{run_dir / 'telemetry.csv'} holds no rows")
    home = np.flatnonzero(tel.state == _HOME_STATE)
    # counts restart at 0 when homing ends: use the ticks after the last HOME row (+1 tick)
    first = int(home[-1]) + 2 if home.size else 0
    info = {"run_dir": str(run_dir), "mocap": str(mocap), "telemetry_rows": len(tel),
            "homed_in_session": bool(home.size)}
    t_dev = tel.t_device[first:]
    t_h = tel.t_host[first:]
    counts = tel.counts[first:]
    if len(t_dev) < 2:
        raise CalibrationError(f"{run_dir / 'telemetry.csv'}: no telemetry after homing "
                               f"(homing ends at row {first})")
    bad = np.flatnonzero(np.diff(t_dev) <= 0)
    if bad.size:
        raise CalibrationError(f"{run_dir / 'telemetry.csv'}: t_device does not increase at "
                               f"data row {first + int(bad[0]) + 2} "
                               f"({t_dev[bad[0] + 1]:.6f} s)")
    if not (np.all(np.isfinite(t_dev)) and np.all(np.isfinite(t_h))):
        raise CalibrationError(f"{run_dir / 'telemetry.csv'}: non-finite times")
    # device time -> host time
    c = rf.clock
    src = "telemetry t_host"
    if len(c.get("t_device", [])) >= 2:
        mid = 0.5 * (c["t_host_send"] + c["t_host_recv"])
        rtt = c["t_host_recv"] - c["t_host_send"]
        ok = np.isfinite(mid) & np.isfinite(c["t_device"]) & (rtt >= 0)
        if ok.sum() >= 2:
            lim = np.median(rtt[ok]) + max(3.0 * np.median(np.abs(rtt[ok] - np.median(rtt[ok]))),
                                           1e-3)
            ok &= rtt <= lim
        if ok.sum() >= 2 and np.ptp(c["t_device"][ok]) >= 1.0:
            offset, rate = _fit_host_from_device(c["t_device"][ok], mid[ok])
            src = f"clock.csv ({int(ok.sum())} round trips)"
    if src == "telemetry t_host":
        offset, rate = _fit_host_from_device(tel.t_device, tel.t_host)
    if not 0.9 < rate < 1.1:
        raise CalibrationError(f"device clock runs at {rate:.4f} host seconds per second: "
                               "the clock records are inconsistent")
    info["clock_source"] = src
    info["ticks_after_homing"] = len(t_dev)
    if is_vicon_csv(mocap):
        markers = read_vicon_csv(mocap)
        measured = orientation_from_markers(markers, center=s.center_marker,
                                            plus_y=s.plus_y_marker, reference=s.mocap_layout,
                                            vertical=s.mocap_vertical)
        info["mocap_format"] = "vicon"
        info["mocap_frames"] = len(markers)
    else:
        measured = read_orientation_csv(mocap)
        info["mocap_format"] = "orientation"
    info["mocap_samples"] = len(measured)
    return SessionData(t_dev, offset + rate * t_dev, counts, measured, (offset, rate), info)


# ------------------------------------------------------------------------ the fit
class _Track:
    """The measured orientation, interpolated on SO(3) (constant body rate between samples,
    i.e. Slerp), with the body rate and the gap length at each query."""

    def __init__(self, t: np.ndarray, rot: Rotation):
        self.t = np.asarray(t, dtype=float)
        self.m = rot.as_matrix().reshape(-1, 3, 3)
        self.h = np.diff(self.t)
        rel = np.einsum("nji,njk->nik", self.m[:-1], self.m[1:])
        self.w = _log(rel) / self.h[:, None]  # body rate per interval (rad/s)

    def __call__(self, tq: np.ndarray):
        j = np.clip(np.searchsorted(self.t, tq, side="right") - 1, 0, len(self.t) - 2)
        dt = np.asarray(tq, dtype=float) - self.t[j]
        return self.m[j] @ _exp(self.w[j] * dt[:, None]), self.w[j], self.h[j], j

    def covered(self, tq: np.ndarray, max_gap_s: float, margin_s: float = 0.0) -> np.ndarray:
        j = np.clip(np.searchsorted(self.t, tq, side="right") - 1, 0, len(self.t) - 2)
        inside = (tq >= self.t[0] + margin_s) & (tq <= self.t[-1] - margin_s)
        return inside & (self.h[j] <= max_gap_s + 1e-9)


def _speed(m: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Angular speed (rad/s) between consecutive orientations, at the midpoints."""
    rel = np.einsum("nji,njk->nik", m[:-1], m[1:])
    return 0.5 * (t[1:] + t[:-1]), np.linalg.norm(_log(rel), axis=1) / np.diff(t)


def _coarse_offset(t_host: np.ndarray, m_model: np.ndarray, track: _Track) -> float:
    """Offset (s) with t_mocap ~ t_host + offset from the normalised cross-correlation of the
    angular speeds of the model (nominal FK of the counts) and of the motion capture: the
    angular speed is the same in any fixed frame and any body frame, so F and G do not
    matter here."""
    h = 0.01
    for what, span in (("telemetry", t_host[-1] - t_host[0]), ("motion capture",
                                                               track.t[-1] - track.t[0])):
        if not span / h < 5e6:  # 14 h: frame numbers or times that jump, not a session
            raise CalibrationError(f"the {what} spans {span:.6g} s: too long to align")
    tf, sf = _speed(m_model, t_host)
    gf = np.arange(tf[0], tf[-1], h)
    f = np.interp(gf, tf, sf)
    # mocap: the rotation over +-0.02 s of a uniform resampling (less noise than frame to frame)
    gm = np.arange(track.t[0] + 0.02, track.t[-1] - 0.02, h)
    if len(gm) < 10 or len(gf) < 10:
        raise CalibrationError("the recording or the telemetry is too short to align")
    ma, _, _, _ = track(gm - 0.02)
    mb, _, _, _ = track(gm + 0.02)
    sm = np.linalg.norm(_log(np.einsum("nji,njk->nik", ma, mb)), axis=1) / 0.04
    # a running median over 0.11 s removes the spikes of single bad frames (and a tick's
    # quantisation) without moving the edges that fix the alignment
    sm, f = median_filter(sm, size=11, mode="nearest"), median_filter(f, size=11, mode="nearest")
    f = f - f.mean()
    energy = float(f @ f)
    if energy <= 1e-12 or np.ptp(sm) <= 1e-9:
        raise CalibrationError("no motion in the telemetry or the motion capture to align on")
    n = len(f)
    pad = n // 4
    m = np.concatenate([np.full(pad, sm[0]), sm, np.full(pad, sm[-1])])
    if len(m) < n:
        raise CalibrationError(f"the motion capture ({track.t[-1] - track.t[0]:.1f} s) is much "
                               f"shorter than the session ({t_host[-1] - t_host[0]:.1f} s)")
    num = correlate(m, f, mode="valid", method="fft")
    c1 = np.concatenate([[0.0], np.cumsum(m)])
    c2 = np.concatenate([[0.0], np.cumsum(m * m)])
    s1, s2 = c1[n:] - c1[:-n], c2[n:] - c2[:-n]
    var = np.maximum(s2 - s1 * s1 / n, 1e-30)
    ncc = num / np.sqrt(energy * var)
    k = int(np.argmax(ncc))
    if 0 < k < len(ncc) - 1:
        den = ncc[k - 1] - 2 * ncc[k] + ncc[k + 1]
        frac = 0.5 * (ncc[k - 1] - ncc[k + 1]) / den if den < 0 else 0.0
    else:
        frac = 0.0
    return float(gm[0] + (k + frac - pad) * h - gf[0])


def _initial_frames(m_mocap: np.ndarray, m_model: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """F, G minimising sum |log(M_k^T F P_k G)|^2 approximately (chordal, alternating)."""
    f, g = np.eye(3), np.eye(3)
    for _ in range(50):
        f_new = _project_so3(np.einsum("nij,kj,nlk->il", m_mocap, g, m_model))  # M G^T P^T
        g_new = _project_so3(np.einsum("nji,kj,nkl->il", m_model, f_new, m_mocap))  # P^T F^T M
        done = np.abs(f_new - f).max() < 1e-12 and np.abs(g_new - g).max() < 1e-12
        f, g = f_new, g_new
        if done:
            break
    return f, g


class _Problem:
    """Residuals and the analytic Jacobian of the calibration fit.

    x = [d alpha1 (3), d alpha2 (3), d beta (3), d eta_1, d eta_2, zero (3), phi_F (3),
    gamma_G (3), time (degree + 1)] with F = exp(phi_F) F0, G = G0 exp(gamma_G) and
    t_mocap = T0 + x_t0 + (1 + x_t1) s + x_t2 s^2 + ..., s = t_host - t_c.
    """

    def __init__(self, theta_fw, t_host, track, base, f0, g0, t0, t_c, degree, sigma_p,
                 free: np.ndarray):
        self.theta = theta_fw
        self.s = t_host - t_c
        self.track = track
        self.base = base  # (alpha1, alpha2, beta, eta) arrays (3,) each, rad: x = 0 here
        self.f0, self.g0 = f0, g0
        self.t0 = t0
        self.t_c = t_c
        self.degree = degree
        self.sigma_p = sigma_p  # (14,) rad
        self.sigma_d = 0.01
        self.free = free  # (n,) bool: parameters being fitted
        self.prior_on = bool(np.any(free[:_N_GEOM]))
        self.n = _N_GEOM + 6 + degree + 1
        self._cache = None

    def geometry(self, x):
        a1, a2, b, eta = self.base
        return (a1 + x[0:3], a2 + x[3:6], b + x[6:9],
                eta + np.concatenate([[0.0], x[9:11]]), x[11:14].copy())

    def frames(self, x):
        return _exp(x[14:17][None])[0] @ self.f0, self.g0 @ _exp(x[17:20][None])[0]

    def times(self, x, s=None):
        s = self.s if s is None else s
        c = x[20:]
        t = self.t0 + c[0] + (1.0 + c[1]) * s
        for k in range(2, self.degree + 1):
            t = t + c[k] * s ** k
        return t

    def _evaluate(self, x):
        if self._cache is not None and np.array_equal(self._cache[0], x):
            return self._cache[1]
        a1, a2, b, eta, z = self.geometry(x)
        try:
            mech = GeneralSPM(a1, a2, b, eta)
            rb = mech.fpk_matrices(self.theta + z)
        except (KinematicsError, UnreachableError) as exc:
            raise CalibrationError(f"the fit left the mechanism's workspace: {exc}") from None
        f, g = self.frames(x)
        mk, wb, _, _ = self.track(self.times(x))
        e_mat = np.swapaxes(mk, 1, 2) @ (f @ rb @ g)
        e = _log(e_mat)
        out = (mech, rb, f, g, mk, wb, e)
        self._cache = (x.copy(), out)
        return out

    def prior(self, x):
        """Prior rows: sigma_d (x - x_prior) / sigma_p for the geometry (x_prior = 0 is the
        nominal geometry when the fit starts from it)."""
        return self.sigma_d * x[:_N_GEOM] / self.sigma_p

    def residual(self, x):
        e = self._evaluate(x)[-1]
        return np.concatenate([e.ravel(), self.prior(x)]) if self.prior_on else e.ravel()

    def jacobian(self, x):
        mech, rb, f, g, mk, wb, e = self._evaluate(x)
        n = len(e)
        a1, a2, b, eta, z = self.geometry(x)
        phys = self.theta + z
        jli = _jl_inv(e)  # (N, 3, 3)
        mk_t = np.swapaxes(mk, 1, 2)
        a_left = jli @ (mk_t @ f)  # J_l^-1 M^T F
        cols = []
        if self.prior_on:
            v = np.swapaxes(rb @ mech.v_home.T, 1, 2)  # (N, limb, 3)
            w = mech.intermediate_axes(phys)
            mrows = np.cross(v, w)  # d r_i / d delta
            kmat = -a_left @ np.linalg.inv(mrows)  # de = K[:, :, i] * (d r_i / d p)
            phi = _ETA - phys
            s1, c1 = np.sin(a1), np.cos(a1)
            dw_a1 = np.stack([c1 * np.cos(phi), c1 * np.sin(phi), np.broadcast_to(s1, phi.shape)],
                             -1)
            dv0_b = np.stack([-np.sin(eta) * np.cos(b), np.cos(eta) * np.cos(b), -np.sin(b)], -1)
            dv0_e = np.stack([-np.cos(eta) * np.sin(b), -np.sin(eta) * np.sin(b),
                              np.zeros(3)], -1)
            dw_z = np.stack([s1 * np.sin(phi), -s1 * np.cos(phi), np.zeros_like(phi)], -1)
            dr = {
                "a1": np.einsum("nki,nki->nk", dw_a1, v),
                "a2": np.broadcast_to(np.sin(a2), (n, 3)),
                "b": np.einsum("nki,nik->nk", w, rb @ dv0_b.T),
                "eta": np.einsum("nki,nik->nk", w, rb @ dv0_e.T),
                "z": np.einsum("nki,nki->nk", dw_z, v),
            }
            for key in ("a1", "a2", "b"):
                cols += [kmat[:, :, i] * dr[key][:, i:i + 1] for i in range(3)]
            cols += [kmat[:, :, i] * dr["eta"][:, i:i + 1] for i in (1, 2)]
            cols += [kmat[:, :, i] * dr["z"][:, i:i + 1] for i in range(3)]
        else:
            cols += [np.zeros((n, 3))] * _N_GEOM
        jf = jli @ (mk_t @ _jl(x[14:17][None])[0])
        cols += [jf[:, :, i] for i in range(3)]
        jg = _jl_inv(-e) @ _jl(-x[17:20][None])[0]
        cols += [jg[:, :, i] for i in range(3)]
        jt = -np.einsum("nij,nj->ni", jli, wb)
        cols += [jt * (self.s ** k)[:, None] for k in range(self.degree + 1)]
        jac = np.stack(cols, axis=-1).reshape(3 * n, self.n)
        if self.prior_on:
            prior = np.zeros((_N_GEOM, self.n))
            prior[np.arange(_N_GEOM), np.arange(_N_GEOM)] = self.sigma_d / self.sigma_p
            jac = np.vstack([jac, prior])
        return jac


_LOSSES = ("linear", "soft_l1", "huber", "cauchy")


def _loss_weights(r: np.ndarray, loss: str, f_scale: float) -> tuple[np.ndarray, float]:
    """IRLS weights rho'(r^2 / f^2) and the robust cost sum f^2 rho(r^2 / f^2) / 2 (the
    losses of ``scipy.optimize.least_squares``)."""
    z = (r / f_scale) ** 2
    if loss == "linear":
        return np.ones_like(r), 0.5 * float(np.sum(r * r))
    if loss == "soft_l1":
        q = np.sqrt(1.0 + z)
        return 1.0 / q, float(f_scale ** 2 * np.sum(q - 1.0))
    if loss == "huber":
        big = z > 1.0
        w = np.where(big, 1.0 / np.sqrt(np.maximum(z, 1.0)), 1.0)
        rho = np.where(big, 2.0 * np.sqrt(np.maximum(z, 1.0)) - 1.0, z)
        return w, 0.5 * float(f_scale ** 2 * np.sum(rho))
    if loss == "cauchy":
        return 1.0 / (1.0 + z), 0.5 * float(f_scale ** 2 * np.sum(np.log1p(z)))
    raise ValueError(f"unknown loss {loss!r}; choose from {', '.join(_LOSSES)}")


@dataclass
class _Solution:
    x: np.ndarray
    cost: float
    iterations: int
    evaluations: int
    converged: bool
    message: str


def _levenberg_marquardt(prob: "_Problem", x0: np.ndarray, free: np.ndarray,
                         lower: np.ndarray, upper: np.ndarray, loss: str, f_scale: float,
                         x_scale: np.ndarray, max_iter: int = 100) -> _Solution:
    """Robust Levenberg-Marquardt (iteratively reweighted normal equations, Marquardt's
    diagonal scaling, box bounds by projection) over the ``free`` entries of x.

    The normal equations are only (n x n) with n ~ 25, so no factorisation of the tall
    Jacobian is needed (scipy's trust-region solvers take an SVD of it every iteration, which
    a threaded BLAS on a busy machine makes ~100x slower than the whole model evaluation).
    Data rows take the robust loss; the prior rows are plain quadratic.
    """
    nd = 3 * len(prob.theta)
    x = np.clip(x0.astype(float), lower, upper)

    def cost_of(x):
        r = prob.residual(x)
        w, c = _loss_weights(r[:nd], loss, f_scale)
        return r, w, c + 0.5 * float(np.sum(r[nd:] ** 2))

    r, w, cost = cost_of(x)
    lam = 1e-3
    nfev = 1
    msg = "maximum number of iterations"
    converged = False
    it = 0
    for it in range(1, max_iter + 1):
        jac = prob.jacobian(x)[:, free]
        jw = jac[:nd] * w[:, None]
        h = jw.T @ jac[:nd] + jac[nd:].T @ jac[nd:]
        g = jw.T @ r[:nd] + jac[nd:].T @ r[nd:]
        d = np.maximum(np.diag(h), 1e-30)
        while True:
            try:
                step = -np.linalg.solve(h + lam * np.diag(d), g)
            except np.linalg.LinAlgError:
                lam *= 10.0
                continue
            x_new = x.copy()
            x_new[free] = np.clip(x[free] + step, lower[free], upper[free])
            r_new, w_new, cost_new = cost_of(x_new)
            nfev += 1
            if cost_new <= cost:
                break
            lam *= 4.0
            if lam > 1e12:
                return _Solution(x, cost, it, nfev, converged, "no step decreases the cost")
        small_step = np.all(np.abs(x_new[free] - x[free]) <= 1e-10 * x_scale[free])
        small_cost = cost - cost_new <= 1e-14 * max(cost, 1e-300)
        x, r, w, cost = x_new, r_new, w_new, cost_new
        lam = max(lam / 3.0, 1e-9)
        if small_step or small_cost:
            converged, msg = True, "converged" if small_step else "cost no longer decreases"
            break
    return _Solution(x, cost, it, nfev, converged, msg)


def _robust_sigma(e: np.ndarray) -> float:
    """1.4826 MAD of the residual components (rad), a noise sigma robust to outliers."""
    flat = e.ravel()
    return float(1.4826 * np.median(np.abs(flat - np.median(flat))))


def _geo_stats(e: np.ndarray) -> dict:
    g = np.linalg.norm(e.reshape(-1, 3), axis=1)
    return {"rms": float(np.sqrt(np.mean(g * g))), "p95": float(np.percentile(g, 95)),
            "max": float(np.max(g)), "mean": float(np.mean(g))}


class _Fitter:
    """The paired data of one session and the fit's passes."""

    def __init__(self, session: SessionData, settings: CalibrationSettings, origin: float,
                 step_rad: float, guess_model):
        s = self.settings = settings
        meas = session.measured
        self.track = _Track(meas.t_mocap, meas.rotation)
        t_h = np.asarray(session.t_host, dtype=float)
        theta = theta_from_counts(session.counts, origin, step_rad)
        if len(t_h) > s.max_pairs:
            idx = np.unique(np.linspace(0, len(t_h) - 1, s.max_pairs).round().astype(int))
            t_h, theta = t_h[idx], theta[idx]
        self.t_h, self.theta = t_h, theta
        # coarse time alignment and first frames on the starting model
        self.m_start = guess_model(theta)
        self.offset = _coarse_offset(t_h, self.m_start, self.track)
        self.t_c = float(np.mean(t_h))
        self.used = self.track.covered(t_h + self.offset, s.max_gap_s, margin_s=0.05)
        if self.used.sum() < s.min_pairs:
            raise CalibrationError(
                f"only {int(self.used.sum())} telemetry ticks fall inside the motion capture "
                f"at the coarse alignment (offset {self.offset:.3f} s); need {s.min_pairs}: "
                "does the recording hold this session?")
        self.nt = s.time_degree + 1
        self.n = _N_GEOM + 6 + self.nt
        bound = math.radians(s.bound_deg)
        self.lower = np.concatenate([np.full(_N_GEOM, -bound), np.full(6, -np.pi),
                                     np.full(self.nt, -np.inf)])
        self.upper = -self.lower
        self.lower[_N_GEOM + 7], self.upper[_N_GEOM + 7] = -0.05, 0.05  # rate within 5 %
        self.x_scale = np.concatenate([np.full(_N_GEOM + 6, 1e-3), [1e-3, 1e-4],
                                       [1e-6] * (self.nt - 2)])
        link, zero = math.radians(s.link_prior_deg), math.radians(s.zero_prior_deg)
        self.sigma_p = np.array([link] * 11 + [zero] * 3)

    def initial_frames(self) -> tuple[np.ndarray, np.ndarray]:
        mk, _, _, _ = self.track(self.t_h[self.used] + self.offset)
        return _initial_frames(mk, self.m_start[self.used])

    def run(self, base, f0, g0, x0, free):
        """Robust fit from x0 over the ``free`` parameters; the pairs, the rejected outliers
        and the loss scale are re-chosen at each solution (at most 6 passes)."""
        s = self.settings
        x = x0.copy()
        used = self.used
        f_scale = s.f_scale_rad or 0.01
        sigma_d = 0.01
        res = prob = None
        rejected = np.zeros(len(used), dtype=bool)
        for _ in range(6):
            prob = _Problem(self.theta[used], self.t_h[used], self.track, base, f0, g0,
                            self.t_c + self.offset, self.t_c, s.time_degree, self.sigma_p,
                            free)
            prob.sigma_d = sigma_d
            res = _levenberg_marquardt(prob, np.clip(x, self.lower, self.upper), free,
                                       self.lower, self.upper, s.loss, f_scale, self.x_scale)
            x = res.x
            e = prob._evaluate(x)[-1]
            sigma_d = max(_robust_sigma(e), s.sigma_floor_rad)
            new_scale = s.f_scale_rad or 3.0 * sigma_d
            used_new = self.track.covered(prob.times(x, self.t_h - self.t_c), s.max_gap_s,
                                          margin_s=0.02)
            # pairs beyond 6 sigma (per component) are rejected outright: the soft-L1 loss
            # bounds an outlier's pull but does not remove it, and a bad mocap frame spreads
            # over the ticks interpolated next to it
            bad = np.zeros(len(used), dtype=bool)
            bad[np.flatnonzero(used)] = np.linalg.norm(e, axis=1) > 6.0 * sigma_d
            rejected |= bad
            used_new &= ~rejected
            if np.array_equal(used_new, used) and abs(new_scale - f_scale) < 0.1 * f_scale:
                break
            used, f_scale = used_new, new_scale
        return _Run(x, res, prob, used, f_scale, prob._evaluate(x)[-1], int(rejected.sum()))

    def time_map(self, x, host_from_device) -> dict:
        coef = x[_N_GEOM + 6:]
        return {
            "model": "t_mocap = offset_s + rate * (t_host - t_center_s) + sum_k>=2 c_k "
                     "(t_host - t_center_s)^k; t_host = host_offset_s + host_rate * t_device",
            "t_center_s": self.t_c, "offset_s": float(self.t_c + self.offset + coef[0]),
            "rate": float(1.0 + coef[1]), "rate_ppm": float(coef[1] * 1e6),
            "higher_coefficients": [float(c) for c in coef[2:]],
            "coarse_offset_s": self.offset,
            "host_offset_s": host_from_device[0], "host_rate": host_from_device[1],
        }


@dataclass
class _Run:
    x: np.ndarray
    solution: _Solution
    problem: _Problem
    used: np.ndarray
    f_scale: float
    residual: np.ndarray
    rejected: int = 0


def _nominal_base(nom: tuple[float, float, float]):
    return (np.full(3, nom[0]), np.full(3, nom[1]), np.full(3, nom[2]), _ETA.copy())


def calibrate(session: SessionData, nominal: CoaxialSPM | None = None,
              settings: CalibrationSettings | None = None,
              step_rad: float = STEP_RAD) -> Calibration:
    """Identify the geometry, F, G and the time map from one session (see the module doc).

    Returns a ``Calibration`` whose ``fit`` holds the residual figures (rad, geodesic angle of
    ``R_mocap^-1 . model`` per paired tick, keys rms, mean, p95, max): ``nominal_identity``
    (the firmware's model as it is: nominal geometry, F = G = I, on the fitted time map),
    ``nominal_frames`` (nominal geometry with F, G and the time map fitted: all that aligning
    frames alone can do) and ``calibrated``; the time map; pairs used; the robust residual
    sigma and the loss scale; the solver's figures; wall time.
    Raises ``CalibrationError`` for too little data or a failed alignment.
    """
    wall0 = time.perf_counter()
    s = settings or CalibrationSettings()
    spm = CoaxialSPM.device() if nominal is None else nominal
    nom = spm.link_angles
    origin = float(spm.actuator_origin)
    fitter = _Fitter(session, s, origin, step_rad,
                     lambda th: spm.fpk(th).as_matrix().reshape(-1, 3, 3))
    f0, g0 = fitter.initial_frames()
    base = _nominal_base(nom)
    x0 = np.zeros(fitter.n)
    free = np.ones(fitter.n, dtype=bool)
    frames_only = free.copy()
    frames_only[:_N_GEOM] = False
    # frames and time alone (nominal geometry), then everything from there
    fr = fitter.run(base, f0, g0, x0, frames_only)
    full = fitter.run(base, f0, g0, fr.x, free)
    x, prob, e = full.x, full.problem, full.residual
    # the firmware's model as it is: nominal geometry, F = G = I (on the calibrated time map)
    mk, _, _, _ = fitter.track(prob.times(x))
    e_id = _log(np.swapaxes(mk, 1, 2) @ fitter.m_start[full.used])
    sigma = max(_robust_sigma(e), s.sigma_floor_rad)
    prob.sigma_d = sigma
    jac = prob.jacobian(x)
    # the Gauss-Newton covariance of the posterior: sigma^2 (J^T J)^-1 with the prior rows
    # scaled by the same sigma (residual correlation in time is not modelled: a lower bound)
    try:
        std = np.sqrt(np.clip(np.diag(np.linalg.inv(jac.T @ jac)), 0.0, None)) * sigma
    except np.linalg.LinAlgError:
        std = np.full(len(x), np.nan)
    a1, a2, b, eta, z = prob.geometry(x)
    f, g = prob.frames(x)
    sol = full.solution
    fit = {
        "pairs": int(full.used.sum()), "ticks": int(len(fitter.t_h)),
        "rejected_pairs": full.rejected,
        "residual_rad": {"nominal_identity": _geo_stats(e_id),
                         "nominal_frames": _geo_stats(fr.residual),
                         "calibrated": _geo_stats(e)},
        "robust_sigma_rad": sigma, "loss": s.loss, "f_scale_rad": float(full.f_scale),
        "prior_sigma_rad": {"link": float(fitter.sigma_p[0]), "zero": float(fitter.sigma_p[-1])},
        "solver": {"converged": sol.converged, "iterations": sol.iterations,
                   "evaluations": sol.evaluations, "message": sol.message},
        "time_map": fitter.time_map(x, session.host_from_device),
        "wall_s": time.perf_counter() - wall0,
    }
    std_d = {"alpha1": std[0:3].tolist(), "alpha2": std[3:6].tolist(),
             "beta": std[6:9].tolist(), "eta": [0.0] + std[9:11].tolist(),
             "zero_offset": std[11:14].tolist(), "mocap_from_base": std[14:17].tolist(),
             "platform_from_markers": std[17:20].tolist()}
    meta = {"kind": "calibrated",
            "settings": {k: getattr(s, k) for k in s.__dataclass_fields__}, **session.info}
    return Calibration(a1, a2, b, eta, z, Rotation.from_matrix(f), Rotation.from_matrix(g),
                       nom, origin, step_rad, std=std_d, fit=fit, meta=meta)


def evaluate(calibration: Calibration, session: SessionData,
             settings: CalibrationSettings | None = None) -> dict:
    """How well a calibration predicts another recorded session (held-out check): only the
    time map is fitted to the new session (geometry, zero offsets, F and G held). The same
    for the nominal model with F = G = I (the firmware as it is) and with F, G fitted.

    Returns ``{"calibrated": stats, "nominal_identity": stats, "nominal_frames": stats,
    "pairs": n, "time_map": {...}}`` with stats of the geodesic residual (rad).
    """
    s = settings or CalibrationSettings()
    cal = calibration
    nom_spm = CoaxialSPM(*cal.nominal)
    fitter = _Fitter(session, s, cal.actuator_origin, cal.step_rad,
                     lambda th: cal.model(th).as_matrix().reshape(-1, 3, 3))
    n = fitter.n
    time_only = np.zeros(n, dtype=bool)
    time_only[_N_GEOM + 6:] = True
    x0 = np.zeros(n)
    x0[11:14] = cal.zero_offset
    base = (cal.alpha1, cal.alpha2, cal.beta, cal.eta)
    run_cal = fitter.run(base, cal.mocap_from_base.as_matrix(),
                         cal.platform_from_markers.as_matrix(), x0, time_only)
    # the nominal model: identity frames on the calibrated time map, and frames fitted
    nom_base = _nominal_base(cal.nominal)
    mk, _, _, _ = fitter.track(run_cal.problem.times(run_cal.x))
    m_nom = nom_spm.fpk(fitter.theta[run_cal.used]).as_matrix().reshape(-1, 3, 3)
    e_id = _log(np.swapaxes(mk, 1, 2) @ m_nom)
    f0, g0 = _initial_frames(mk, m_nom)
    frames_time = time_only.copy()
    frames_time[_N_GEOM:_N_GEOM + 6] = True
    x1 = run_cal.x.copy()
    x1[:_N_GEOM] = 0.0
    run_nom = fitter.run(nom_base, f0, g0, x1, frames_time)
    return {"calibrated": _geo_stats(run_cal.residual), "nominal_identity": _geo_stats(e_id),
            "nominal_frames": _geo_stats(run_nom.residual), "pairs": int(run_cal.used.sum()),
            "time_map": fitter.time_map(run_cal.x, session.host_from_device)}


def calibrate_session(run_dir: str | Path, mocap: str | Path,
                      nominal: CoaxialSPM | None = None,
                      settings: CalibrationSettings | None = None) -> Calibration:
    """``read_session`` then ``calibrate``: the whole of ``spmctl calibrate``."""
    s = settings or CalibrationSettings()
    return calibrate(read_session(run_dir, mocap, s), nominal, s)
