"""Result objects own their figures and tables: .plot() gives a Figure (and writes a PNG),
.to_pandas() a frame whose columns hold the result's own arrays."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure
from scipy.spatial.transform import Rotation

from spmctl.control.plant import TrackingResult


def test_tracking_result_plots_and_tabulates(tmp_path):
    t = np.linspace(0.0, 1.0, 51)
    rot = Rotation.from_rotvec(np.outer(t, [0.0, 0.0, 0.1]))
    err = np.column_stack([np.zeros_like(t), np.zeros_like(t), 0.01 * t])
    res = TrackingResult(t, rot, rot, np.tile([0.1, -0.2, 0.3], (51, 1)), err,
                         np.linalg.norm(err, axis=1))
    df = res.to_pandas()
    np.testing.assert_array_equal(df["geodesic"], res.geodesic)
    np.testing.assert_array_equal(df["rate_1"], -0.2)
    fig = res.plot(tmp_path / "tracking.png")
    assert isinstance(fig, Figure) and (tmp_path / "tracking.png").stat().st_size > 1000
