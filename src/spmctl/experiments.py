"""The suite behind ``spmctl run``: the seed's trials and test modes on the twin, both firmwares.

Every session goes the way a real one does: host (``spmctl.host.session``) -> protocol lines
-> emulated device (firmware on the twin) over an in-process link on a virtual clock. A session
folder holds the host's recording (serial.csv, telemetry.csv, clock.csv, meta.json,
reference.csv) and the twin's (twin/truth.csv, twin/mocap.csv in VICON form, ...).

Test modes (the seed's): ``standalone`` closed loop judged by the device's own estimate
(Table 1), ``external-open`` and ``external-closed`` judged by motion capture (Tables 2, 3).
On the twin one closed-loop session gives both the standalone and the external closed-loop
figures (the seed ran them as separate sessions; the device cannot tell the difference).
"""

from __future__ import annotations

import os
import re
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.spatial.transform import Rotation

from spmctl.analysis.metrics import error_summary, geodesic_series
from spmctl.config import check_workers
from spmctl.errors import ConfigError
from spmctl.files import fresh_folder, write_text
from spmctl.rotations import rotation_from_ypr
from spmctl.runfolder import (
    LOST_STEPS,
    check_run_folder,
    read_serial,
    read_telemetry,
    write_estimation,
)
from spmctl.trajectory import SEED_TRIALS, TRIALS, trial
from spmctl.twin.recording import needs_truth, write_recording
from spmctl.twin.settings import TwinSettings
from spmctl.units import TICK_S

__all__ = ["MODES", "CALIBRATED", "CALIBRATION_TRIAL", "FIRMWARES", "FirmwareChoice",
           "SuiteSettings", "SessionJob", "SessionOutcome", "plan", "run_suite",
           "run_twin_session", "calibrate_twin", "session_errors", "sent_trajectory"]

MODES = ("standalone", "external-open", "external-closed")
"""The seed's three test modes."""
CALIBRATION_TRIAL = "CAL"
"""The calibration session's trajectory (``trajectory.calibration_sweep``, not a trial)."""
CALIBRATED = "spmctl+cal"
"""Our firmware loaded with the calibration identified from the calibration session."""


@dataclass(frozen=True)
class FirmwareChoice:
    """A firmware as the suite names it: the device variant it runs (``device.variants``),
    whether the calibration session's model is loaded into it, whether the host corrects the
    device clock's rate (our host with our firmware: it answers ``Q``), and whether estimation
    and control run on the host against the board firmware (``host.hosted.HostedDevice``)."""

    name: str
    variant: str
    calibrated: bool
    clock_correction: bool
    hosted: bool


FIRMWARES: dict[str, FirmwareChoice] = {c.name: c for c in (
    FirmwareChoice("seed", "seed", calibrated=False, clock_correction=False, hosted=False),
    FirmwareChoice("spmctl", "spmctl", calibrated=False, clock_correction=True, hosted=True),
    FirmwareChoice(CALIBRATED, "spmctl", calibrated=True, clock_correction=True, hosted=True),
)}
"""The firmwares ``spmctl run --firmware`` chooses from, by name."""


@dataclass(frozen=True)
class SuiteSettings:
    """What ``spmctl run`` runs. trials: names from the catalogue; modes: subset of MODES;
    preset: hardware preset of the twin (a name or ``TwinSettings``); firmwares: "seed"
    and/or "spmctl"; seed: random seed
    (each session derives its own from it); workers: processes (0 = one per core);
    out: the run folder; faults: a ``spmctl.twin.faults.FaultSpec`` injected into every
    trajectory session (not the calibration session), or None; calibration_file: an
    identified calibration (JSON) for ``spmctl+cal`` instead of a calibration session."""

    trials: tuple[str, ...] = SEED_TRIALS
    modes: tuple[str, ...] = MODES
    preset: str | TwinSettings = "thesis"
    firmwares: tuple[str, ...] = ("seed", "spmctl", CALIBRATED)
    seed: int = 0
    workers: int = 0
    out: Path = Path("runs/suite")
    faults: object = None
    calibration_file: Path | None = None

    def __post_init__(self):
        bad = [t for t in self.trials if t.upper() not in TRIALS]
        if bad:
            raise ConfigError(f"unknown trial(s) {bad}; choose from {', '.join(TRIALS)}")
        bad = [m for m in self.modes if m not in MODES]
        if bad:
            raise ConfigError(f"unknown mode(s) {bad}; choose from {', '.join(MODES)}")
        from spmctl.twin.settings import PRESETS

        bad = [f for f in self.firmwares if f not in FIRMWARES]
        if bad:
            raise ConfigError(f"unknown firmware(s) {bad}; choose from {', '.join(FIRMWARES)}")
        if isinstance(self.preset, str) and self.preset not in PRESETS:
            raise ConfigError(f"unknown preset {self.preset!r}; choose from "
                              f"{', '.join(PRESETS)}")
        if not self.trials or not self.modes or not self.firmwares:
            raise ConfigError("choose at least one trial, one mode and one firmware")
        check_workers("SuiteSettings.workers", self.workers)


