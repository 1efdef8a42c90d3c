"""Single rotations on plain floats for per-tick loops: a ``Rotation`` built without scipy's
input checks, and the quaternion forms of ``as_rotvec``, ``from_rotvec`` and the ZYX
yaw-pitch-roll.

scipy's constructors cost ~15 µs for one rotation (array-API dispatch, checks); a control
tick built several. ``rotation_from_quat_scalar`` normalises the quaternion as
``Rotation.from_quat`` does and hands it to the ``Rotation`` as the attributes its pickling state
(``__setstate__``) sets, ~2 µs; it checks once, at import, that such a ``Rotation`` holds the
same quaternion, matrix and rotation vector as ``Rotation.from_quat`` gives, and goes through
``__setstate__``, or uses ``Rotation.from_quat`` itself, where it does not (another scipy).
"""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

__all__ = [
    "held_quat_scalar",
    "omega_from_ypr_rate_scalar",
    "quat_from_rotvec_scalar",
    "quat_from_ypr_scalar",
    "quat_of",
    "rotation_from_quat_scalar",
    "rotvec_from_quat_scalar",
    "yaw_from_quat_scalar",
    "ypr_floats",
]


def _from_setstate(q) -> Rotation:
    rot = Rotation.__new__(Rotation)
    rot.__setstate__((np.array((q,)), True))
    return rot


_ONE = Rotation.from_quat((0.0, 0.0, 0.0, 1.0))
_XP, _BACKEND = getattr(_ONE, "_xp", None), getattr(_ONE, "_backend", None)


def _from_attrs(q) -> Rotation:
    # what ``__setstate__`` sets, set directly: its array-namespace lookup and backend
    # choice are the same for every quaternion of 4 floats (~2 µs against ~5 µs)
    rot = Rotation.__new__(Rotation)
    rot._quat = np.array((q,), dtype=float)  # (1, 4)
    rot._xp, rot._backend, rot._single = _XP, _BACKEND, True
    return rot


_from_state = _from_attrs


def _state_works() -> bool:
    """Whether a ``Rotation`` built from its pickling state behaves as ``Rotation.from_quat``'s
    (quaternion as held, matrix, rotation vector, inverse, products both ways, ``apply``)."""
    try:
        for q in ((0.2, -0.3, 0.5, 0.7874007874011811), (-0.1, 0.6, 0.3, -0.7348469228349535)):
            ref, got = Rotation.from_quat(q), _from_state(q)
            pairs = ((got.as_quat(canonical=False), ref.as_quat(canonical=False)),
                     (got.as_matrix(), ref.as_matrix()), (got.as_rotvec(), ref.as_rotvec()),
                     (got.inv().as_quat(), ref.inv().as_quat()),
                     ((got * ref).as_quat(), (ref * ref).as_quat()),
                     ((ref * got).as_quat(), (ref * ref).as_quat()),
                     (got.apply((1.0, 2.0, 3.0)), ref.apply((1.0, 2.0, 3.0))))
            if not (type(got) is Rotation and got.single and
                    all(a.shape == b.shape and np.array_equal(a, b) for a, b in pairs)):
                return False
        return True
    except Exception:  # noqa: BLE001 - any other scipy: the public constructor
        return False


if not _state_works():  # another scipy: through its pickling state
    _from_state = _from_setstate
_FAST = _state_works()


def _held_slow(rot: Rotation) -> list[float]:
    return rot.as_quat(canonical=False).tolist()


def _held_state(rot: Rotation) -> list[float]:
    q, single = rot.__getstate__()
    if single or q.ndim == 1:
        return q.ravel().tolist()
    return rot.as_quat(canonical=False).tolist()


def _held_works() -> bool:
    """Whether the pickling state holds what ``as_quat(canonical=False)`` gives (one rotation
    of each kind a tick builds; a stack of one keeps its own shape)."""
    try:
        one = Rotation.from_quat((0.2, -0.3, 0.5, -0.7874007874011811))
        rots = [one, one.inv(), one * one, Rotation.from_rotvec((0.1, -0.2, 0.3)),
                Rotation.identity(), rotation_from_quat_scalar((0.1, 0.2, 0.3, 0.9)),
                Rotation.from_quat([(0.1, 0.2, 0.3, 0.9)])]
        return all(_held_state(r) == _held_slow(r) for r in rots)
    except Exception:  # noqa: BLE001 - any other scipy: as_quat
        return False


def quat_of(rot: Rotation) -> list[float]:
    """``rotations.quat_of``: the quaternion (x, y, z, w) a single ``Rotation`` holds, as it
    holds it, read from its pickling state (~1 µs against ~5 µs for ``as_quat``; checked at
    import, ``as_quat`` where the check fails)."""
    return _held(rot)


