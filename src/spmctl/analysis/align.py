"""Time alignment of a motion-capture recording with its reference, and the errors after it.

The model: a reference sample at reference time ``t_ref`` (s, the trajectory's own time base,
which the device's clock executes) was seen by the mocap at

    t_mocap = offset_s + rate * t_ref

``rate`` (mocap seconds per reference second) takes in both clocks' rate errors: the mocap's
and the MCU's mean one (an MCU that runs 0.4 % slow stretches the executed motion by 0.4 %).
What is left after the fit is tracking error proper (plus the MCU clock's drift *within* the
run, which is not linear in time).

``align_time`` (ours): a coarse offset from the normalised cross-correlation of all three
yaw-pitch-roll channels, then offset and rate refined together by robust least squares
(``scipy.optimize.least_squares``, soft-L1 loss) on the rotation-vector error
``log(R_ref^-1 R_meas)`` over every covered reference sample. ``align_seed`` is the seed's
method for the side-by-side: one lag, from cross-correlating the yaw channel alone at the
mocap's frame spacing, no rate.

``compare`` resamples the measured orientation at the aligned reference times (Slerp between
frames; samples outside the recording or inside a gap longer than ``max_gap_s`` are left out)
and reports the project's error schema (``analysis.metrics``): geodesic angle and per-axis
yaw-pitch-roll errors wrapped to [-pi, pi).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares
from scipy.interpolate import CubicSpline
from scipy.signal import correlate
from scipy.spatial.transform import Rotation

from spmctl.analysis.metrics import compose_rows, error_series, geodesic_series, stats
from spmctl.analysis.mocap import MeasuredOrientation
from spmctl.errors import AlignmentError
from spmctl.files import save_figure
from spmctl.rotations import ypr_from_rotation
from spmctl.trajectory import Trajectory

__all__ = [
    "AlignmentError",
    "TimeAlignment",
    "Comparison",
    "coarse_offset",
    "ncc_peak",
    "align_time",
    "align_seed",
    "compare",
    "compare_rotations",
    "ReferenceSpline",
    "TimeFit",
    "METHODS",
]

METHODS = ("offset+rate", "offset", "seed")
"""Alignment methods: ours (offset and rate), ours with the rate held at 1, the seed's."""


@dataclass(frozen=True)
class TimeAlignment:
    """``t_mocap = offset_s + rate * t_ref``.

    offset_s: mocap time (s) at reference time 0; rate: mocap seconds per reference second;
    method: how it was found (``METHODS``); coarse_offset_s: the cross-correlation's offset
    (s, rate 1) the fit started from; rms_rad: RMS geodesic error (rad) over the samples used;
    n_used: reference samples used; offset_std_s, rate_std: 1-sigma uncertainty from the
    fit's Jacobian (None for the seed's method).
    """

    offset_s: float
    rate: float
    method: str
    coarse_offset_s: float | None = None
    rms_rad: float | None = None
    n_used: int | None = None
    offset_std_s: float | None = None
    rate_std: float | None = None

    @property
    def rate_ppm(self) -> float:
        """(rate - 1) in parts per million."""
        return (self.rate - 1.0) * 1e6

    def mocap_time(self, t_ref) -> np.ndarray:
        """Mocap time (s) of reference time(s) ``t_ref`` (s)."""
        return self.offset_s + self.rate * np.asarray(t_ref, dtype=float)

    def reference_time(self, t_mocap) -> np.ndarray:
        """Reference time (s) of mocap time(s) ``t_mocap`` (s)."""
        return (np.asarray(t_mocap, dtype=float) - self.offset_s) / self.rate

    def to_dict(self) -> dict:
        d = {"method": self.method, "offset_s": self.offset_s, "rate": self.rate,
             "rate_ppm": self.rate_ppm}
        for k in ("coarse_offset_s", "rms_rad", "n_used", "offset_std_s", "rate_std"):
            v = getattr(self, k)
            if v is not None:
                d[k] = v
        if self.rate_std is not None:
            d["rate_std_ppm"] = self.rate_std * 1e6
        return d