@dataclass
class SessionOutcome:
    """One session's result: which (firmware, loop, trial), the host's outcome, and per test
    mode the error series and summaries."""

    firmware: str
    loop: str
    trial: str
    folder: Path
    outcome: str
    message: str
    clock_rate: float | None
    xoff: int
    max_fifo: int
    errors: dict = field(default_factory=dict)  # mode -> error schema
    series: dict = field(default_factory=dict)  # mode -> DataFrame (t, ref ypr, meas ypr)
    notes: dict = field(default_factory=dict)
    faults: dict = field(default_factory=dict)  # {"injected": [...], "detected": [...], ...}


def _session_seed(seed: int, firmware: str, loop: str, name: str) -> int:
    """Every session runs on the same device: one build, one IMU part (the seed's thesis had
    one device); only the trajectory differs."""
    return seed


def _move_pattern():
    """The tight form of a ``MoveTrajectory`` line (as the host writes it: tags and integers
    of up to 18 digits, which an int64 holds, nothing else), built from its declaration, and
    the lowest, highest values and scale of each of its wire integers."""
    from spmctl.protocol import MoveTrajectory

    spec = MoveTrajectory.spec
    body = "".join(re.escape(tag) + "([+-]?[0-9]{1,18})" for _, _, tag, _ in spec.components())
    fields = [f for f in spec.fields for _ in range(f.count)]
    return (re.compile(re.escape(spec.prefix) + body), np.array([f.lo for f in fields]),
            np.array([f.hi for f in fields]), np.array([f.scale for f in fields]))


def sent_trajectory(serial: dict) -> np.ndarray:
    """The trajectory lines the host sent, in order: (K, 6) ypr (rad) and rates (rad/s), as
    ``protocol.parse_command`` reads them."""
    from spmctl import protocol as P

    lines = [text for direction, text in zip(serial["dir"], serial["text"])
             if direction == "tx" and text.startswith("M")]
    # the host's tight form read here in whole arrays (a tenth of parse_command's cost on
    # ~1000 lines); any other line, or one with a value out of range, goes to parse_command
    pattern, lo, hi, scale = _move_pattern()
    hits = [pattern.fullmatch(text) if len(text) <= P.MAX_LINE_BYTES else None
            for text in lines]
    wire = np.array([m.groups() for m in hits if m is not None], dtype=np.int64)
    wire = wire.reshape(-1, len(scale))
    ok = np.all((wire >= lo) & (wire <= hi), axis=1)
    values = wire / scale  # Field.from_wire: the integer over its scale
    if len(wire) == len(lines) and ok.all():
        return values
    rows, k = [], 0
    for text, m in zip(lines, hits):
        if m is not None:
            k += 1
            if ok[k - 1]:
                rows.append(values[k - 1])
                continue
        cmd = P.parse_command(text)
        if isinstance(cmd, P.MoveTrajectory):
            rows.append((*cmd.ypr, *cmd.ypr_rate))
    return np.array(rows, dtype=float).reshape(-1, len(scale))


