"""The vehicle's motion as a motion cue sees it: specific force and angular rate in its body frame.

Frame (ISO 8855): x forward, y left, z up, origin at the sensor. Specific force ``f`` (m/s²) is
what an accelerometer reads: ``f = R^T (a + g e_z)``, (0, 0, +g) at rest on level ground.
Angular rate ``omega_body`` (rad/s) is what a gyroscope reads.

``read_vehicle_csv`` reads the forms that loggers write (docs/cueing.md lists them); each
column's name carries its unit, so a file never needs a flag to be read right.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.signal import butter, sosfiltfilt
from scipy.spatial.transform import Rotation

from spmctl.errors import CueingError
from spmctl.units import STANDARD_GRAVITY as GRAVITY

__all__ = ["VehicleMotion", "read_vehicle_csv", "vehicle_from_orientation", "FORMS"]

MAX_SPECIFIC_FORCE = 5.0 * GRAVITY
"""Largest |specific force| (m/s²) accepted from a recording: more is a unit mix-up or a crash."""
MAX_RATE = 10.0
"""Largest |angular rate| (rad/s) accepted from a recording."""
MIN_STEP_S = 1e-5
"""Smallest median sample spacing (s) accepted (100 kHz): less is a time in ms, us or ns."""
MAX_GAP_S = 60.0
"""Longest gap (s) between two samples accepted: across more, the logger stopped."""

_TIME = ("t", "time", "t_s", "time_s")
FORMS = {
    "specific force (m/s²)": ("ax", "ay", "az"),
    "specific force (g)": ("ax_g", "ay_g", "az_g"),
    "CAN longitudinal/lateral (g)": ("long_g", "lat_g"),
    "CAN longitudinal/lateral (m/s²)": ("long_m_s2", "lat_m_s2"),
    "angular rate (rad/s)": ("wx", "wy", "wz"),
    "angular rate (deg/s)": ("wx_dps", "wy_dps", "wz_dps"),
    "CAN yaw rate": ("yaw_rate", "yaw_rate_dps"),
    "orientation (rad)": ("roll", "pitch", "yaw"),
    "orientation (deg)": ("roll_deg", "pitch_deg", "yaw_deg"),
    "orientation (quaternion)": ("qw", "qx", "qy", "qz"),
    "gravity-free acceleration (m/s²)": ("lin_ax", "lin_ay", "lin_az"),
    "gravity-free acceleration (g)": ("lin_ax_g", "lin_ay_g", "lin_az_g"),
}
"""The column families ``read_vehicle_csv`` understands (any subset of a family may be given
where docs/cueing.md says so); names are case-insensitive."""


@dataclass(frozen=True)
class VehicleMotion:
    """A vehicle recording on its own time base.

    name: label; t: (N,) s, strictly increasing; specific_force: (N, 3) m/s², body frame;
    omega_body: (N, 3) rad/s, body frame; form: how the file gave them (for reports).
    """

    name: str
    t: np.ndarray
    specific_force: np.ndarray
    omega_body: np.ndarray
    form: str = "specific force and angular rate"
    notes: tuple[str, ...] = field(default=())

    def __post_init__(self):
        t = np.asarray(self.t, dtype=float)
        f = np.asarray(self.specific_force, dtype=float)
        w = np.asarray(self.omega_body, dtype=float)
        if t.ndim != 1 or len(t) < 2:
            raise CueingError(f"vehicle recording '{self.name}': needs at least 2 samples")
        for label, arr in (("specific_force", f), ("omega_body", w)):
            if arr.shape != (len(t), 3):
                raise CueingError(f"vehicle recording '{self.name}': {label} must have shape "
                                  f"({len(t)}, 3), got {arr.shape}")
        _check_values(self.name, t, f, w)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "specific_force", f)
        object.__setattr__(self, "omega_body", w)

    def __len__(self) -> int:
        return len(self.t)

    @property
    def duration(self) -> float:
        """Time from the first to the last sample (s)."""
        return float(self.t[-1] - self.t[0])

    def resample(self, rate_hz: float, cutoff_hz: float | None = None) -> "VehicleMotion":
        """The recording on a uniform grid ``t = 0, 1/rate, ...`` from its first sample.

        With ``cutoff_hz`` the signals are first low-passed (4th-order Butterworth, forward and
        backward: no lag) on a uniform grid at the recording's own rate, so that vibration
        above what the platform can make does not alias into the cue.
        """
        if not rate_hz > 0:
            raise CueingError(f"rate must be > 0 Hz, got {rate_hz!r}")
        t0 = self.t[0]
        n = int(math.floor(self.duration * rate_hz + 1e-9)) + 1
        grid = np.arange(n) / rate_hz
        src_t, f, w = self.t - t0, self.specific_force, self.omega_body
        if cutoff_hz is not None:
            fs = max(1.0 / float(np.median(np.diff(src_t))), rate_hz)
            m = int(math.floor(self.duration * fs + 1e-9)) + 1
            fine = np.arange(m) / fs
            f, w = _interp(fine, src_t, f), _interp(fine, src_t, w)
            if cutoff_hz < 0.45 * fs and m > 30:
                sos = butter(4, cutoff_hz / (fs / 2.0), output="sos")
                f, w = sosfiltfilt(sos, f, axis=0), sosfiltfilt(sos, w, axis=0)
            src_t = fine
        return VehicleMotion(self.name, grid, _interp(grid, src_t, f), _interp(grid, src_t, w),
                             self.form, self.notes)

    def to_pandas(self):
        import pandas as pd

        return pd.DataFrame({"t": self.t, **{f"f{a}_m_s2": self.specific_force[:, i]
                                             for i, a in enumerate("xyz")},
                             **{f"w{a}_rad_s": self.omega_body[:, i]
                                for i, a in enumerate("xyz")}})

    def write_csv(self, path: str | Path) -> Path:
        """Write the canonical form: ``t, ax, ay, az, wx, wy, wz`` (s, m/s², rad/s)."""
        path = Path(path)
        data = np.column_stack([self.t, self.specific_force, self.omega_body])
        np.savetxt(path, data, delimiter=",", header="t,ax,ay,az,wx,wy,wz", comments="",
                   fmt="%.6f")
        return path


def _interp(x: np.ndarray, xp: np.ndarray, fp: np.ndarray) -> np.ndarray:
    return np.stack([np.interp(x, xp, fp[:, k]) for k in range(fp.shape[1])], axis=-1)


def _check_values(name: str, t: np.ndarray, f: np.ndarray, w: np.ndarray) -> None:
    for label, arr in (("t", t[:, None]), ("specific force", f), ("angular rate", w)):
        bad = np.flatnonzero(~np.all(np.isfinite(arr), axis=1))
        if bad.size:
            raise CueingError(f"vehicle recording '{name}': {label} is not finite at sample "
                              f"{bad[0]}")
    steps = np.diff(t)
    if np.any(steps <= 0):
        i = int(np.flatnonzero(steps <= 0)[0]) + 1
        raise CueingError(f"vehicle recording '{name}': time does not increase at sample {i} "
                          f"(t = {t[i]:.6g} s)")
    if float(np.median(steps)) > 0.5:
        raise CueingError(f"vehicle recording '{name}': samples are {np.median(steps):.3g} s "
                          "apart; motion cueing needs at least 2 samples per second")
    if float(np.median(steps)) < MIN_STEP_S:
        raise CueingError(f"vehicle recording '{name}': samples are {np.median(steps):.3g} s "
                          "apart (a unit mix-up? times are in seconds)")
    if float(steps.max()) > MAX_GAP_S:
        i = int(np.argmax(steps)) + 1
        raise CueingError(f"vehicle recording '{name}': a gap of {steps[i - 1]:.3g} s before "
                          f"sample {i} (more than {MAX_GAP_S:g} s): cue each continuous part "
                          "on its own")
    fn = np.linalg.norm(f, axis=1)
    if np.any(fn > MAX_SPECIFIC_FORCE):
        i = int(np.argmax(fn > MAX_SPECIFIC_FORCE))
        raise CueingError(f"vehicle recording '{name}': specific force {fn[i]:.1f} m/s² at "
                          f"sample {i} is above 5 g (a unit mix-up? columns in g are named "
                          "ax_g, ay_g, az_g)")
    wn = np.abs(w).max(axis=1)
    if np.any(wn > MAX_RATE):
        i = int(np.argmax(wn > MAX_RATE))
        raise CueingError(f"vehicle recording '{name}': angular rate {wn[i]:.1f} rad/s at "
                          f"sample {i} is above {MAX_RATE:g} rad/s (a unit mix-up? columns in "
                          "deg/s are named wx_dps, wy_dps, wz_dps)")


def vehicle_from_orientation(name: str, t, rot: Rotation, lin_accel=None,
                             form: str = "orientation") -> VehicleMotion:
    """Specific force and body rate from the vehicle's attitude ``rot`` (body -> level earth,
    yaw-pitch-roll as docs/conventions.md) and its gravity-free body-frame acceleration
    ``lin_accel`` (N, 3) m/s² if known: ``f = lin + R^T (0, 0, g)``; ``omega_body`` from the
    attitude by central differences of ``log(R_k^T R_k+1)``."""
    t = np.asarray(t, dtype=float)
    if len(t) < 3:
        raise CueingError(f"vehicle recording '{name}': an orientation log needs at least 3 "
                          "samples")
    if np.any(np.diff(t) <= 0):
        i = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
        raise CueingError(f"vehicle recording '{name}': time does not increase at sample {i}")
    g_body = rot.inv().apply(np.array([0.0, 0.0, GRAVITY]))
    f = g_body if lin_accel is None else g_body + np.asarray(lin_accel, dtype=float)
    inc = (rot[:-1].inv() * rot[1:]).as_rotvec() / np.diff(t)[:, None]
    mid = 0.5 * (t[:-1] + t[1:])
    w = _interp(t, mid, inc)
    return VehicleMotion(name, t, f, w, form)


# ---------------------------------------------------------------------- CSV forms
def _columns(path: Path):
    import pandas as pd

    try:
        with warnings.catch_warnings():  # mixed types are reported below, column by column
            warnings.simplefilter("ignore", pd.errors.DtypeWarning)
            df = pd.read_csv(path, comment="#", skipinitialspace=True)
    except FileNotFoundError:
        raise CueingError(f"cannot read vehicle recording {path}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise CueingError(f"cannot read vehicle recording {path}: {exc}") from None
    except (pd.errors.ParserError, pd.errors.EmptyDataError) as exc:
        msg = str(exc).strip().splitlines()[0] if str(exc).strip() else "empty file"
        raise CueingError(f"{path}: not a CSV table: {msg}") from None
    cols = {str(c).strip().lower(): c for c in df.columns}
    if len(cols) != len(df.columns):
        raise CueingError(f"{path}: two columns share a name (names are case-insensitive)")
    return df, cols


def _numeric(path: Path, df, cols: dict, names) -> np.ndarray:
    import pandas as pd

    out = []
    for n in names:
        s = df[cols[n]]
        vals = np.asarray(pd.to_numeric(s, errors="coerce"), dtype=float)
        bad = np.flatnonzero(~np.isfinite(vals))
        if bad.size:
            raise CueingError(f"{path}: column '{n}' has no number at line {bad[0] + 2} "
                              f"({s.iloc[bad[0]]!r})")
        out.append(vals)
    return np.column_stack(out)


def _family(cols: dict, names) -> list[str]:
    return [n for n in names if n in cols]


def read_vehicle_csv(path: str | Path) -> VehicleMotion:
    """Read a drive recording (docs/cueing.md, "Input forms").

    The header names the quantities and their units; missing quantities are filled as the
    docs say (no angular rate -> 0; no vertical specific force -> +g; only an orientation ->
    gravity alone). Raises ``CueingError`` with one line naming the file and what is wrong.
    """
    path = Path(path)
    df, cols = _columns(path)
    tcol = next((c for c in _TIME if c in cols), None)
    if tcol is None:
        raise CueingError(f"{path}: no time column; name it 't' (s). Columns found: "
                          f"{', '.join(cols) or 'none'}")
    if len(df) < 2:
        raise CueingError(f"{path}: needs at least 2 samples, found {len(df)}")
    t = _numeric(path, df, cols, [tcol])[:, 0]
    n = len(t)
    parts, notes = [], []

    def full(names, scale, what, partial_ok=False):
        got = _family(cols, names)
        if got and len(got) != len(names) and partial_ok and names[2] not in cols:
            return None
        if got and len(got) != len(names):
            missing = [x for x in names if x not in cols]
            raise CueingError(f"{path}: {what} needs all of {', '.join(names)}; missing "
                              f"{', '.join(missing)}")
        return _numeric(path, df, cols, names) * scale if got else None

    force = full(("ax", "ay", "az"), 1.0, "specific force", partial_ok=True)
    force_g = full(("ax_g", "ay_g", "az_g"), GRAVITY, "specific force in g", partial_ok=True)
    if force is not None and force_g is not None:
        raise CueingError(f"{path}: give the specific force once, in m/s² (ax..) or in g "
                          "(ax_g..), not both")
    force = force if force is not None else force_g
    if force is None:
        horiz = None
        for names, scale in ((("long_g", "lat_g"), GRAVITY), (("long_m_s2", "lat_m_s2"), 1.0),
                             (("ax", "ay"), 1.0), (("ax_g", "ay_g"), GRAVITY)):
            got = _family(cols, names)
            if got:
                horiz = np.zeros((n, 2))
                for k, name in enumerate(names):
                    if name in cols:
                        horiz[:, k] = _numeric(path, df, cols, [name])[:, 0] * scale
                parts.append("longitudinal/lateral only")
                notes.append("no vertical specific force in the file: +g assumed")
                break
        if horiz is not None:
            force = np.column_stack([horiz, np.full(n, GRAVITY)])
    else:
        parts.append("specific force")
    rate = full(("wx", "wy", "wz"), 1.0, "angular rate")
    rate_d = full(("wx_dps", "wy_dps", "wz_dps"), math.pi / 180.0, "angular rate in deg/s")
    if rate is not None and rate_d is not None:
        raise CueingError(f"{path}: give the angular rate once, in rad/s or in deg/s")
    rate = rate if rate is not None else rate_d
    if rate is None:
        for name, scale in (("yaw_rate", 1.0), ("yaw_rate_dps", math.pi / 180.0)):
            if name in cols:
                rate = np.zeros((n, 3))
                rate[:, 2] = _numeric(path, df, cols, [name])[:, 0] * scale
                parts.append("yaw rate")
                break
    else:
        parts.append("angular rate")
    rot = None
    ypr = full(("yaw", "pitch", "roll"), 1.0, "orientation")
    ypr_d = full(("yaw_deg", "pitch_deg", "roll_deg"), math.pi / 180.0, "orientation in deg")
    quat = full(("qx", "qy", "qz", "qw"), 1.0, "orientation quaternion")
    given = [x for x in (ypr, ypr_d, quat) if x is not None]
    if len(given) > 1:
        raise CueingError(f"{path}: give the orientation once (roll/pitch/yaw, *_deg or a "
                          "quaternion)")
    if given:
        if quat is not None:
            norms = np.linalg.norm(quat, axis=1)
            if np.any(norms < 1e-6):
                i = int(np.argmax(norms < 1e-6))
                raise CueingError(f"{path}: the quaternion at line {i + 2} is zero")
            rot = Rotation.from_quat(quat)
        else:
            rot = Rotation.from_euler("ZYX", given[0])
        parts.append("orientation")
    lin = full(("lin_ax", "lin_ay", "lin_az"), 1.0, "gravity-free acceleration")
    lin_g = full(("lin_ax_g", "lin_ay_g", "lin_az_g"), GRAVITY, "gravity-free acceleration (g)")
    lin = lin if lin is not None else lin_g
    if lin is not None and rot is None:
        raise CueingError(f"{path}: a gravity-free acceleration needs the orientation too "
                          "(roll, pitch, yaw or a quaternion) to add gravity back")
    if lin is not None and force is not None:
        raise CueingError(f"{path}: give either the specific force or the gravity-free "
                          "acceleration, not both")
    if rot is not None:
        derived = vehicle_from_orientation(path.stem, t, rot, lin)
        if force is None:
            force = derived.specific_force
            if lin is None:
                notes.append("orientation only: the specific force is gravity alone")
            else:
                parts.append("gravity-free acceleration")
        if rate is None:
            rate = derived.omega_body
            notes.append("angular rate derived from the orientation")
    if force is None and rate is None:
        known = "; ".join(f"{k}: {', '.join(v)}" for k, v in FORMS.items())
        raise CueingError(f"{path}: no motion columns found (have {', '.join(cols)}); "
                          f"expected some of {known}")
    if force is None:
        force = np.tile([0.0, 0.0, GRAVITY], (n, 1))
        notes.append("no specific force in the file: level rest (0, 0, g) assumed")
    if rate is None:
        rate = np.zeros((n, 3))
        notes.append("no angular rate in the file: 0 assumed")
    _check_g_units(path, cols, force)
    return VehicleMotion(path.stem, t, force, rate, " + ".join(parts), tuple(notes))


def _check_g_units(path: Path, cols: dict, force: np.ndarray) -> None:
    """A file with ``ax, ay, az`` in g reads ~1 at rest: say so instead of cueing 1/10 g."""
    if all(c in cols for c in ("ax", "ay", "az")):
        norm = float(np.median(np.linalg.norm(force, axis=1)))
        if 0.5 < norm < 2.0:
            raise CueingError(f"{path}: ax, ay, az look like g (median |f| = {norm:.2f}); "
                              "name the columns ax_g, ay_g, az_g for values in g")