class _Sampler:
    """Slerp of a measured orientation; knows which times a recording covers.

    scipy's ``Slerp`` written out on quaternion rows, its arithmetic in its order (the same
    bits; its stacked products cost 15 times as much): frame k's quaternion times
    exp(alpha log(q_k^-1 q_k+1)), alpha the fraction of the way to frame k + 1."""

    def __init__(self, measured: MeasuredOrientation):
        self.t = measured.t_mocap
        self.dt = np.diff(self.t)
        self.q = measured.rotation.as_quat(canonical=False).T
        self.rotvec = _rotvec_of_ref_inv_meas(self.q[:, :-1], self.q[:, 1:])

    def __call__(self, t) -> Rotation:
        t = np.clip(np.asarray(t, dtype=float), self.t[0], self.t[-1])
        k = np.searchsorted(self.t, t) - 1
        k[t == self.t[0]] = 0
        alpha = (t - self.t[k]) / self.dt[k]
        v = self.rotvec[k] * alpha[:, None]  # Rotation.from_rotvec(v)
        angle = np.sqrt(np.einsum("ni,ni->n", v, v))
        a2 = angle * angle
        with np.errstate(invalid="ignore", divide="ignore"):
            big = np.sin(angle / 2) / angle
        scale = np.where(angle <= 1e-3, 0.5 - a2 / 48 + a2 * a2 / 3840, big)
        step = (v[:, 0] * scale, v[:, 1] * scale, v[:, 2] * scale, np.cos(angle / 2))
        return Rotation.from_quat(np.stack(compose_rows(self.q[:, k], step), axis=-1))

    def covered(self, t, max_gap_s: float, margin_s=0.0) -> np.ndarray:
        """True where ``t`` (s) lies inside the recording, ``margin_s`` from its ends, between
        two frames at most ``max_gap_s`` apart."""
        t = np.asarray(t, dtype=float)
        margin = np.broadcast_to(np.asarray(margin_s, dtype=float), t.shape)
        inside = (t >= self.t[0] + margin) & (t <= self.t[-1] - margin)
        k = np.clip(np.searchsorted(self.t, t), 1, len(self.t) - 1)
        gap = self.t[k] - self.t[k - 1]
        return inside & (gap <= max_gap_s + 1e-9)


def _check_gap(max_gap_s: float) -> None:
    if not max_gap_s > 0:
        raise ValueError(f"max_gap_s must be positive (s), got {max_gap_s!r}")


def _frame_step(measured: MeasuredOrientation) -> float:
    return float(np.median(np.diff(measured.t_mocap)))


MAX_GRID_SAMPLES = 5_000_000
"""Most samples of the cross-correlation grids (about 14 h at 100 Hz): a file whose frame
numbers or times jump far (a corrupt export, times in the wrong unit) is refused before the
grids are built, not after they have filled the memory."""


def _grids(reference: Trajectory, measured: MeasuredOrientation, h: float):
    """The reference's and the recording's time grids (s) at the frame spacing ``h``."""
    spans = {"reference": reference.duration,
             "recording": float(measured.t_mocap[-1] - measured.t_mocap[0])}
    for what, span in spans.items():
        if not span / h < MAX_GRID_SAMPLES:
            raise AlignmentError(
                f"the {what} spans {span:.6g} s, {span / h:.3g} frames of {h:.3g} s: more than "
                f"{MAX_GRID_SAMPLES} (frame numbers or times that jump, or times in the "
                "wrong unit?)")
    return tuple(t0 + np.arange(int(math.floor(span / h)) + 1) * h
                 for t0, span in ((reference.t[0], spans["reference"]),
                                  (measured.t_mocap[0], spans["recording"])))


def _measured_ypr(sampler: _Sampler, t: np.ndarray) -> np.ndarray:
    ypr = ypr_from_rotation(sampler(t))
    ypr[:, 0] = np.unwrap(ypr[:, 0])
    ypr[:, 2] = np.unwrap(ypr[:, 2])
    return ypr


def _reference_ypr(reference: Trajectory, t: np.ndarray) -> np.ndarray:
    ypr = reference.ypr.copy()
    ypr[:, 0] = np.unwrap(ypr[:, 0])
    ypr[:, 2] = np.unwrap(ypr[:, 2])
    return np.stack([np.interp(t, reference.t, ypr[:, k]) for k in range(3)], axis=-1)


def _parabolic(c: np.ndarray, k: int) -> float:
    if 0 < k < len(c) - 1:
        den = c[k - 1] - 2.0 * c[k] + c[k + 1]
        if den < 0:
            return k + 0.5 * (c[k - 1] - c[k + 1]) / den
    return float(k)


