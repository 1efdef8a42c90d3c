"""Platform orientation from motion-capture markers: a rigid fit per frame, the base frame.

``orientation_from_markers`` turns marker positions (``analysis.mocap.read_vicon_csv``) into
the platform orientation: a least-squares rigid fit (Kabsch, det fixed to +1) of every frame's
visible markers to a reference layout, then the base frame. Its vertical is, by default, the
lab's +Z: VICON's floor calibration makes the lab's Z the local vertical, and the platform is
level at home. The normal of the plane through the markers is used only on request
(``vertical="markers"``) and only when the layout is planar within ``planar_tol_m``: markers on
mounts of different heights do not span the platform's plane, and their best plane's normal
would tilt every sample. The base frame's +y axis is the direction from the "Center" marker to
the "+Y" marker, levelled. The platform is taken to be at home (level, yaw 0) in the reference
frame, as it is before a session starts; the lab's own rotation about the vertical drops out.
"""

from __future__ import annotations

import inspect
import math
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.analysis.mocap import (
    MarkerTrajectories,
    MeasuredOrientation,
    MocapFormatError,
    is_vicon_csv,
    read_orientation_csv,
    read_vicon_csv,
)

__all__ = ["VERTICALS", "PLANAR_TOLERANCE_M", "kabsch", "orientation_from_markers",
           "read_mocap"]

VERTICALS = ("lab", "markers")
"""Where the base frame's vertical comes from: the lab's +Z (VICON's floor calibration, the
default) or the normal of the marker layout's plane (only for a planar layout)."""

PLANAR_TOLERANCE_M = 3e-4
"""Largest RMS distance (m) of the layout markers from their best plane for
``vertical="markers"`` (0.3 mm: above the noise of a median layout at 0.3 mm marker noise;
a 0.3 mm non-planarity across a 60 mm layout still tilts the normal by up to ~5 mrad)."""


def read_mocap(path: str | Path, subject: str | None = None, **marker_options
               ) -> MeasuredOrientation:
    """Orientation from either kind of file: a Nexus export (detected by its "Trajectories"
    section) goes through ``orientation_from_markers(**marker_options)``, anything else through
    ``read_orientation_csv``."""
    path = Path(path)
    if is_vicon_csv(path):
        return orientation_from_markers(read_vicon_csv(path, subject), **marker_options)
    if marker_options:
        raise ValueError(f"{path} is not a Nexus marker export; marker options "
                         f"{sorted(marker_options)} do not apply")
    return read_orientation_csv(path)



def _svd_rotation(h: np.ndarray) -> np.ndarray:
    """V diag(1, 1, d) U^T of each h = U S V^T (N, 3, 3), d = det(V U^T) (1 where it is 0)."""
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(np.einsum("nji,nkj->nik", vt, u)))  # det(V U^T)
    d = np.where(d == 0, 1.0, d)
    fix = np.ones((len(h), 3))
    fix[:, 2] = d
    return np.einsum("nji,nj,nkj->nik", vt, fix, u)  # V diag(1, 1, d) U^T


_WRAP = np.ix_([0, 1, 2, 0, 1], [0, 1, 2, 0, 1])  # rows and columns 0, 1, 2, then 0, 1 again


def _cofactor(m: np.ndarray) -> np.ndarray:
    """Cofactor matrices of matrices stored component-first (3, 3, N): det(x) x^-T,
    cof[i, j] = m[i+1, j+1] m[i+2, j+2] - m[i+1, j+2] m[i+2, j+1] (indices mod 3)."""
    # one gather of the wrapped rows and columns, then the four shifted factors are views
    e = m[_WRAP]
    return e[1:4, 1:4] * e[2:5, 2:5] - e[1:4, 2:5] * e[2:5, 1:4]


