"""WorkspaceResult owns its figure (.plot()) and table (.to_pandas())."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from spmctl.kinematics.spm import CoaxialSPM
from spmctl.kinematics.workspace import analyse_workspace


def test_workspace_result_plots(tmp_path):
    res = analyse_workspace(CoaxialSPM.device(), directions=12, yaws=2)
    assert isinstance(res.plot(tmp_path / "ws.png"), Figure)
    assert (tmp_path / "ws.png").stat().st_size > 1000
    np.testing.assert_allclose(res.to_pandas()["geometric_deg"], np.degrees(res.geometric))