def session_errors(folder: Path, traj_name, loop: str, truth, mocap_path: Path | None,
                   clock_true_from_device, modes: tuple[str, ...] | None = None,
                   rate_fit: bool = True) -> tuple[dict, dict, dict]:
    """Errors of one recorded session: standalone (device estimate vs the lines it executed, on
    the device clock), external (motion capture vs the reference on the host clock), and the
    twin's truth (only a twin has it) for checking the mocap analysis.

    ``modes``: the keys wanted ("standalone" or "standalone-open", "external-closed" or
    "external-open", "truth-external-..."); the others are not computed (a sweep keeps one).
    Default all. ``rate_fit``: ``analysis.external.external_errors``' (False: the offset fit
    alone, for a caller that keeps only the errors). Returns (errors, series, notes) keyed by
    mode.
    """
    errors, series, notes = {}, {}, {}
    folder = check_run_folder(folder)
    tel = read_telemetry(folder)  # the two files it needs, not the whole run folder
    sent = sent_trajectory(read_serial(folder))
    state_code = 4 if loop == "closed" else 3
    in_traj = np.flatnonzero(tel.state == state_code)
    if len(in_traj) == 0 or len(sent) == 0:
        return errors, series, {"error": "the trajectory never ran"}
    own = "standalone" if loop == "closed" else "standalone-open"
    ext = "external-closed" if loop == "closed" else "external-open"
    wanted = {own, ext, "truth-" + ext} if modes is None else set(modes)
    # line k runs on the k-th tick after the one that took C/O
    t0_dev = float(tel.t_device[in_traj[0]]) + TICK_S
    if own in wanted:
        # the device's own view, in either loop (in open loop: the seed's Figure 15)
        k = np.arange(len(sent))
        t_dev_lines = t0_dev + k * TICK_S
        ref_lines = rotation_from_ypr(sent[:, :3])
        tel_t = tel.t_device
        idx = np.searchsorted(tel_t, t_dev_lines - 1e-6).clip(0, len(tel) - 1)
        ok = np.abs(tel_t[idx] - t_dev_lines) < 1e-3
        est = tel.rotation[idx[ok]]
        errors[own], series[own] = _own_errors(t_dev_lines[ok] - t0_dev, ref_lines[ok], est)
    # the reference in host (= lab) time: sample j at t_j = j/50 s after the first line ran
    traj = trial(traj_name) if isinstance(traj_name, str) else traj_name
    t0_true = float(clock_true_from_device(t0_dev))
    external = (ext in wanted and mocap_path is not None and mocap_path.exists()
                and _has_external())
    truth = truth if "truth-" + ext in wanted else None
    ref_rotation = traj.rotation if truth is not None or external else None  # (once)
    if truth is not None:
        t_true = t0_true + traj.t
        inside = t_true <= truth.t_true[-1]
        idx = np.searchsorted(truth.t_true, t_true[inside]).clip(0, len(truth.t_true) - 1)
        errors["truth-" + ext] = error_summary(ref_rotation[inside], truth.rotation[idx])
    if external:
        from spmctl.analysis.external import external_errors

        summary, frame, info = external_errors(traj, mocap_path, t0_true,
                                               reference_rotation=ref_rotation,
                                               rate_fit=rate_fit)
        errors[ext] = summary
        series[ext] = frame
        notes[ext] = info
    return errors, series, notes


def _has_external() -> bool:
    try:
        import spmctl.analysis.external  # noqa: F401
    except ImportError:
        return False
    return True


def _own_errors(t, ref: Rotation, meas: Rotation) -> tuple[dict, pd.DataFrame]:
    """``error_summary(ref, meas)`` and the per-sample frame, each rotation's yaw-pitch-roll
    and the geodesic error computed once for both (as ``metrics.error_series`` computes
    them)."""
    from spmctl.analysis.metrics import stats
    from spmctl.rotations import wrap_angle, ypr_from_rotation

    r, m = ypr_from_rotation(ref), ypr_from_rotation(meas)
    geodesic = geodesic_series(ref, meas)
    e = wrap_angle(m - r)  # rotations.ypr_error
    summary = {axis: stats(v) for axis, v in
               (("geodesic", geodesic), ("yaw", e[:, 0]), ("pitch", e[:, 1]), ("roll", e[:, 2]))}
    frame = pd.DataFrame({"t": t, "ref_yaw": r[:, 0], "ref_pitch": r[:, 1], "ref_roll": r[:, 2],
                          "yaw": m[:, 0], "pitch": m[:, 1], "roll": m[:, 2],
                          "geodesic": geodesic})
    return summary, frame


@dataclass(frozen=True)
class SessionJob:
    """One session of the suite: ``firmware`` (a name of ``FIRMWARES``) on the twin of
    ``hardware`` (a preset name or ``TwinSettings``) built from ``seed``, in ``loop`` ("open" or
    "closed"), on trial ``trial`` (or ``CAL``), recorded into ``folder``; ``calibration``: the
    calibration's JSON path for a calibrated firmware; ``duration_s`` shortens the
    trajectory; ``faults``: a ``spmctl.twin.faults.FaultSpec`` drawn for the session, or
    None."""

    hardware: object
    firmware: str
    loop: str
    trial: str
    seed: int
    folder: Path
    calibration: str | None = None
    duration_s: float | None = None
    faults: object = None

    @property
    def key(self) -> tuple[str, str, str]:
        return (self.firmware, self.loop, self.trial)

    def run(self) -> SessionOutcome:
        return run_twin_session(self.hardware, self.firmware, self.loop, self.trial, self.seed,
                                self.folder, self.calibration, self.duration_s,
                                faults=self.faults)


