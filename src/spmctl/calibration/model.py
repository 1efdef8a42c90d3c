"""The calibration model and its JSON file: the as-built geometry identified from a recorded
session against motion capture (``spmctl calibrate``, docs/calibration.md).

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
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.errors import CalibrationError, UnreachableError
from spmctl.files import OutputError, write_text
from spmctl.kinematics.general import GeneralSPM
from spmctl.kinematics.scalar import fpk_newton_scalar, jacobian_rows_scalar
from spmctl.kinematics.spm import CoaxialSPM
from spmctl.rotations import (
    compose_quat_scalar,
    matrix_from_quat_scalar,
    normalize_quat_scalar,
    quat_xyzw_from_matrix,
    quat_xyzw_from_matrix_scalar,
    wrap_angle,
)
from spmctl.rotations.fast import held_quat_scalar, quat_of, rotation_from_quat_scalar
from spmctl.units import STEP_RAD

__all__ = ["STEP_RAD", "FORMAT", "VERSION", "Calibration", "theta_from_counts"]

FORMAT = "spmctl-calibration"
VERSION = 1
_ETA = 2.0 * np.pi * np.arange(3) / 3.0
_N_GEOM = 14  # a1 (3), a2 (3), beta (3), eta_1, eta_2, zero (3)
_GEOM_NAMES = ("alpha1", "alpha2", "beta", "eta", "zero_offset")


def theta_from_counts(counts, origin: float, step_rad: float = STEP_RAD) -> np.ndarray:
    """The firmware's actuator angles (rad): ``origin + counts * step_rad``; counts (3,) or
    (N, 3) microsteps since homing."""
    c = np.asarray(counts, dtype=float)
    if c.shape[-1:] != (3,) or c.ndim > 2:
        raise ValueError(f"counts must have shape (3,) or (N, 3), got {c.shape}")
    return origin + c * step_rad



# ------------------------------------------------------------------------ the model
def _check_rotation(rot, name: str) -> Rotation:
    if not isinstance(rot, Rotation):
        raise TypeError(f"{name} must be a scipy Rotation, got {type(rot).__name__}")
    return rot


def _single(rot: Rotation) -> Rotation:
    """A single Rotation from a model that may answer with a stack of one."""
    return rot if rot.single else rot[0]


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
    def _zero_list(self) -> list[float]:
        return self.zero_offset.tolist()

    @cached_property
    def _fmat_list(self) -> list[float]:
        return self._fmat.ravel().tolist()

    @cached_property
    def _inverse_frames(self) -> tuple[Rotation, Rotation]:
        return self.mocap_from_base.inv(), self.platform_from_markers.inv()

    @cached_property
    def _frame_quats(self) -> tuple[list, list, list, list]:
        """F, G, F^-1, G^-1 as the quaternions their ``Rotation`` objects hold."""
        f_inv, g_inv = self._inverse_frames
        return (quat_of(self.mocap_from_base), quat_of(self.platform_from_markers),
                quat_of(f_inv), quat_of(g_inv))

    def _base_quat(self, q) -> tuple:
        """``_base_of``'s quaternion for the rotation that holds ``q`` (x, y, z, w), on plain
        floats (the same bits as the two ``Rotation`` compositions)."""
        _, _, f_inv, g_inv = self._frame_quats
        return compose_quat_scalar(compose_quat_scalar(f_inv, q), g_inv)

    def _model_product(self, theta_fw, q_guess) -> tuple | None:
        """``model`` for one set of angles warm-started from the pose whose quaternion (as
        held) is ``q_guess``, composed on plain floats: the product before scipy's
        normalisation (a ``Rotation`` of it has the general path's bits, tests/calibration),
        or None where the warm start fails (the general path then solves it)."""
        t = np.asarray(theta_fw, dtype=float)
        if t.shape != (3,):
            return None
        a, b, c = t.tolist()
        z0, z1, z2 = self._zero_list  # t + zero_offset on plain floats
        m = _newton_scalar(self._scalar, [a + z0, b + z1, c + z2],
                           matrix_from_quat_scalar(self._base_quat(q_guess)))
        if m is None:
            return None
        qb = normalize_quat_scalar(quat_xyzw_from_matrix_scalar(m))
        f, g, _, _ = self._frame_quats
        return compose_quat_scalar(compose_quat_scalar(f, qb), g, normalize=False)

    def _model_single(self, theta_fw, guess: Rotation) -> Rotation | None:
        """``model`` for one set of angles warm-started from a single ``guess`` (one
        ``Rotation`` built at the end), or None where the warm start fails."""
        q = self._model_product(theta_fw, quat_of(guess))
        return None if q is None else rotation_from_quat_scalar(q)

    def model_quat(self, theta_fw, guess=None) -> list[float]:
        """``quat_of(model(theta_fw, guess))`` for one set of angles (rad, (3,)) with ``guess``
        (or None) given as the quaternion (x, y, z, w) its ``Rotation`` holds: no ``Rotation``
        built or read on the warm path (a per-tick watch). Where the warm start fails, the
        general path from ``Rotation.from_quat(guess)``."""
        if guess is not None:
            q = self._model_product(theta_fw, guess)
            if q is not None:
                return held_quat_scalar(q)
            guess = rotation_from_quat_scalar(guess)
        return quat_of(_single(self.model(theta_fw, guess)))

    def _base_of(self, rot: Rotation) -> Rotation:
        """``F^-1 . rot . G^-1``: a motion-capture pose as the mechanism's own."""
        f_inv, g_inv = self._inverse_frames
        return f_inv * rot * g_inv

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
            if _check_rotation(guess, "guess").single:
                out = self._model_single(theta_fw, guess)
                if out is not None:
                    return out
            g = self._base_of(guess)
        base = self.base_pose(theta_fw, g)
        return self.mocap_from_base * base * self.platform_from_markers

    def model_counts(self, counts, guess: Rotation | None = None) -> Rotation:
        """``model`` of step counts since homing."""
        return self.model(self.theta_from_counts(counts), guess)

    def ipk(self, rot: Rotation, reference=None) -> np.ndarray:
        """Firmware actuator angles (rad, (3,) or (N, 3)) that put the platform at ``rot`` (as
        the motion capture sees it): the inverse of ``model``. ``reference``: firmware angles
        near which to pick the representative (default the actuator origin)."""
        return self._ipk_base(self._base_of(_check_rotation(rot, "rot")), reference)

    def _ipk_base(self, base: Rotation, reference=None) -> np.ndarray:
        return self._fw_angles(self.mechanism.ipk(base), reference)

    def _fw_angles(self, theta_mech: np.ndarray, reference=None) -> np.ndarray:
        theta = theta_mech - self.zero_offset
        ref = np.broadcast_to(np.full(3, self.actuator_origin) if reference is None
                              else np.asarray(reference, dtype=float), theta.shape)
        return ref + wrap_angle(theta - ref)

    def jacobian(self, rot: Rotation) -> np.ndarray:
        """J with ``theta_fw_dot = J @ omega`` (rad/s), ``omega`` the platform's angular
        velocity in the motion-capture frame; (3, 3) or (N, 3, 3). Per limb the closure
        gives ``((u x w_i) . v_i) theta_i_dot = (w_i x v_i) . omega_base``, and
        ``omega_base = F^T omega``. Raises ``UnreachableError`` outside the workspace."""
        mech = self.mechanism
        if _check_rotation(rot, "rot").single:  # on plain floats: the frames, the rows
            return np.array(self.jacobian_rows(quat_of(rot)))
        base = self._base_of(rot)
        theta = np.asarray(self._ipk_base(base), dtype=float).reshape(-1, 3)
        m = base.as_matrix().reshape(-1, 3, 3)
        v = np.einsum("nij,kj->nki", m, mech.v_home)
        w = mech.intermediate_axes(theta + self.zero_offset)
        a = np.cross(w, v)
        b = w[..., 1] * v[..., 0] - w[..., 0] * v[..., 1]  # (u x w) . v with u = -z
        j = a / b[..., None] @ self._fmat.T
        return j

    def jacobian_rows(self, q) -> list[list[float]]:
        """``jacobian`` of the one rotation that holds the quaternion ``q`` (x, y, z, w), as
        3 rows of 3 floats (the array's values)."""
        s1, c1, c2, _, vh, _ = self._scalar
        m = matrix_from_quat_scalar(self._base_quat(q))
        try:
            rows = jacobian_rows_scalar(s1, c1, c2, vh, m, singular=0.0)
        except UnreachableError as err:  # the general path's words
            raise UnreachableError(f"pose 0: limb {err.limb} of the built mechanism cannot "
                                   "close", limb=err.limb, index=0) from None
        f = self._fmat_list  # J_base F^T: each row r -> F r
        return [[f[0] * a + f[1] * b + f[2] * c, f[3] * a + f[4] * b + f[5] * c,
                 f[6] * a + f[7] * b + f[8] * c] for a, b, c in rows]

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
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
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
    cost dominates at 3x3): ``kinematics.scalar.fpk_newton_scalar`` with the iteration and
    acceptance of ``GeneralSPM._newton`` (20 steps of at most 0.3 rad, no early stop).
    Returns the matrix (9 floats, row-major) in the device's assembly mode, or None."""
    return fpk_newton_scalar(*consts, theta, m, max_iter=20, max_step=0.3, early=False)
