"""Rotation maths, one module per representation (conventions: docs/conventions.md).

* ``matrix``: rotation matrices (``check_matrix``, ``matrix_from_quat_xyzw``, ``matrix_nearest``);
* ``quaternion``: unit quaternions in scipy's (x, y, z, w) order (``quat_xyzw_from_matrix`` and
  its scalar fast path, ``rotation_from_matrix``; scipy's composition and ``as_matrix`` on
  plain floats, bit for bit: ``compose_quat_scalar``, ``matrix_from_quat_scalar``);
* ``so3``: rotation vectors, exp/log and the left Jacobian (``hat``, ``matrix_from_rotvec`` and
  its scalar fast path, ``rotvec_from_matrix``, ``left_jacobian``, ``left_jacobian_inv``), one
  Newton step on SO(3) in plain floats (``newton_update_scalar``);
* ``ypr``: yaw-pitch-roll (ZYX) and its rates, the attitude from a gravity direction;
* ``tilt``: yaw and tilt direction/angle; ``angles``: wrapping, geodesic error;
* ``fast``: one rotation on plain floats for per-tick loops: ``quat_of`` (the quaternion a
  ``Rotation`` holds), ``rotation_from_quat_scalar`` (a ``Rotation`` without scipy's input
  checks), the quaternion forms of the rotation vector and of yaw-pitch-roll and its rates;
  what it reads of scipy's ``Rotation`` is checked at import, with scipy's own calls as the
  fallback.

Names follow ``<target>_from_<source>``; each ``check_*`` returns the checked array and names the
shape it got. Everything else in spmctl uses these (and scipy's ``Rotation``); nothing keeps a
copy: the scalar forms are tested against the array forms and scipy.
"""

from spmctl.rotations.angles import geodesic_error, wrap_angle, wrap_angle_scalar
from spmctl.rotations.fast import quat_of
from spmctl.rotations.matrix import (
    check_matrix,
    matrix_from_quat_wxyz_scalar,
    matrix_from_quat_xyzw,
    matrix_nearest,
)
from spmctl.rotations.quaternion import (
    check_quat_xyzw,
    compose_quat_scalar,
    matrix_from_quat_scalar,
    normalize_quat_scalar,
    quat_xyzw_from_matrix,
    quat_xyzw_from_matrix_scalar,
    rotation_from_matrix,
)
from spmctl.rotations.so3 import (
    check_rotvec,
    hat,
    left_jacobian,
    left_jacobian_inv,
    matrix_from_rotvec,
    matrix_from_rotvec_scalar,
    newton_update_scalar,
    rotvec_from_matrix,
    rotvec_from_matrix_scalar,
)
from spmctl.rotations.tilt import rotation_from_yaw_tilt, tilt_angle
from spmctl.rotations.ypr import (
    check_ypr,
    matrix_from_accel_yaw,
    omega_from_ypr_rate,
    rotation_from_ypr,
    yaw_from_matrix,
    ypr_error,
    ypr_from_rotation,
    ypr_rate_from_omega,
)

__all__ = [
    "check_matrix", "check_quat_xyzw", "check_rotvec", "check_ypr", "compose_quat_scalar",
    "matrix_from_quat_scalar", "normalize_quat_scalar", "quat_of",
    "geodesic_error", "hat", "left_jacobian", "left_jacobian_inv", "matrix_from_accel_yaw",
    "matrix_from_quat_wxyz_scalar", "matrix_from_quat_xyzw", "matrix_from_rotvec", "matrix_from_rotvec_scalar",
    "matrix_nearest", "newton_update_scalar", "omega_from_ypr_rate", "quat_xyzw_from_matrix",
    "quat_xyzw_from_matrix_scalar", "rotation_from_matrix", "rotation_from_yaw_tilt",
    "rotation_from_ypr", "rotvec_from_matrix", "rotvec_from_matrix_scalar", "tilt_angle", "wrap_angle", "wrap_angle_scalar", "yaw_from_matrix",
    "ypr_error", "ypr_from_rotation", "ypr_rate_from_omega",
]