def rotation_from_quat_scalar(q) -> Rotation:
    """``Rotation.from_quat(q)`` for one quaternion (x, y, z, w) of 4 floats: normalised as
    scipy normalises it (the same bits). A zero or non-finite one goes to
    ``Rotation.from_quat``, which raises its own error."""
    x, y, z, w = q
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not (_FAST and 0.0 < n < math.inf):
        return Rotation.from_quat((x, y, z, w))
    return _from_state((x / n, y / n, z / n, w / n))


def held_quat_scalar(q) -> list[float]:
    """The quaternion ``rotation_from_quat_scalar(q)`` holds (``quat_of`` of it), without
    building the ``Rotation``: ``q`` normalised as scipy normalises it."""
    x, y, z, w = q
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not (_FAST and 0.0 < n < math.inf):
        return quat_of(Rotation.from_quat((x, y, z, w)))
    return [x / n, y / n, z / n, w / n]


def rotvec_from_quat_scalar(q) -> tuple[float, float, float]:
    """``Rotation.from_quat(q).as_rotvec()`` of a unit quaternion (x, y, z, w) (rad): the
    quaternion with w >= 0, angle 2 atan2(|v|, w), the series below 1e-3 rad."""
    x, y, z, w = q
    if w < 0.0:
        x, y, z, w = -x, -y, -z, -w
    angle = 2.0 * math.atan2(math.sqrt(x * x + y * y + z * z), w)
    if angle <= 1e-3:
        a2 = angle * angle
        scale = 2.0 + a2 / 12.0 + 7.0 * a2 * a2 / 2880.0
    else:
        scale = angle / math.sin(0.5 * angle)
    return (scale * x, scale * y, scale * z)


def quat_from_rotvec_scalar(x: float, y: float, z: float) -> tuple[float, float, float, float]:
    """The unit quaternion (x, y, z, w) of ``Rotation.from_rotvec((x, y, z))`` (rad)."""
    angle = math.sqrt(x * x + y * y + z * z)
    if angle <= 1e-3:
        a2 = angle * angle
        scale = 0.5 - a2 / 48.0 + a2 * a2 / 3840.0
    else:
        scale = math.sin(0.5 * angle) / angle
    return (scale * x, scale * y, scale * z, math.cos(0.5 * angle))


def quat_from_ypr_scalar(yaw: float, pitch: float, roll: float
                         ) -> tuple[float, float, float, float]:
    """The unit quaternion (x, y, z, w) of R = Rz(yaw) Ry(pitch) Rx(roll) (rad): the one
    ``rotations.rotation_from_ypr`` (scipy's ``from_euler("ZYX", ...)``) holds, sign included."""
    cy, sy = math.cos(0.5 * yaw), math.sin(0.5 * yaw)
    cp, sp = math.cos(0.5 * pitch), math.sin(0.5 * pitch)
    cr, sr = math.cos(0.5 * roll), math.sin(0.5 * roll)
    w = cy * cp * cr + sy * sp * sr
    x = cy * cp * sr - sy * sp * cr
    y = cy * sp * cr + sy * cp * sr
    z = sy * cp * cr - cy * sp * sr
    return (x, y, z, w)


def yaw_from_quat_scalar(q) -> float:
    """The ZYX yaw (rad, in [-pi, pi)) of a unit quaternion (x, y, z, w): atan2(R10, R00), as
    ``rotations.ypr_from_rotation`` gives it (to rounding; away from pitch +-90°)."""
    x, y, z, w = q
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return (yaw + math.pi) % (2.0 * math.pi) - math.pi


def ypr_floats(ypr) -> tuple[float, float, float]:
    """``rotations.check_ypr`` of one yaw-pitch-roll (or any 3-vector of rates) as 3 plain
    floats: a tuple or list of 3 finite numbers without numpy's per-call cost (~15 µs for the
    finiteness reduction here), anything else through ``check_ypr`` (its errors), which must
    give shape (3,)."""
    if isinstance(ypr, (tuple, list)) and len(ypr) == 3:
        try:
            y, p, r = float(ypr[0]), float(ypr[1]), float(ypr[2])
        except (TypeError, ValueError):
            pass
        else:
            if math.isfinite(y) and math.isfinite(p) and math.isfinite(r):
                return (y, p, r)
    from spmctl.rotations.ypr import check_ypr

    arr = check_ypr(ypr)
    if arr.shape != (3,):
        raise ValueError(f"one yaw-pitch-roll must have shape (3,), got {arr.shape}")
    y, p, r = arr.tolist()
    return (y, p, r)


def omega_from_ypr_rate_scalar(ypr, rate) -> tuple[float, float, float]:
    """``rotations.omega_from_ypr_rate`` of one yaw-pitch-roll (rad) and its rates (rad/s), 3
    floats each: the base-frame angular velocity (rad/s), to rounding."""
    yaw, pitch, _ = ypr
    yr, pr, rr = rate
    cy, sy, cp = math.cos(yaw), math.sin(yaw), math.cos(pitch)
    return (cy * cp * rr - sy * pr, sy * cp * rr + cy * pr, yr - math.sin(pitch) * rr)


_held = _held_state if _held_works() else _held_slow
