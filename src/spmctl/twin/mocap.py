"""Motion capture: markers on the platform seen at 100 Hz on the mocap's own clock.

A frame ``k`` is taken when the mocap clock reads ``k / rate``. Marker ``m`` at platform
position ``p_m`` is seen at ``x = R_lab (R p_m) + o_lab + n`` (lab frame, noise ``n``), or not at
all during a dropout (one begins with ``dropout_prob`` per frame and marker and lasts a
geometric number of frames of mean ``dropout_mean_frames``). ``write_vicon_csv`` writes the
frames as VICON Nexus exports them: a "Trajectories" section, the frame rate,
``subject:marker`` names,
``Frame, Sub Frame, X, Y, Z, ...``, units in mm, and empty cells for a dropped marker.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

from spmctl.files import atomic_write
from spmctl.twin.settings import MocapSettings

__all__ = ["MocapFrames", "MocapModel", "write_vicon_csv"]


@dataclass(frozen=True)
class MocapFrames:
    """Motion-capture frames.

    frame: frame numbers (N,) (1-based, as Nexus writes them); t_mocap: mocap clock (s) (N,);
    t_true: true time (s) (N,); names: marker names (M,); position: lab-frame marker
    positions (m) (N, M, 3), NaN where a marker dropped out.
    """

    frame: np.ndarray
    t_mocap: np.ndarray
    t_true: np.ndarray
    names: tuple[str, ...]
    position: np.ndarray


class MocapModel:
    """Marker geometry, noise and dropouts (a dropout running on carries over between chunks)."""

    def __init__(self, settings: MocapSettings, rng: np.random.Generator):
        self.settings = settings
        # separate streams, so that the draws do not depend on how time is chunked
        self._rng_noise, self._rng_drop, self._rng_len = rng.spawn(3)
        self.names = tuple(m[0] for m in settings.markers)
        self.markers = np.array([m[1:] for m in settings.markers], dtype=float)  # (M, 3) m
        self.lab = Rotation.from_euler("z", settings.lab_yaw_rad)
        self.lab_offset = np.asarray(settings.lab_offset_m, dtype=float)
        self._lab_m = self.lab.as_matrix()
        self._markers_t = np.ascontiguousarray(self.markers.T)  # (3, M)
        self._carry = np.zeros(len(self.names), dtype=np.int64)  # frames still dropped

    def observe(self, rot) -> np.ndarray:
        """Marker positions (N, M, 3) in m, lab frame, for platform poses ``rot`` (a Rotation
        or rotation matrices (N, 3, 3))."""
        s = self.settings
        m = (rot.as_matrix() if isinstance(rot, Rotation) else np.asarray(rot)).reshape(-1, 3, 3)
        # x = R_lab R p_m + o_lab, as (N, 3, M) products turned to (N, M, 3)
        lab = np.swapaxes(self._lab_m @ m @ self._markers_t, 1, 2) + self.lab_offset
        n = len(m)
        noise = self._rng_noise.standard_normal(lab.shape) * s.marker_noise_m
        u = self._rng_drop.random((n, len(self.names)))
        lengths = self._rng_len.geometric(1.0 / s.dropout_mean_frames, size=u.shape)
        if s.dropout_prob > 0:
            # a dropout starts with dropout_prob per frame and lasts a geometric number of
            # frames; `end` is the first frame after the latest dropout begun so far
            frame = np.arange(n)[:, None]
            end = np.where(u < s.dropout_prob, frame + lengths, -1)
            end = np.maximum(np.maximum.accumulate(end, axis=0), self._carry[None])
            dropped = frame < end
            self._carry = np.maximum(end[-1] - n, 0) if n else self._carry
            lab = np.where(dropped[..., None], np.nan, lab + noise)
        else:
            lab = lab + noise
        return lab


def write_vicon_csv(path: str | Path, frames: MocapFrames, subject: str = "SPM") -> Path:
    """Write frames as a VICON Nexus "Trajectories" CSV (positions in mm, 6 decimals)."""
    path = Path(path)
    rate = 0.0
    if len(frames.t_mocap) > 1:
        rate = 1.0 / float(np.median(np.diff(frames.t_mocap)))
    with atomic_write(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(["Trajectories"])
        w.writerow([f"{rate:.0f}"])
        names_row = ["", ""]
        for name in frames.names:
            names_row += [f"{subject}:{name}", "", ""]
        w.writerow(names_row)
        w.writerow(["Frame", "Sub Frame"] + ["X", "Y", "Z"] * len(frames.names))
        w.writerow(["", ""] + ["mm"] * (3 * len(frames.names)))
        # the rows as csv.writer writes them, in one % operation: "%.6f" of NaN is "nan",
        # which becomes the empty cell of a dropped marker (no number contains "nan")
        n = len(frames.frame)
        cols = 3 * len(frames.names)
        cells = np.empty((n, cols + 1), dtype=object)
        cells[:, 0] = np.asarray(frames.frame, dtype=np.int64).tolist()
        cells[:, 1:] = (np.asarray(frames.position, dtype=float) * 1000.0).reshape(n, cols)
        row = "%d,0" + ",%.6f" * cols + "\r\n"
        fh.write(((row * n) % tuple(cells.ravel().tolist())).replace("nan", ""))
    return path