def _nearest_rotation(h: np.ndarray) -> np.ndarray:
    """The rotation of the Kabsch fit, ``_svd_rotation(h)`` (N, 3, 3), by whole-stack
    arithmetic where it is safe (a third of the SVD's cost on a few thousand frames).

    With h = U S V^T and e = det(U) det(V), x = h^T and cof(x) = e V diag(s2 s3, s1 s3, s1 s2)
    U^T, the orthogonal polar factor of y = x + cof(x) is V diag(1, 1, e) U^T, the fit's
    rotation, for any proper fit (e = +1) and, for a reflection (e = -1), while s3 < s2 / s1
    (|h|_F^2 = 3): markers near a plane, as on a platform. It is found by the scaled Newton
    iteration y <- (y / g + g y^-T) / 2, g = |det y|^(1/3). Frames whose markers are near a
    line, reflections with markers off a plane, and any frame not settled go to the SVD."""
    x = h.transpose(2, 1, 0) + 0.0  # x[i, j, n]: the n-th h^T, components first
    scale = np.sqrt((x * x).sum(axis=(0, 1)) / 3.0)
    newton = scale > 0
    x = x / np.where(newton, scale, 1.0)
    cof = _cofactor(x)
    det = (x[0] * cof[0]).sum(axis=0)
    cof2 = (cof * cof).sum(axis=(0, 1))  # s1^2 s2^2 + ...: well above 0 off a line
    # s3 < s2 / s1 / 2 for a reflection: 3 |det| |x|^2 < |cof|^2 / 2 implies it
    newton &= (cof2 > 9e-6) & ((det > 0) | (9.0 * np.abs(det) < 0.5 * cof2))
    out = np.empty_like(x)
    todo = np.flatnonzero(newton)
    # every frame on the Newton path (the usual case): the whole stacks, no gather
    y = x + cof if len(todo) == len(newton) else x[:, :, todo] + cof[:, :, todo]
    for _ in range(30):
        cof_y = _cofactor(y)
        det_y = (y[0] * cof_y[0]).sum(axis=0)
        g = np.cbrt(np.abs(det_y))
        new = 0.5 * (y / g + cof_y * (g / det_y))
        # quadratic convergence: a step under 1e-8 leaves the new iterate ~1e-16 from the
        # limit (one more step would only confirm it)
        done = np.abs(new - y).max(axis=(0, 1)) < 1e-8
        if not done.any():  # none settled at this step (the first few): nothing to gather
            y = new
            continue
        out[:, :, todo[done]] = new[:, :, done]
        todo, y = todo[~done], new[:, :, ~done]
        if not len(todo):
            break
    newton[todo] = False  # not settled
    out = out.transpose(2, 0, 1).copy()
    if not newton.all():
        out[~newton] = _svd_rotation(h[~newton])
    return out


def kabsch(layout, points, weights=None) -> tuple[Rotation, np.ndarray, np.ndarray]:
    """Least-squares rigid fit ``points ~ R (layout - c_layout) + c_points`` per frame.

    layout: (M, 3) or (N, M, 3) reference positions; points: (N, M, 3) (NaN allowed where the
    weight is 0); weights: (N, M) >= 0, default 1 where ``points`` is finite. The centroids
    are the weighted ones of each frame's own markers; the SVD's reflection is removed
    (det R = +1). Returns the rotations (N), the translations ``t`` with
    ``points ~ R layout + t`` (N, 3) and the weighted RMS residual (N,) (units of the input).
    A frame with total weight 0 gets the identity and a NaN residual.
    """
    r, trans, rms = _rigid_fit(layout, points, weights)
    return _rotation(r), trans, rms


def _rotation(m: np.ndarray) -> Rotation:
    """``Rotation.from_matrix`` of rotation matrices (orthonormal to rounding, det +1, as the
    fit makes them): its checks skipped where scipy offers it (they cost 20 times the
    conversion, which is then the same bits)."""
    return Rotation.from_matrix(m, **_ASSUME_VALID)


_ASSUME_VALID = ({"assume_valid": True}
                 if "assume_valid" in inspect.signature(Rotation.from_matrix).parameters else {})