def _run_job(job: SessionJob) -> SessionOutcome:
    return job.run()


def run_twin_session(hardware, firmware: str, loop: str, name: str, seed: int, folder,
                     calibration=None, duration_s: float | None = None, *,
                     faults=None, control: dict | None = None,
                     twin_files: tuple[str, ...] | None = None,
                     modes: tuple[str, ...] | None = None,
                     rate_fit: bool = True, estimation_log: bool = True) -> SessionOutcome:
    """One session of the suite, exactly as ``spmctl run`` runs it: ``firmware`` (a variant,
    or ``spmctl+cal`` with ``calibration``, a ``Calibration`` or its JSON path) on the twin of
    ``hardware`` (a preset name or ``TwinSettings``) built from ``seed``, in ``loop`` ("open"
    or "closed"), on trial ``name`` (or ``CAL``, the calibration sweep), recorded into
    ``folder``. ``faults``: a ``spmctl.twin.faults.FaultSpec`` whose draw for this session is
    injected (not into the calibration sweep). ``duration_s`` shortens the trajectory (default:
    the catalogue's). ``control``: the controller's settings by name
    (``device.variants.with_control``: PID gains, feedforward), for the device's firmware or
    the host's control alike. ``twin_files``: which files of the twin's recording go under
    ``twin/`` (``twin.recording.TWIN_FILES``; default all; the errors are read from
    ``mocap.csv``); the twin keeps its truth record only where a file
    (``twin.recording.TRUTH_FILES``) or a mode ("truth-...") reads it. ``modes``,
    ``rate_fit``: which errors are computed, and whether the external ones are aligned
    through the offset-and-rate fit first (``session_errors``; default all, and so).
    ``estimation_log``: whether a calibrated firmware runs its fused filter beside the model
    to write ``device/estimation.csv`` (False: the same session, no such file; the filter
    serves that file alone)."""
    from spmctl.device.emulator import LoopbackLink, make_emulator
    from spmctl.device.variants import variant, with_control
    from spmctl.host.session import SessionSettings, run_session
    from spmctl.trajectory import calibration_sweep

    # the twin keeps its truth record only for a file or an error that reads it
    truth = needs_truth(twin_files) or (name != CALIBRATION_TRIAL and (
        modes is None or any(m.startswith("truth-") for m in modes)))
    folder = fresh_folder(folder)  # reserved before the hosted device records into it
    try:
        choice = FIRMWARES[firmware]
    except KeyError:
        raise ConfigError(f"unknown firmware {firmware!r}; choose from "
                          f"{', '.join(FIRMWARES)}") from None
    extra = {} if duration_s is None else {"duration_s": duration_s}
    traj = calibration_sweep(**extra) if name == CALIBRATION_TRIAL else trial(name, **extra)
    drawn = [] if faults is None or name == CALIBRATION_TRIAL else \
        faults.draw(float(traj.t[-1]), f"{firmware}/{loop}/{name}", seed)
    fw_variant = with_control(variant(choice.variant), control)
    emu = make_emulator(hardware, fw_variant, seed=seed, calibration=calibration,
                        faults=drawn, truth=truth)
    settings = SessionSettings(mode=loop, clock_correction=choice.clock_correction,
                               telemetry_period_ticks=1)
    preset_name = hardware if isinstance(hardware, str) else hardware.name
    link = LoopbackLink(emu)
    if choice.hosted:
        # our firmware: the board's source on the emulated MCU, estimation and control here
        from spmctl.calibration import Calibration
        from spmctl.host.hosted import HostedDevice

        cal = calibration
        if cal is not None and not isinstance(cal, Calibration):
            cal = Calibration.load(cal)
        link = HostedDevice(link, fw_variant, spm=emu.twin.nominal, calibration=cal,
                            lever_arm_m=emu.twin.settings.imu.lever_arm_m, record_dir=folder)
        hosted = link
        # the fused filter beside a calibrated model serves device/estimation.csv alone
        link.fw.log_estimation = estimation_log
        emu.arm_when = lambda: hosted.fw.state in (3, 4)
    res = run_session(link, traj, folder, settings,
                      meta={"firmware": firmware, "preset": preset_name, "seed": seed,
                            "calibration": None if calibration is None else str(calibration),
                            **({"control": dict(control)} if control else {})})
    if choice.hosted:
        link.close()
    emu.finish()
    rec = emu.twin.recording()
    write_recording(rec, folder / "twin", emu.twin.settings, seed, files=twin_files)
    if name == CALIBRATION_TRIAL:
        errors, series, notes = {}, {}, {}
    else:
        errors, series, notes = session_errors(folder, traj, loop,
                                               rec.truth if rec.has_truth else None,
                                               folder / "twin" / "mocap.csv",
                                               emu.twin.clock.true_from_device, modes,
                                               rate_fit)
    stalls = [e for e in rec.events if e.kind == "stall"]
    slips = [e for e in rec.events if e.kind == "slip"]
    notes["steps"] = {"stalls": len(stalls), "stalled_microsteps": float(sum(
        e.microsteps for e in stalls)), "slips": len(slips),
        "slipped_microsteps": float(sum(abs(e.microsteps) for e in slips)),
        "longest_stall_s": max((e.duration_s for e in stalls), default=0.0)}
    fault_report = _fault_report(emu, link.fw if choice.hosted else emu.firmware, res, drawn,
                                 folder)
    return SessionOutcome(firmware, loop, name, folder, res.outcome, res.message,
                          res.clock_rate, res.xoff_count, res.max_fifo_bytes, errors, series,
                          notes, fault_report)