def ncc_peak(signal: np.ndarray, template: np.ndarray) -> float:
    """The lag (samples, fractional) at which ``template`` (n, C), mean-free, best matches a
    window of ``signal`` (L, C), L >= n: the normalised cross-correlation summed over the C
    channels, each window made mean-free per lag, the peak refined by a parabola. 1-D inputs
    are one channel. Raises AlignmentError when either holds no motion."""
    m = signal.reshape(len(signal), -1)
    r = template.reshape(len(template), -1)
    n = len(r)
    num = sum(correlate(m[:, c], r[:, c], mode="valid", method="fft") for c in range(m.shape[1]))
    c1 = np.cumsum(np.vstack([np.zeros((1, m.shape[1])), m]), axis=0)
    c2 = np.cumsum(np.vstack([np.zeros((1, m.shape[1])), m * m]), axis=0)
    s1 = c1[n:] - c1[:-n]
    s2 = c2[n:] - c2[:-n]
    var = np.maximum(s2 - s1 * s1 / n, 0.0).sum(axis=1)
    energy = float(np.sum(r * r))
    if energy <= 0 or not np.any(var > 0):
        raise AlignmentError("no motion in the reference or the recording to align on")
    ncc = num / np.sqrt(energy * np.maximum(var, 1e-30))
    return _parabolic(ncc, int(np.argmax(ncc)))


def coarse_offset(reference: Trajectory, measured: MeasuredOrientation,
                  channels: str = "ypr", outside_fraction: float = 0.25) -> float:
    """Offset (s) at rate 1 that maximises the normalised cross-correlation of the reference
    and the measured yaw-pitch-roll (``channels="ypr"``: all three summed; ``"yaw"``: yaw).

    Both are sampled at the mocap's frame spacing; the reference template is mean-free, the
    recording's window is mean-free per lag. Up to ``outside_fraction`` of the reference may
    lie outside the recording (its ends are held). The peak is refined by a parabola.
    """
    if channels not in ("ypr", "yaw"):
        raise ValueError(f"channels must be 'ypr' or 'yaw', got {channels!r}")
    h = _frame_step(measured)
    sampler = _Sampler(measured)
    t_r, t_m = _grids(reference, measured, h)
    sel = slice(0, 3) if channels == "ypr" else slice(0, 1)
    r = _reference_ypr(reference, t_r)[:, sel]
    m = _measured_ypr(sampler, t_m)[:, sel]
    r = r - r.mean(axis=0)
    n = len(r)
    pad = int(outside_fraction * n)
    if len(m) + 2 * pad < n:
        raise AlignmentError(f"the recording ({t_m[-1] - t_m[0]:.2f} s) is much shorter than "
                             f"the reference ({reference.duration:.2f} s)")
    m = np.concatenate([np.repeat(m[:1], pad, axis=0), m, np.repeat(m[-1:], pad, axis=0)])
    lag = ncc_peak(m, r)
    return float(t_m[0] + (lag - pad) * h - reference.t[0])


def align_seed(reference: Trajectory, measured: MeasuredOrientation) -> TimeAlignment:
    """The seed's alignment: one lag, the peak of the plain cross-correlation of the mean-free
    yaw channels at the mocap's frame spacing (whole frames), rate 1."""
    h = _frame_step(measured)
    sampler = _Sampler(measured)
    t_r, t_m = _grids(reference, measured, h)
    r = _reference_ypr(reference, t_r)[:, 0]
    m = _measured_ypr(sampler, t_m)[:, 0]
    xc = correlate(m - m.mean(), r - r.mean(), mode="full", method="fft")
    lag = int(np.argmax(xc)) - (len(r) - 1)
    offset = float(t_m[0] + lag * h - reference.t[0])
    rms = _rms(reference, sampler, offset, 1.0, 0.1)
    return TimeAlignment(offset, 1.0, "seed", coarse_offset_s=offset, rms_rad=rms[0],
                         n_used=rms[1])


def _rms(reference, sampler, offset, rate, max_gap_s) -> tuple[float | None, int]:
    t_m = offset + rate * reference.t
    ok = sampler.covered(t_m, max_gap_s)
    if not ok.any():
        return None, 0
    g = geodesic_series(reference.rotation[ok], sampler(t_m[ok]))
    return float(np.sqrt(np.mean(g * g))), int(ok.sum())


