"""``analysis.markers.kabsch`` against the textbook SVD solution, on the layouts it meets:
markers near a plane (a platform), off a plane, exactly planar, near a line, mirrored
(a reflection the fit must not return), with or without noise and missing markers."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from spmctl.analysis.markers import kabsch

LAYOUTS = {
    "platform": np.array([[0, 0, 0], [0, 30, 1.5], [66, 24, -0.8], [-21, -72, -0.4],
                          [-82, -9, 1.4]]) * 1e-3,
    "planar": np.array([[0, 0, 0], [0, 30, 0], [66, 24, 0], [-21, -72, 0], [-82, -9, 0]]) * 1e-3,
    "solid": np.array([[0, 0, 0], [40, 0, 10], [0, 50, -20], [-30, -20, 40], [10, 10, 60]]) * 1e-3,
    "near a line": np.array([[0, 0, 0], [10, 0, 0], [20, 0, 0], [30, 0.001, 0],
                             [40, 0, 0.0001]]) * 1e-3,
}


def _svd_kabsch(q: np.ndarray, p: np.ndarray) -> np.ndarray:
    """The rotation of the least-squares fit p ~ R q + t of one frame (textbook Kabsch)."""
    dq, dp = q - q.mean(axis=0), p - p.mean(axis=0)
    u, _, vt = np.linalg.svd(dq.T @ dp)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    return vt.T @ np.diag([1.0, 1.0, d]) @ u.T


@pytest.mark.parametrize("name", sorted(LAYOUTS))
@pytest.mark.parametrize("noise_m", [0.0, 3e-4, 3e-3])
@pytest.mark.parametrize("mirror", [False, True])
def test_kabsch_is_the_svd_fit(name, noise_m, mirror):
    layout = LAYOUTS[name]
    rng = np.random.default_rng(7)
    n = 400
    true = Rotation.random(n, random_state=3)
    pts = np.einsum("nij,mj->nmi", true.as_matrix(), layout)
    pts = pts + rng.normal(0, noise_m, pts.shape) + np.array([0.5, -0.2, 0.8])
    if mirror:
        pts[..., 2] *= -1.0  # mirrored markers: the best proper rotation, never a reflection
    pts[::7, 1] = np.nan  # some frames with a marker missing
    rot, _, rms = kabsch(layout, pts)
    r = rot.as_matrix()
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)
    for k in range(n):
        seen = np.isfinite(pts[k]).all(axis=1)
        want = _svd_kabsch(layout[seen], pts[k, seen])
        np.testing.assert_allclose(r[k], want, atol=1e-12, err_msg=f"frame {k}")
    if noise_m == 0 and not mirror:
        np.testing.assert_allclose(rms, 0.0, atol=1e-12)
        if name != "near a line":  # (there the rotation about the line is noise)
            np.testing.assert_allclose(r, true.as_matrix(), atol=1e-9)


def test_kabsch_of_frames_without_markers_is_the_identity():
    layout = LAYOUTS["platform"]
    pts = np.full((3, 5, 3), np.nan)
    pts[1] = layout + 0.1
    rot, _, rms = kabsch(layout, pts)
    np.testing.assert_array_equal(rot.as_matrix()[[0, 2]], np.repeat(np.eye(3)[None], 2, 0))
    assert np.isnan(rms[[0, 2]]).all() and rms[1] < 1e-12