def _fault_report(emu, fw, res, faults, folder: Path) -> dict:
    """Injected faults and the host's lost-step reports, both in s after the trajectory
    started (lab time); the device's own view of each detection goes to
    ``device/lost_steps.json`` and, with a calibration, its fused filter's per-sample
    innovations to ``device/estimation.csv``."""
    import json

    t0 = emu.trajectory_start
    true_of = emu.twin.clock.true_from_device
    detected, repaired = [], []
    for ev in res.lost_steps:
        t = float(true_of(ev["t_device_s"])) - t0 if t0 is not None else float("nan")
        detected.append({"t_s": round(t, 4), "actuator": int(ev["actuator"]),
                         "microsteps": int(ev["microsteps"])})
        repaired.append(bool(ev["repaired"]))
    write_text(folder / LOST_STEPS, json.dumps(
        [e.to_dict() for e in fw.lost_step_events], indent=2))
    if fw.estimation_log:
        write_estimation(folder, fw.estimation_log)
    return {"injected": [{"t_s": f.t_s, "actuator": f.actuator, "microsteps": f.microsteps}
                         for f in faults],
            "detected": detected, "repaired": repaired,
            "kinds": [f.kind for f in faults]}


def calibrate_twin(hardware, seed: int, folder, duration_s: float | None = None,
                   twin_files: tuple[str, ...] | None = None):
    """The suite's calibration of one built device: record the calibration session (our
    firmware, open loop, the calibration sweep) into ``folder`` and identify the device from
    its host recording and motion capture only. Returns the ``Calibration``. ``twin_files``:
    as for ``run_twin_session`` (``mocap.csv`` is needed)."""
    from spmctl.calibration import calibrate_session

    folder = run_twin_session(hardware, "spmctl", "open", CALIBRATION_TRIAL, seed, folder,
                              duration_s=duration_s,
                              twin_files=twin_files).folder  # a new one if that held files
    return calibrate_session(folder, folder / "twin" / "mocap.csv")


def plan(settings: SuiteSettings) -> list[SessionJob]:
    loops = []
    if "standalone" in settings.modes or "external-closed" in settings.modes:
        loops.append("closed")
    if "external-open" in settings.modes:
        loops.append("open")
    jobs = []
    for fw in settings.firmwares:
        for loop in loops:
            for name in settings.trials:
                name = name.upper()
                folder = settings.out / "sessions" / fw / loop / name
                cal = str(calibration_path(settings)) if FIRMWARES[fw].calibrated else None
                jobs.append(SessionJob(settings.preset, fw, loop, name,
                                       _session_seed(settings.seed, fw, loop, name), folder,
                                       cal, faults=settings.faults))
    return jobs


def calibration_path(settings: SuiteSettings) -> Path:
    if settings.calibration_file is not None:
        return Path(settings.calibration_file)
    return settings.out / "calibration" / "calibration.json"