def _quat_rows_from_ypr(ypr: np.ndarray):
    """``Rotation.from_euler("ZYX", ypr).as_quat(canonical=False)`` as rows (4, N): the
    elementary quaternions composed in scipy's order (the same bits, a tenth of its cost)."""
    half = 0.5 * ypr.T
    c, s = np.cos(half), np.sin(half)
    zero = np.zeros_like(c[0])
    qz = (zero, zero, s[0], c[0])
    return compose_rows(compose_rows(qz, (zero, s[1], zero, c[1])), (s[2], zero, zero, c[2]))


def _rotvec_of_ref_inv_meas(q_ref, q_meas) -> np.ndarray:
    """``(Rotation.from_quat(q_ref).inv() * Rotation.from_quat(q_meas)).as_rotvec()`` (N, 3)
    for unit quaternion rows (4, N) as ``Rotation`` holds them: scipy's composition,
    normalisation and logarithm written out on whole rows (the same bits)."""
    r0, r1, r2, r3 = q_ref
    x, y, z, w = compose_rows((-r0, -r1, -r2, r3), q_meas)
    n = np.sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    sign = np.where(w < 0, -1.0, 1.0)  # the rotation vector of the quaternion with w >= 0
    x, y, z, w = x * sign, y * sign, z * sign, w * sign
    angle = 2.0 * np.arctan2(np.sqrt(x * x + y * y + z * z), w)
    a2 = angle * angle
    with np.errstate(invalid="ignore", divide="ignore"):
        big = angle / np.sin(0.5 * angle)
    scale = np.where(angle <= 1e-3, 2.0 + a2 / 12.0 + 7.0 * a2 * a2 / 2880.0, big)
    return np.stack([scale * x, scale * y, scale * z], axis=-1)


class ReferenceSpline:
    """The reference orientation at any time: a cubic spline of its (unwrapped) yaw-pitch-roll
    (the seed's references are 10 Hz-smoothed waves sampled at 50 Hz, which a cubic follows to
    well below a microstep); held at the ends."""

    def __init__(self, reference: Trajectory):
        self.t = reference.t
        self.spline = CubicSpline(reference.t, _reference_ypr(reference, reference.t), axis=0)

    def ypr(self, t) -> np.ndarray:
        return self.spline(np.clip(np.asarray(t, dtype=float), self.t[0], self.t[-1]))

    def ypr_rate(self, t) -> np.ndarray:
        """The time derivative of ``ypr`` (rad/s): 0 where it is held."""
        t = np.asarray(t, dtype=float)
        inside = (t >= self.t[0]) & (t <= self.t[-1])
        return self.spline(np.clip(t, self.t[0], self.t[-1]), 1) * inside[:, None]

    def __call__(self, t) -> Rotation:
        return Rotation.from_euler("ZYX", self.ypr(t))


def _reference_times(x, t, t_mc: float, half: float) -> np.ndarray:
    """Reference times (s) of mocap times ``t`` (s) at the fit's point ``x`` (see align_time)."""
    return x[0] + (1.0 + x[1] / half) * (t - t_mc)


