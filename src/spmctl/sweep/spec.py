"""The sweep specification (``SPEC.toml``): what varies, over what, how many builds, which
sessions, and the seed.

```toml
name = "thesis-yield"          # a label for the report
seed = 0                       # the whole table follows from it
builds = 200                   # built devices per point
preset = "thesis"              # hardware preset the points start from
trials = ["YPRT"]              # from the catalogue
modes = ["external-closed"]    # standalone, external-open, external-closed
firmwares = ["spmctl", "spmctl+cal"]
duration_s = 20.0              # optional: trial length (default: the catalogue's)
calibration_duration_s = 30.0  # optional: calibration sweep length
threshold_rad = 0.01           # the accuracy the yield is judged against (p95 geodesic)

[settings]                     # fixed overrides of the preset, as in a --preset file
mechanism.zero_offset_sigma_deg = 0.5

[vary]                         # a grid: every combination of the listed values is a point
"mechanism.link_angle_sigma_deg" = [0.25, 0.5, 1.0]

[draw]                         # drawn per build from its seed: uniform, normal or choice
"clock.period_error_ppm" = { uniform = [-5000.0, 5000.0] }
```

Keys of ``vary`` and ``draw`` are dotted twin settings (``section.field``, the sections of
``TwinSettings``), or the controller's under ``control.`` (``control.kp``, ``control.ki``,
``control.kd``, ``control.output_limit``, ``control.integrator_limit``: the closed loop's PID;
``control.feedforward``: ``lookahead``, ``held-rate`` or ``none``; see
``device.variants.with_control``), which every session's firmware runs with. Every point is
checked when the spec is read, so a bad value fails at once with one line naming the key.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

from spmctl.device.variants import VARIANTS, with_control
from spmctl.errors import ConfigError
from spmctl.experiments import CALIBRATED, MODES
from spmctl.trajectory import TRIALS
from spmctl.twin.settings import PRESETS, TwinSettings, preset, settings_from_dict

__all__ = ["Distribution", "SweepSpec", "load_spec", "spec_from_dict"]

# bounds far above any study, below what cannot be planned or held in memory
_MAX_BUILDS = 100_000
_MAX_DURATION_S = 3600.0
_KEYS = {"name", "seed", "builds", "preset", "trials", "modes", "firmwares", "duration_s",
         "calibration_duration_s", "threshold_rad", "settings", "vary", "draw"}
_FIRMWARES = ("seed", "spmctl", CALIBRATED)
CONTROL = "control."
"""The prefix of the controller's settings in a spec (the rest are the twin's)."""


@dataclass(frozen=True)
class Distribution:
    """A per-build random value: ``uniform`` [low, high], ``normal`` [mean, sigma] or
    ``choice`` [values...]."""

    kind: str
    args: tuple

    def draw(self, rng) -> float:
        if self.kind == "uniform":
            return float(rng.uniform(*self.args))
        if self.kind == "normal":
            return float(rng.normal(*self.args))
        return self.args[int(rng.integers(len(self.args)))]

    def candidates(self) -> tuple:
        """Values that span the distribution (to check the settings accept them)."""
        if self.kind == "uniform":
            return self.args
        if self.kind == "normal":
            mu, sd = self.args
            return (mu - 4 * sd, mu, mu + 4 * sd)
        return self.args


@dataclass(frozen=True)
class SweepSpec:
    """A parsed and checked sweep (see the module text for the fields)."""

    name: str
    seed: int
    builds: int
    preset: str
    trials: tuple[str, ...]
    modes: tuple[str, ...]
    firmwares: tuple[str, ...]
    duration_s: float | None = None
    calibration_duration_s: float | None = None
    threshold_rad: float = 0.01
    settings: dict = field(default_factory=dict)
    vary: dict = field(default_factory=dict)   # dotted key -> tuple of levels
    draw: dict = field(default_factory=dict)   # dotted key -> Distribution
    source: dict = field(default_factory=dict, repr=False)

    def points(self) -> list[dict]:
        """The grid: one dict (dotted key -> value) per point, in a fixed order."""
        keys = list(self.vary)
        return [dict(zip(keys, combo)) for combo in itertools.product(*self.vary.values())]

    def hardware(self, values: dict) -> TwinSettings:
        """The twin settings of one point (plus per-build drawn values, if any)."""
        flat = {k: v for k, v in {**_flatten(self.settings), **values}.items()
                if not k.startswith(CONTROL)}
        return settings_from_dict(_nest(flat), base=preset(self.preset))

    def control(self, values: dict) -> dict:
        """The controller's settings of one point (``control.kp`` -> ``kp``; empty: the
        firmware's own)."""
        flat = {**_flatten(self.settings), **values}
        return {k[len(CONTROL):]: v for k, v in flat.items() if k.startswith(CONTROL)}

    def digest(self) -> str:
        """A fingerprint of everything that decides the table (for ``--resume``)."""
        text = json.dumps(self.source, sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def _flatten(d: dict, prefix: str = "") -> dict:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def _nest(flat: dict) -> dict:
    out: dict = {}
    for key, value in flat.items():
        parts = key.split(".")
        node = out
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ConfigError(f"setting '{key}' clashes with a value of '{p}'")
        node[parts[-1]] = value
    return out


def _names(data: dict, key: str, allowed, default) -> tuple[str, ...]:
    value = data.get(key, default)
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value or not all(isinstance(x, str) for x in value):
        raise ConfigError(f"{key} must be a non-empty list of names, got {value!r}")
    if key == "trials":
        value = [x.upper() for x in value]
    bad = [x for x in value if x not in allowed]
    if bad:
        raise ConfigError(f"unknown {key} {bad}; choose from {', '.join(allowed)}")
    if len(set(value)) != len(value):
        raise ConfigError(f"{key} lists a name twice: {value}")
    return tuple(value)


def _number(data: dict, key: str, default, *, integer=False, positive=True, minimum=None,
            maximum=None):
    value = data.get(key, default)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int if integer else (int, float)):
        kind = "an integer" if integer else "a number"
        raise ConfigError(f"{key} must be {kind}, got {value!r}")
    if not math.isfinite(value) or (positive and value <= 0) or (minimum is not None
                                                                 and value < minimum):
        bound = f">= {minimum}" if minimum is not None else "positive"
        raise ConfigError(f"{key} must be {bound}, got {value!r}")
    if maximum is not None and value > maximum:
        raise ConfigError(f"{key} must be <= {maximum}, got {value!r}")
    return value if integer else float(value)