def run_calibration(settings: SuiteSettings) -> Path:
    """Record the calibration session (our firmware, open loop, the calibration sweep) and
    identify the built device from its host recording and motion capture only."""
    cal = calibrate_twin(settings.preset, settings.seed, settings.out / "calibration" / "session")
    return cal.save(calibration_path(settings))


_RELATIVE_COST = {True: 1.0, False: 0.65}
"""CPU time of a session per second of trajectory, hosted firmware (estimation and control on
the host, the board's firmware under emulation) against the seed's firmware inside the device
model: measured on YPRS (``thesis``), ~6 CPU s against ~4 (the seed's yaw table aside). Only the
order of the jobs depends on it."""


def _expected_cost(job: SessionJob) -> float:
    traj = trial(job.trial) if job.trial != CALIBRATION_TRIAL else None
    duration = traj.duration if traj is not None else 30.0
    if job.duration_s is not None:
        duration = min(duration, job.duration_s)
    return duration * _RELATIVE_COST[FIRMWARES[job.firmware].hosted]


def _build_yaw_tables(settings: SuiteSettings, jobs: list[SessionJob]) -> None:
    """Build (into this process's cache) the yaw table of each firmware among ``jobs`` that
    needs one, for the twin's nominal geometry, as its sessions would."""
    from spmctl.device.firmware import cached_yaw_table
    from spmctl.device.variants import variant
    from spmctl.twin import DigitalTwin, preset

    names = {FIRMWARES[j.firmware].variant for j in jobs}
    if not any(variant(n).yaw.needs_table for n in names):
        return
    hw = preset(settings.preset) if isinstance(settings.preset, str) else settings.preset
    cached_yaw_table(DigitalTwin(hw, seed=settings.seed).nominal.link_angles)


def run_suite(settings: SuiteSettings, progress=None) -> list[SessionOutcome]:
    """Run every session of the suite (in parallel processes) and return their outcomes.

    With ``spmctl+cal`` among the firmwares, a calibration session runs first (beside the other
    sessions) and its identified model is loaded into those sessions' firmware. Each worker
    builds the seed firmware's yaw table the first time it needs it.
    """
    jobs = plan(settings)
    # a calibration session first unless a calibration file is given
    needs_session = settings.calibration_file is None
    waits = [needs_session and FIRMWARES[j.firmware].calibrated for j in jobs]
    later = [j for j, w in zip(jobs, waits) if w]
    now = [j for j, w in zip(jobs, waits) if not w]
    workers = settings.workers or min(len(jobs), os.cpu_count() or 1)
    results: list[SessionOutcome] = []

    def _done(res: SessionOutcome) -> None:
        results.append(res)
        if progress:
            progress(len(results), len(jobs), res)

    if workers <= 1:
        if later:
            run_calibration(settings)
        for job in now + later:
            _done(job.run())
    else:
        import multiprocessing as mp
        from concurrent.futures import FIRST_COMPLETED, wait

        fork = hasattr(os, "fork")
        ctx = mp.get_context("fork") if fork else mp.get_context()
        # longest first (the calibration session heads the critical path), and never more
        # jobs handed out than there are workers, so that the calibrated sessions, ready once
        # the calibration is, go before the cheaper ones still waiting and no worker is left
        # with a long job at the end while the other idles
        ready = sorted(now, key=_expected_cost, reverse=True)
        # the calibration in a process of its own, started first: meanwhile the seed
        # firmware's yaw table is built here, once, and the session processes forked after
        # share it (each would otherwise build its own, seconds of CPU apiece)
        cal_pool = ProcessPoolExecutor(max_workers=1, mp_context=ctx) if later else None
        try:
            cal_future = cal_pool.submit(run_calibration, settings) if later else None
            if fork:
                _build_yaw_tables(settings, jobs)
            with ProcessPoolExecutor(max_workers=workers, mp_context=ctx) as pool:
                pending = {cal_future} if cal_future is not None else set()
                while pending or ready:
                    while ready and len(pending) < workers:
                        pending.add(pool.submit(_run_job, ready.pop(0)))
                    finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                    for fut in finished:
                        if fut is cal_future:
                            fut.result()  # raises if the calibration failed
                            ready = sorted(ready + later, key=_expected_cost, reverse=True)
                            cal_pool.shutdown(wait=False)
                        else:
                            _done(fut.result())
        finally:
            if cal_pool is not None:
                cal_pool.shutdown(wait=True, cancel_futures=True)
    order = {j.key: i for i, j in enumerate(jobs)}
    results.sort(key=lambda r: order[(r.firmware, r.loop, r.trial)])
    return results