class TimeFit:
    """One pass of ``align_time``'s fit: the residual ``log(ref(tau)^-1 meas)`` (raveled, 3N)
    of the frames at mocap times ``t`` (s) (N,), measured as unit quaternion rows ``meas``
    (x, y, z, w; (4, N)), and its Jacobian (3N, 2), at the point ``x`` = (reference time at
    mocap time ``t_mc`` (s), the rate's time shift at ``half`` s from it (s)):
    ``tau = x[0] + (1 + x[1] / half) (t - t_mc)``.

    ``least_squares`` asks for the Jacobian at the point whose residual it has just had: the
    terms of that point are kept for it (a Jacobian costs a third of a residual then, where
    finite differences cost two residuals)."""

    def __init__(self, ref: ReferenceSpline, t: np.ndarray, meas: np.ndarray, t_mc: float,
                 half: float):
        self.ref, self.t, self.meas, self.t_mc, self.half = ref, t, meas, t_mc, half
        self._last = None  # (x, tau, ypr, rotation vectors) of the last residual

    def residual(self, x) -> np.ndarray:
        tau = _reference_times(x, self.t, self.t_mc, self.half)
        ypr = self.ref.ypr(tau)
        rv = _rotvec_of_ref_inv_meas(_quat_rows_from_ypr(ypr), self.meas)
        self._last = (np.array(x, dtype=float), tau, ypr, rv)
        return rv.ravel()

    def jac(self, x) -> np.ndarray:
        """d residual / dx (3N, 2): with e = log(E), E = ref(tau)^-1 meas and the reference's
        body-frame angular velocity w, de/dtau = -J_l^-1(e) w (E moves as exp(-w dtau) E)."""
        if self._last is None or not np.array_equal(self._last[0], x):
            self.residual(x)
        _, tau, ypr, e = self._last
        dy, dp, dr = self.ref.ypr_rate(tau).T
        sp, cp = np.sin(ypr[:, 1]), np.cos(ypr[:, 1])
        sr, cr = np.sin(ypr[:, 2]), np.cos(ypr[:, 2])
        w = (dr - dy * sp, dp * cr + dy * cp * sr, dy * cp * cr - dp * sr)
        ex, ey, ez = e.T
        th2 = ex * ex + ey * ey + ez * ez
        small = th2 < 1e-8
        th = np.sqrt(np.where(small, 1.0, th2))
        c = np.where(small, 1.0 / 12.0 + th2 / 720.0,
                     1.0 / (th * th) - (1.0 + np.cos(th)) / (2.0 * th * np.sin(th)))
        # J_l^-1(e) w = w - e x w / 2 + c e x (e x w), by components (np.cross costs more)
        a = _cross((ex, ey, ez), w)
        b = _cross((ex, ey, ez), a)
        dtau_dx1 = (self.t - self.t_mc) / self.half
        out = np.empty((len(tau), 3, 2))
        for k in range(3):
            out[:, k, 0] = -(w[k] - 0.5 * a[k] + c * b[k])
            out[:, k, 1] = out[:, k, 0] * dtau_dx1
        return out.reshape(-1, 2)


def _cross(a, b):
    """Rows of a x b from component rows (3 arrays each), as np.cross computes them."""
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])