def _distribution(key: str, value) -> Distribution:
    if not isinstance(value, dict) or len(value) != 1:
        raise ConfigError(f"draw.{key} must be one of {{ uniform = [low, high] }}, "
                          f"{{ normal = [mean, sigma] }}, {{ choice = [...] }}; got {value!r}")
    (kind, args), = value.items()
    if not isinstance(args, list) or not args:
        raise ConfigError(f"draw.{key}.{kind} must be a list, got {args!r}")
    numeric = all(isinstance(a, (int, float)) and not isinstance(a, bool) for a in args)
    if kind == "uniform" and numeric and len(args) == 2 and args[0] < args[1]:
        return Distribution(kind, (float(args[0]), float(args[1])))
    if kind == "normal" and numeric and len(args) == 2 and args[1] >= 0:
        return Distribution(kind, (float(args[0]), float(args[1])))
    if kind == "choice":
        return Distribution(kind, tuple(args))
    raise ConfigError(f"draw.{key}: {kind} = {args!r} is not a valid distribution "
                      f"(uniform = [low, high] with low < high, normal = [mean, sigma >= 0], "
                      f"choice = [values])")


def spec_from_dict(data: dict) -> SweepSpec:
    """Parse and check a spec given as a dict (as TOML gives it); every error is one line."""
    if not isinstance(data, dict):
        raise ConfigError("the spec must be a TOML table")
    unknown = sorted(set(data) - _KEYS)
    if unknown:
        raise ConfigError(f"unknown key(s) {unknown}; known keys: {', '.join(sorted(_KEYS))}")
    name = data.get("name", "sweep")
    if not isinstance(name, str) or not name.strip():
        raise ConfigError(f"name must be a non-empty string, got {name!r}")
    if "/" in name or "\\" in name or name.strip() in (".", ".."):
        raise ConfigError(f"name must be a plain folder name (the default --out is "
                          f"runs/sweep/NAME), got {name!r}")
    seed = _number(data, "seed", 0, integer=True, positive=False, minimum=0)
    builds = _number(data, "builds", 10, integer=True, maximum=_MAX_BUILDS)
    hw = data.get("preset", "thesis")
    if not isinstance(hw, str) or hw.lower() not in PRESETS:
        raise ConfigError(f"unknown preset {hw!r}; choose from {', '.join(PRESETS)}")
    trials = _names(data, "trials", tuple(TRIALS), ["YPRT"])
    modes = _names(data, "modes", MODES, ["external-closed"])
    firmwares = _names(data, "firmwares", _FIRMWARES, ["spmctl", CALIBRATED])
    duration = _number(data, "duration_s", None, maximum=_MAX_DURATION_S)
    cal_duration = _number(data, "calibration_duration_s", None, maximum=_MAX_DURATION_S)
    threshold = _number(data, "threshold_rad", 0.01)
    settings = data.get("settings", {})
    if not isinstance(settings, dict):
        raise ConfigError(f"[settings] must be a table, got {settings!r}")
    vary_raw = data.get("vary", {})
    if not isinstance(vary_raw, dict):
        raise ConfigError(f"[vary] must be a table, got {vary_raw!r}")
    vary = {}
    for key, levels in _flatten(vary_raw).items():
        if not isinstance(levels, list) or not levels:
            raise ConfigError(f"vary.{key} must be a non-empty list of values, got {levels!r}")
        if len(set(map(repr, levels))) != len(levels):
            raise ConfigError(f"vary.{key} lists a value twice: {levels}")
        vary[key] = tuple(levels)
    draw_raw = data.get("draw", {})
    if not isinstance(draw_raw, dict):
        raise ConfigError(f"[draw] must be a table, got {draw_raw!r}")
    draw = {}
    for key, value in draw_raw.items():
        if key in vary:
            raise ConfigError(f"{key} is both varied and drawn; choose one")
        draw[key] = _distribution(key, value)
    for key in [*vary, *draw]:
        if "." not in key:
            raise ConfigError(f"{key}: name a twin setting as section.field, e.g. "
                              f"mechanism.alpha1_deg")
    spec = SweepSpec(name=name.strip(), seed=seed, builds=builds, preset=hw.lower(),
                     trials=trials, modes=modes, firmwares=firmwares, duration_s=duration,
                     calibration_duration_s=cal_duration, threshold_rad=threshold,
                     settings=settings, vary=vary, draw=draw, source=data)
    _check_points(spec)
    return spec


def _check_points(spec: SweepSpec) -> None:
    """Build the settings of every point (with the extremes of every drawn value) so that a
    bad key or value fails before anything runs."""
    drawn = [[(k, v) for v in d.candidates()] for k, d in spec.draw.items()]
    for values in spec.points():
        for extra in itertools.product(*drawn) if drawn else [()]:
            try:
                spec.hardware({**values, **dict(extra)})
                control = spec.control({**values, **dict(extra)})
                for v in VARIANTS.values():
                    with_control(v, control)
            except ConfigError as exc:
                at = ", ".join(f"{k} = {v!r}" for k, v in {**values, **dict(extra)}.items())
                raise ConfigError(f"{exc}" + (f" (at {at})" if at else "")) from None


def load_spec(path: str | Path) -> SweepSpec:
    """Read and check ``SPEC.toml``; every problem is a ``ConfigError`` of one line naming the
    file."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
        if not data:
            raise ConfigError("the spec is empty (no key set); see docs/sweep.md")
        return spec_from_dict(data)
    except OSError as exc:
        raise ConfigError(f"cannot read spec {path}: {exc.strerror}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