def _rigid_fit(layout, points, weights=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``kabsch`` with the rotations as matrices (N, 3, 3)."""
    pts = np.asarray(points, dtype=float)
    if pts.ndim == 2:
        pts = pts[None]
    if pts.ndim != 3 or pts.shape[-1] != 3:
        raise ValueError(f"points must have shape (N, M, 3), got {np.shape(points)}")
    lay = np.broadcast_to(np.asarray(layout, dtype=float), pts.shape)
    finite = np.all(np.isfinite(pts), axis=-1) & np.all(np.isfinite(lay), axis=-1)
    w = finite.astype(float) if weights is None else np.where(finite, weights, 0.0)
    if w.shape != pts.shape[:2]:
        raise ValueError(f"weights must have shape {pts.shape[:2]}, got {w.shape}")
    p = np.where(finite[..., None], pts, 0.0)
    q = np.where(finite[..., None], lay, 0.0)
    wsum = w.sum(axis=1)
    safe = np.where(wsum > 0, wsum, 1.0)[:, None]
    w3 = w[:, None, :]  # (N, 1, M): weighted sums over the markers as stacked products
    cp = np.matmul(w3, p)[:, 0] / safe
    cq = np.matmul(w3, q)[:, 0] / safe
    dp = p - cp[:, None]
    dq = q - cq[:, None]
    h = np.matmul(dq.transpose(0, 2, 1) * w3, dp)  # sum w (q - cq)(p - cp)^T
    r = _nearest_rotation(h)
    r[wsum == 0] = np.eye(3)
    trans = cp - np.matmul(r, cq[..., None])[..., 0]
    res = np.matmul(dq, r.transpose(0, 2, 1)) - dp
    rms = np.sqrt(np.matmul(w3, (res * res).sum(axis=-1)[..., None])[:, 0, 0] / safe[:, 0])
    rms[wsum == 0] = np.nan
    return r, trans, rms


def _spread(layout: np.ndarray, vis: np.ndarray) -> np.ndarray:
    """Per frame, the RMS distance (m) of the visible layout markers from their best line
    (computed once per set of visible markers: a recording has a few dozen at most)."""
    if vis.shape[1] > 62:
        return _spread_of(layout, vis)
    code = vis.astype(np.int64) @ (np.int64(1) << np.arange(vis.shape[1], dtype=np.int64))
    _, first, which = np.unique(code, return_index=True, return_inverse=True)
    return _spread_of(layout, vis[first])[which]


def _spread_of(layout: np.ndarray, vis: np.ndarray) -> np.ndarray:
    w = vis.astype(float)
    n = np.maximum(w.sum(axis=1), 1.0)
    c = np.einsum("nm,mi->ni", w, layout) / n[:, None]
    d = layout[None] - c[:, None]
    cov = np.einsum("nm,nmi,nmj->nij", w, d, d) / n[:, None, None]
    ev = np.linalg.eigvalsh(cov)  # ascending
    return np.sqrt(np.maximum(ev[:, 1], 0.0))


def orientation_from_markers(markers: MarkerTrajectories, center: str = "Center",
                             plus_y: str = "+Y", reference: str = "median",
                             vertical: str = "lab", min_markers: int = 3,
                             min_spread_m: float = 0.005, max_residual_m: float = 0.005,
                             reference_frame: int | None = None,
                             static_window_s: float = 1.0,
                             still_rad: float = 0.03,
                             planar_tol_m: float = PLANAR_TOLERANCE_M) -> MeasuredOrientation:
    """Platform orientation (platform -> base) of every frame with enough markers.

    Parameters
    ----------
    markers: marker positions (m, lab frame).
    center, plus_y: marker names; the direction from ``center`` to ``plus_y`` in the
        reference frame, levelled, is the base frame's +y axis (yaw zero).
    reference: "first" uses the first frame that sees every marker (or ``reference_frame``,
        a frame number) as the layout; "median" then refines the layout: every frame that
        sees every marker is fitted to it and mapped back, and the per-coordinate median of
        those is the layout (less noise; the reference frame's pose stays the zero).
    vertical: "lab" (default) takes the lab's +Z (VICON's floor calibration) as the base z
        axis; "markers" takes the normal of the plane through the layout markers, pointing to
        lab +Z (for markers on a flat platform; a lab whose Z is not vertical), and raises
        ``MocapFormatError`` when the layout is farther than ``planar_tol_m`` (RMS, m) from
        its best plane.
    min_markers: fewest visible markers for a fit (>= 3).
    min_spread_m: a frame whose visible markers lie within this RMS distance (m) of one line
        is dropped (the rotation about that line is undefined).
    max_residual_m: a frame whose RMS fit residual (m) exceeds this is dropped (a swapped or
        ghost marker).
    static_window_s: the zero pose is the mean pose of the frames from the reference frame
        on, up to this long (s), for as long as they stay within ``still_rad`` (rad) of it
        (the platform waits at home); 0 uses the reference frame alone.

    The rotation of frame ``t`` relative to the reference frame, seen in the lab, is ``Q_t``;
    with ``L`` the base axes in lab coordinates, the orientation is ``L^T Q_t L``.
    """
    if reference not in ("first", "median"):
        raise ValueError(f"reference must be 'first' or 'median', got {reference!r}")
    if vertical not in VERTICALS:
        raise ValueError(f"vertical must be 'lab' or 'markers', got {vertical!r}")
    if not planar_tol_m > 0:
        raise ValueError(f"planar_tol_m must be positive (m), got {planar_tol_m!r}")
    if not static_window_s >= 0:
        raise ValueError(f"static_window_s must be >= 0 (s), got {static_window_s!r}")
    if min_markers < 3:
        raise ValueError(f"min_markers must be >= 3 for a rigid fit, got {min_markers}")
    src = markers.source or None
    if len(markers.names) < 3:
        raise MocapFormatError(f"a rigid fit needs at least 3 markers, the subject has "
                               f"{len(markers.names)}: {', '.join(markers.names)}", src)
    ic, iy = markers.index(center), markers.index(plus_y)
    pos = markers.position
    vis = markers.visible
    full = np.flatnonzero(vis.all(axis=1))
    if reference_frame is None:
        if not full.size:
            raise MocapFormatError(f"no frame sees all {len(markers.names)} markers, so there "
                                   "is no reference layout; pass reference_frame", src)
        r = int(full[0])
    else:
        hits = np.flatnonzero(markers.frame == reference_frame)
        if not hits.size:
            raise ValueError(f"reference_frame {reference_frame} is not in the file "
                             f"(frames {markers.frame[0]}..{markers.frame[-1]})")
        r = int(hits[0])
        if not vis[r].all():
            missing = [n for n, v in zip(markers.names, vis[r]) if not v]
            raise MocapFormatError(f"reference frame {reference_frame} misses markers "
                                   f"{', '.join(missing)}", src)
    layout = pos[r].copy()
    if reference == "median" and full.size > 1:
        r_full, trans, _ = _rigid_fit(layout, pos[full])
        # R^T (p - t): each frame's markers carried back onto the reference pose
        back = np.einsum("nji,nmj->nmi", r_full, pos[full] - trans[:, None])
        layout = np.median(back, axis=0)
    if static_window_s > 0:
        # the zero pose: the mean pose over the still frames that follow the reference frame
        # (one frame's noise, ~2 mrad at 0.3 mm, would otherwise bias every sample)
        win = np.flatnonzero((markers.t_mocap >= markers.t_mocap[r])
                             & (markers.t_mocap <= markers.t_mocap[r] + static_window_s)
                             & (vis.sum(axis=1) >= min_markers))
        rot_w, trans_w, _ = kabsch(layout, pos[win])
        moved = rot_w.magnitude() > still_rad
        stop = int(np.argmax(moved)) if moved.any() else len(win)
        if moved.any():  # leave out the frames just before it moved: the start of a motion
            rate = 1.0 / max(float(np.median(np.diff(markers.t_mocap))), 1e-9)
            stop = max(stop - int(math.ceil(0.05 * rate)), 0)
        if stop > 1:
            mean_rot = rot_w[:stop].mean()
            layout = mean_rot.apply(layout) + trans_w[:stop].mean(axis=0)
    # base frame axes in lab coordinates
    cen = layout - layout.mean(axis=0)
    _, sv, vt = np.linalg.svd(cen)
    off_plane = float(sv[2] / math.sqrt(len(layout)))  # RMS distance from the best plane (m)
    if vertical == "markers":
        if sv[1] < min_spread_m * math.sqrt(len(layout)):
            raise MocapFormatError("the layout markers are collinear; cannot find the "
                                   "platform's plane", src)
        if off_plane > planar_tol_m:
            raise MocapFormatError(
                f"the markers are not coplanar ({off_plane * 1e3:.2f} mm RMS from their best "
                f"plane, tolerance {planar_tol_m * 1e3:.2f} mm): their plane's normal is not "
                "the platform's vertical; use the lab vertical (VICON floor calibration)", src)
        z = vt[2] * (1.0 if vt[2][2] >= 0 else -1.0)
    else:
        z = np.array([0.0, 0.0, 1.0])
    d = layout[iy] - layout[ic]
    y = d - np.dot(d, z) * z
    if np.linalg.norm(y) < 1e-3 * max(np.linalg.norm(d), 1e-12) or np.linalg.norm(d) == 0:
        raise MocapFormatError(f"markers {center!r} and {plus_y!r} are vertical of one "
                               "another in the reference frame: no yaw direction", src)
    y /= np.linalg.norm(y)
    x = np.cross(y, z)
    lab_from_base = np.column_stack([x, y, z])
    # fit every frame
    n_vis = vis.sum(axis=1)
    r_all, _, rms = _rigid_fit(layout, pos)
    spread = _spread(layout, vis)
    ok = (n_vis >= min_markers) & (spread >= min_spread_m)
    ok &= np.where(np.isfinite(rms), rms, np.inf) <= max_residual_m
    if ok.sum() < 2:
        raise MocapFormatError(f"only {int(ok.sum())} frames have {min_markers} or more "
                               "usable markers", src)
    l_mat = lab_from_base
    r_base = np.matmul(np.matmul(l_mat.T, r_all[ok]), l_mat)  # L^T Q L
    return MeasuredOrientation(
        markers.t_mocap[ok], _rotation(r_base), markers.frame[ok],
        n_markers=n_vis[ok], rms_residual_m=rms[ok], dropped=markers.frame[~ok],
        reference_frame=int(markers.frame[r]), lab_from_base=Rotation.from_matrix(l_mat),
        source=markers.source, vertical=vertical, layout_off_plane_m=off_plane)