def align_time(reference: Trajectory, measured: MeasuredOrientation, fit_rate: bool = True,
               coarse_offset_s: float | None = None, f_scale_rad: float = 0.02,
               loss: str = "soft_l1", max_gap_s: float = 0.1,
               max_rate_error: float = 0.05, rms: bool = True) -> TimeAlignment:
    """Offset and clock-rate ratio of ``measured`` against ``reference`` (see module doc).

    The fit compares every measured frame with the reference at that frame's reference time
    ``(t_mocap - offset) / rate`` (a cubic spline of the reference): the noisy side is never
    interpolated, since Slerp between two noisy frames halves their noise at mid-frame and
    would pull the fit towards alignments that put the samples there (a bias of ~80 ppm at
    0.3 mm marker noise).

    coarse_offset_s: start of the fit (s); None runs ``coarse_offset`` (all three channels).
    f_scale_rad: residual size (rad) beyond which the robust loss discounts a frame (a step
        loss, a bad frame). loss: any ``least_squares`` loss ("linear" for plain least
        squares). max_gap_s: only used for the final RMS at the reference times.
    max_rate_error: the rate is sought within 1 ± this.
    rms: also the RMS geodesic error at the reference times (``rms_rad``, ``n_used``); False
        leaves them None (for a caller that ``compare``s next, which has them).
    Raises ``AlignmentError`` when fewer than 20 frames fall inside the reference.
    """
    _check_gap(max_gap_s)
    if not f_scale_rad > 0:
        raise ValueError(f"f_scale_rad must be positive (rad), got {f_scale_rad!r}")
    if not 0 < max_rate_error < 0.5:
        raise ValueError(f"max_rate_error must lie in (0, 0.5), got {max_rate_error!r}")
    coarse = coarse_offset(reference, measured) if coarse_offset_s is None \
        else float(coarse_offset_s)
    ref = ReferenceSpline(reference)
    t_m = measured.t_mocap
    r0, r1 = float(reference.t[0]), float(reference.t[-1])
    # frames that the coarse alignment puts inside the reference (any rate within bounds)
    span = t_m - coarse
    t_c = float(np.mean(span[(span >= r0) & (span <= r1)])) if np.any(
        (span >= r0) & (span <= r1)) else 0.5 * (r0 + r1)
    t_mc = t_c + coarse  # mocap time at the reference's middle
    half = max(0.5 * (r1 - r0), 1e-3)
    # x = (reference time at mocap time t_mc (s), time shift at the span's ends from the rate (s))
    x = np.array([t_c, 0.0])
    bound = max_rate_error * half
    lower = np.array([-np.inf, -bound if fit_rate else -1e-12])
    upper = np.array([np.inf, bound if fit_rate else 1e-12])
    result = None
    q_meas = measured.rotation.as_quat(canonical=False).T
    for _ in range(2):  # the frames used are chosen at the start point, then again at the fit
        margin = 0.02 + (max_rate_error if result is None else 0.002) * np.abs(t_m - t_mc)
        tau = _reference_times(x, t_m, t_mc, half)
        used = (tau >= r0 + margin) & (tau <= r1 - margin)
        if used.sum() < 20:
            raise AlignmentError(f"only {int(used.sum())} frames fall inside the reference at "
                                 "the coarse alignment; does the recording hold this trial?")
        fit = TimeFit(ref, t_m[used], q_meas[:, used], t_mc, half)
        x0 = np.clip(x, lower + 1e-15, upper - 1e-15)
        result = least_squares(fit.residual, x0, jac=fit.jac, bounds=(lower, upper),
                               loss=loss, f_scale=f_scale_rad, x_scale=np.array([1e-3, 1e-3]),
                               method="trf")
        x = result.x
    inv_rate = 1.0 + x[1] / half  # reference s per mocap s
    rate = 1.0 / inv_rate
    offset = t_mc - rate * x[0]
    # 1-sigma from the Gauss-Newton covariance of the (loss-weighted) fit
    offset_std = rate_std = None
    jac = result.jac
    dof = max(jac.shape[0] - 2, 1)
    sigma2 = 2.0 * result.cost / dof
    try:
        if fit_rate:
            cov = np.linalg.inv(jac.T @ jac) * sigma2
            # offset = t_mc - x0 / inv_rate, rate = 1 / inv_rate: first-order propagation
            g = np.array([-1.0 / inv_rate, x[0] / (inv_rate ** 2 * half)])
            offset_std = float(math.sqrt(max(g @ cov @ g, 0.0)))
            rate_std = float(math.sqrt(max(cov[1, 1], 0.0))) / (half * inv_rate ** 2)
        else:
            offset_std = float(math.sqrt(sigma2 / max(float(jac[:, 0] @ jac[:, 0]), 1e-300)))
    except np.linalg.LinAlgError:
        pass
    rms_rad, n_used = _rms(reference, _Sampler(measured), offset, rate, max_gap_s) if rms \
        else (None, None)
    return TimeAlignment(float(offset), float(rate), "offset+rate" if fit_rate else "offset",
                         coarse_offset_s=coarse, rms_rad=rms_rad, n_used=n_used,
                         offset_std_s=offset_std, rate_std=rate_std)


@dataclass(frozen=True)
class Comparison:
    """A reference against a measurement at the reference's own times.

    name: the trial; label: a short name for tables and legends (e.g. "YPRT" or
    "YPRT, seed alignment"); t_ref: reference times used (s) (K,); rot_ref, rot_meas:
    reference and measured orientation at those times (platform -> base, K); errors: signed
    per-axis errors (measured minus reference, wrapped, rad) and the geodesic angle (rad),
    (K,) each; summary: the error schema of ``analysis.metrics``; alignment: how mocap time
    was mapped (None when the measurement was already on the reference's clock);
    n_reference: reference samples in all (those not covered by the recording are left out).
    """

    name: str
    label: str
    t_ref: np.ndarray
    rot_ref: Rotation
    rot_meas: Rotation
    errors: dict[str, np.ndarray]
    summary: dict[str, dict[str, float]]
    alignment: TimeAlignment | None = None
    n_reference: int = 0
    meta: dict = field(default_factory=dict)

    @property
    def ypr_ref(self) -> np.ndarray:
        """Reference yaw-pitch-roll (rad) (K, 3), yaw and roll unwrapped."""
        return _unwrapped(self.rot_ref)

    @property
    def ypr_meas(self) -> np.ndarray:
        """Measured yaw-pitch-roll (rad) (K, 3), unwrapped, then shifted by whole turns to lie
        nearest the reference."""
        ref, meas = self.ypr_ref, _unwrapped(self.rot_meas)
        turns = np.round(np.median(meas - ref, axis=0) / (2 * np.pi))
        return meas - turns * 2 * np.pi

    def to_pandas(self):
        """One row per sample: t_ref, reference and measured YPR, the errors (rad)."""
        import pandas as pd

        ref, meas = self.ypr_ref, self.ypr_meas
        cols = {"t_ref": self.t_ref}
        for k, axis in enumerate(("yaw", "pitch", "roll")):
            cols[f"{axis}_ref"] = ref[:, k]
            cols[f"{axis}_meas"] = meas[:, k]
        for axis, e in self.errors.items():
            cols[f"err_{axis}"] = e
        return pd.DataFrame(cols)

    def plot(self, path=None):
        """Reference and measured yaw-pitch-roll (deg) and the errors (deg) against the
        reference's time; a matplotlib ``Figure`` (no backend chosen), also written as PNG
        when ``path`` is given."""
        from matplotlib.figure import Figure

        fig = Figure(figsize=(9, 6))
        top, bottom = fig.subplots(2, 1, sharex=True)
        ref, meas = np.degrees(self.ypr_ref), np.degrees(self.ypr_meas)
        for k, axis in enumerate(("yaw", "pitch", "roll")):
            line, = top.plot(self.t_ref, meas[:, k], lw=0.9, label=axis)
            top.plot(self.t_ref, ref[:, k], ":", color=line.get_color(), lw=1.2)
        top.set_ylabel("angle (deg), reference dotted")
        top.legend(fontsize=8)
        for axis, e in self.errors.items():
            bottom.plot(self.t_ref, np.degrees(e), lw=0.8, label=axis)
        bottom.set_ylabel("error (deg)")
        bottom.set_xlabel("t (s)")
        bottom.legend(fontsize=8)
        top.set_title(self.label or self.name)
        fig.tight_layout()
        if path is not None:
            save_figure(fig, path, dpi=110)
        return fig


def _unwrapped(rot: Rotation) -> np.ndarray:
    ypr = ypr_from_rotation(rot)
    ypr[:, 0] = np.unwrap(ypr[:, 0])
    ypr[:, 2] = np.unwrap(ypr[:, 2])
    return ypr


def compare_rotations(name: str, t_ref, rot_ref: Rotation, rot_meas: Rotation,
                      label: str | None = None, alignment: TimeAlignment | None = None,
                      n_reference: int | None = None) -> Comparison:
    """A ``Comparison`` of orientations already sampled at the same times ``t_ref`` (s)."""
    t_ref = np.asarray(t_ref, dtype=float)
    if len(t_ref) != len(rot_ref) or len(rot_ref) != len(rot_meas):
        raise ValueError(f"t_ref ({len(t_ref)}), rot_ref ({len(rot_ref)}) and rot_meas "
                         f"({len(rot_meas)}) must have the same length")
    series = error_series(rot_ref, rot_meas)
    summary = {axis: stats(s) for axis, s in series.items()}
    return Comparison(name, label or name, t_ref, rot_ref, rot_meas, series, summary,
                      alignment, len(t_ref) if n_reference is None else int(n_reference))


def compare(reference: Trajectory, measured: MeasuredOrientation, alignment: TimeAlignment,
            label: str | None = None, max_gap_s: float = 0.1,
            reference_rotation: Rotation | None = None) -> Comparison:
    """Errors of ``measured`` against ``reference`` at the reference's sample times mapped
    through ``alignment``; samples outside the recording or in gaps over ``max_gap_s`` are
    left out. Raises ``AlignmentError`` when none is left. ``reference_rotation``:
    ``reference.rotation`` where the caller has it already (for several comparisons)."""
    _check_gap(max_gap_s)
    sampler = _Sampler(measured)
    t_m = alignment.mocap_time(reference.t)
    ok = sampler.covered(t_m, max_gap_s)
    if not ok.any():
        raise AlignmentError(f"no reference sample of '{reference.name}' falls inside the "
                             f"recording at offset {alignment.offset_s:.3f} s")
    if reference_rotation is None:
        reference_rotation = reference.rotation
    elif len(reference_rotation) != len(reference):
        raise ValueError(f"reference_rotation holds {len(reference_rotation)} samples, the "
                         f"reference {len(reference)}")
    return compare_rotations(reference.name, reference.t[ok], reference_rotation[ok],
                             sampler(t_m[ok]), label=label, alignment=alignment,
                             n_reference=len(reference))
