"""A sweep file: base scenarios, what varies over them, how many seeds, the metric to rank by.

```toml
scenarios = ["configs/scenarios/square.toml"]   # relative to the sweep file or the repository
seeds = 2                   # each job also runs with seed + 1, + 2, ... (or a list: [7, 11])
metric = "cross_track_rms_m"    # a key of the scenario JSON; lower is better
higher_is_better = false    # optional: true for a metric to maximise
report_metrics = ["energy_wh"]  # optional: more numbers the report sums up per set
timeout_s = 300.0           # optional: a job's wall-clock budget (default 300)
harness = "inprocess"       # optional: "inprocess" (default) or "processes"
boat = "configs/boats/light.toml"   # optional: the boat every scenario flies (relative to
                            # the sweep file, the repository or configs/)
[[sets]]                    # optional: parameter sets as given, not combined (the defaults)
HDG_KP = 3.0
[[sets]]                    # (a tuned set: the same names in every set)
HDG_KP = 1.2
[grid]                      # every combination, with each set
HDG_KP = [2.0, 3.0]
[random]                    # sampled on top of the grid: every grid point meets every sample
samples = 8
method = "latin_hypercube"  # or "random" (the default): uniform and independent
seed = 0                    # the sampler's own seed
current_speed_mps = { min = 0.0, max = 0.4 }
current_towards_deg = { min = 0.0, max = 360.0 }
```

What may vary is listed in harness/knobs.py. Every name is checked here, once,
with one line for what is wrong (`ConfigError`): an unknown key or name, a value
out of its range, a range whose ends are the wrong way round, a name both in the
grid and sampled, a set that names other names than the first, a boat config
that is missing or does not load. The jobs are then the product scenarios x sets
x grid x samples x seeds, each named by a hash of what it runs (harness/jobs.py).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from scipy.stats import qmc

from drivers.defaults import default_config
from drivers.tomlconfig import ConfigError, read_toml
from harness.knobs import Knob, knob, known_names
from harness.run import HARNESSES
from sitl.cli import load_scenario
from sitl.config import load_boat_config
from sitl.scenario_plan import load_plan

ROOT = Path(__file__).resolve().parents[1]
TOP_LEVEL_KEYS = {
    "scenarios", "seeds", "metric", "higher_is_better", "timeout_s", "harness", "grid",
    "random", "description", "boat", "sets", "report_metrics",
}  # fmt: skip
RANDOM_SETTINGS = {"samples", "method", "seed"}
METHODS = ("random", "latin_hypercube")
DEFAULT_TIMEOUT_S = 300.0
MAX_JOBS = 1_000_000
# Numeric keys of the scenario JSON a sweep can rank by (the JSON has more: texts, lists).
RANKABLE = (
    "cross_track_rms_m", "cross_track_max_m", "estimator_position_rms_m",
    "estimator_heading_rms_deg", "estimator_position_max_m", "gps_position_rms_m",
    "energy_wh", "waypoints_reached", "sim_time_s", "loiter_max_distance_m",
    "loiter_rms_distance_m", "cross_track_est_rms_m", "cross_track_est_max_m",
    "loiter_charge_mah", "loiter_bucket_reversals_per_min", "armable_at_s",
    "heading_overshoot_pct", "heading_settle_s",  # the row's, from the JSON's heading_steps
)  # fmt: skip


@dataclass(frozen=True)
class Sweep:
    path: Path
    scenarios: tuple[tuple[str, Path], ...]  # (as the file names it, where it is)
    seeds: tuple[int, ...] | int  # explicit seeds, or how many from each scenario's own
    metric: str
    higher_is_better: bool = False
    timeout_s: float = DEFAULT_TIMEOUT_S
    harness: str = "inprocess"
    grid: dict[str, tuple[float | int, ...]] = field(default_factory=dict)
    random: dict[str, tuple[float, float]] = field(default_factory=dict)
    samples: int = 0
    method: str = "random"
    sample_seed: int = 0
    knobs: dict[str, Knob] = field(default_factory=dict)
    description: str = ""
    boat: Path | None = None  # the boat every scenario flies, instead of its own
    sets: tuple[dict[str, float | int], ...] = ()  # parameter sets as given
    report_metrics: tuple[str, ...] = ()  # summed up per set beside the metric, not ranked


    @property
    def parameters(self) -> list[str]:
        """The swept autopilot parameters: what tells one parameter set from another."""
        return [name for name in self.knobs if self.knobs[name].is_parameter]

    @property
    def conditions(self) -> list[str]:
        """The swept environment and boat keys: the conditions a set is judged over."""
        return [name for name in self.knobs if not self.knobs[name].is_parameter]

    def grid_points(self) -> list[dict[str, float | int]]:
        """Every set (or none) with every combination of the grid's values."""
        names = list(self.grid)
        combos = [dict(zip(names, combo, strict=True))
                  for combo in itertools.product(*(self.grid[n] for n in names))]  # fmt: skip
        return [{**given, **combo} for given in self.sets or ({},) for combo in combos]

    def sample_points(self) -> list[dict[str, float | int]]:
        """The random samples, drawn once: the same sea states for every grid point."""
        if not self.samples or not self.random:
            return [{}]
        names = list(self.random)
        rng = np.random.default_rng(self.sample_seed)
        if self.method == "latin_hypercube":
            unit = qmc.LatinHypercube(d=len(names), rng=rng).random(self.samples)
        else:
            unit = rng.random((self.samples, len(names)))
        lo = np.array([self.random[n][0] for n in names])
        hi = np.array([self.random[n][1] for n in names])
        points = lo + unit * (hi - lo)
        return [{n: self.knobs[n].value(float(v)) for n, v in zip(names, row, strict=True)}
                for row in points]  # fmt: skip


def load_sweep(path: str | Path) -> Sweep:
    """Read and check a sweep file; ConfigError (one line) for anything wrong in it."""
    path = Path(path)
    data = read_toml(path)

    def fail(message: str) -> ConfigError:
        return ConfigError(f"{path}: {message}")

    unknown = sorted(set(data) - TOP_LEVEL_KEYS)
    if unknown:
        raise fail(f"{unknown[0]}: unknown key")
    scenarios = _scenarios(data.get("scenarios"), path, fail)
    seeds = _seeds(data.get("seeds", 1), fail)
    metric = data.get("metric")
    if not isinstance(metric, str):
        raise fail(f"metric: must be a key of the scenario JSON, e.g. {RANKABLE[0]!r}")
    if metric not in RANKABLE:
        raise fail(f"metric: {metric!r} is not a number of the scenario JSON "
                   f"(one of {', '.join(RANKABLE)})")  # fmt: skip
    higher = data.get("higher_is_better", False)
    if not isinstance(higher, bool):
        raise fail(f"higher_is_better: must be true or false, got {higher!r}")
    timeout = data.get("timeout_s", DEFAULT_TIMEOUT_S)
    if not _number(timeout) or timeout <= 0:
        raise fail(f"timeout_s: must be a positive number of seconds, got {timeout!r}")
    harness = data.get("harness", "inprocess")
    if harness not in HARNESSES:
        raise fail(f"harness: must be one of {', '.join(HARNESSES)}, got {harness!r}")
    description = data.get("description", "")
    if not isinstance(description, str):
        raise fail("description: must be a string")
    report_metrics = data.get("report_metrics", [])
    if not isinstance(report_metrics, list) or not all(m in RANKABLE for m in report_metrics):
        raise fail(f"report_metrics: must be a list of the scenario JSON's numbers (of "
                   f"{', '.join(RANKABLE)}), got {report_metrics!r}")  # fmt: skip
    boat = _boat(data.get("boat"), path, fail)
    knobs: dict[str, Knob] = {}
    sets = _sets(data.get("sets", []), knobs, fail)
    grid = _grid(data.get("grid", {}), knobs, fail)
    random, samples, method, sample_seed = _random(data.get("random", {}), knobs, grid, fail)
    sweep = Sweep(path, scenarios, seeds, metric, higher, float(timeout), harness, grid, random,
                  samples, method, sample_seed, knobs, description, boat, sets,
                  tuple(dict.fromkeys(m for m in report_metrics if m != metric)))  # fmt: skip
    count = len(scenarios) * len(sweep.grid_points()) * max(1, samples if random else 1)
    count *= seeds if isinstance(seeds, int) else len(seeds)
    if count > MAX_JOBS:
        raise fail(f"{count} jobs: more than {MAX_JOBS}; split the sweep")
    return sweep


def _find(name: str, path: Path) -> Path | None:
    """A file the sweep names: relative to the sweep file, the repository or configs/."""
    if Path(name).is_absolute():
        return Path(name) if Path(name).is_file() else None
    candidates = [path.parent / name, ROOT / name]
    # An installed copy's configs/ is drivers/configs/ (a shipped sweep's scenarios).
    shipped = default_config(name.removeprefix("configs/"))
    if shipped is not None:
        candidates.append(shipped)
    return next((c for c in candidates if c.is_file()), None)


def _boat(value: Any, path: Path, fail: Any) -> Path | None:
    if value is None:
        return None
    if not isinstance(value, str) or not value:
        raise fail(f"boat: must be a boat config file, e.g. \"configs/boats/light.toml\", "
                   f"got {value!r}")  # fmt: skip
    found = _find(value, path)
    if found is None:
        raise fail(f"boat: {value}: no such file (relative to the sweep file, the "
                   "repository or configs/)")  # fmt: skip
    try:
        load_boat_config(found)
    except ConfigError as exc:
        raise fail(f"boat: {exc}") from None
    return found.resolve()


def _sets(value: Any, knobs: dict[str, Knob], fail: Any) -> tuple[dict[str, float | int], ...]:
    """[[sets]]: parameter sets as given, each naming the same parameters."""
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise fail("sets: must be tables of NAME = value ([[sets]])")
    out: list[dict[str, float | int]] = []
    for index, given in enumerate(value):
        if not given:
            raise fail(f"sets[{index}]: names no parameter")
        if out and set(given) != set(out[0]):
            raise fail(f"sets[{index}]: names {', '.join(sorted(given))}, not the first "
                       f"set's {', '.join(sorted(out[0]))}")  # fmt: skip
        values = {}
        for name, v in given.items():
            k = _knob(name, f"sets[{index}]", fail)
            if not k.is_parameter:
                raise fail(f"sets[{index}].{name}: only autopilot parameters form a set")
            reason = k.check(v)
            if reason is not None:
                raise fail(f"sets[{index}].{name}: {reason}")
            knobs[name] = k
            values[name] = k.value(v)
        if values in out:
            raise fail(f"sets[{index}]: the same set as sets[{out.index(values)}]")
        out.append(values)
    return tuple(out)


def _scenarios(value: Any, path: Path, fail: Any) -> tuple[tuple[str, Path], ...]:
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        raise fail("scenarios: must be a list of scenario files, e.g. "
                   "[\"configs/scenarios/square.toml\"]")  # fmt: skip
    out = []
    for name in value:
        found = _find(name, path)
        if found is None:
            raise fail(f"scenarios: {name}: no such file (relative to the sweep file or "
                       "the repository)")  # fmt: skip
        try:
            load_scenario(found)
            load_plan(found)
        except ConfigError as exc:
            raise fail(f"scenarios: {exc}") from None
        out.append((name, found.resolve()))
    if len({p for _, p in out}) != len(out):
        raise fail("scenarios: a scenario is named twice")
    return tuple(out)


def _seeds(value: Any, fail: Any) -> tuple[int, ...] | int:
    if isinstance(value, list):
        if not value or not all(_whole(v) and v >= 0 for v in value):
            raise fail(f"seeds: a list of seeds must hold integers >= 0, got {value!r}")
        if len(set(value)) != len(value):
            raise fail("seeds: a seed is listed twice")
        return tuple(int(v) for v in value)
    if not _whole(value) or not 1 <= value <= 100_000:
        raise fail(f"seeds: must be a count 1..100000 or a list of seeds, got {value!r}")
    return int(value)


def _grid(table: Any, knobs: dict[str, Knob], fail: Any) -> dict[str, tuple[float | int, ...]]:
    if not isinstance(table, dict):
        raise fail("grid: must be a table of NAME = [values]")
    grid = {}
    for name, values in _flatten(table, lambda v: isinstance(v, dict)):
        k = _knob(name, "grid", fail)
        if name in knobs:
            raise fail(f"grid.{name}: already in [[sets]]; sweep a name one way")
        if not isinstance(values, list) or not values:
            raise fail(f"grid.{name}: must be a non-empty list of values, got {values!r}")
        for v in values:
            reason = k.check(v)
            if reason is not None:
                raise fail(f"grid.{name}: {reason}")
        if len(set(values)) != len(values):
            raise fail(f"grid.{name}: a value is listed twice")
        knobs[name] = k
        grid[name] = tuple(k.value(v) for v in values)
    return grid


def _random(
    table: Any, knobs: dict[str, Knob], grid: dict[str, Any], fail: Any
) -> tuple[dict[str, tuple[float, float]], int, str, int]:
    if not isinstance(table, dict):
        raise fail("random: must be a table of NAME = { min = .., max = .. }")
    samples = table.get("samples", 0)
    if not _whole(samples) or not 0 <= samples <= 100_000:
        raise fail(f"random.samples: must be a count 0..100000, got {samples!r}")
    method = table.get("method", "random")
    if method not in METHODS:
        raise fail(f"random.method: must be one of {', '.join(METHODS)}, got {method!r}")
    seed = table.get("seed", 0)
    if not _whole(seed) or seed < 0:
        raise fail(f"random.seed: must be an integer >= 0, got {seed!r}")
    ranges = {}
    for name, spec in _flatten(table, _range_section):
        if name in RANDOM_SETTINGS:
            continue
        k = _knob(name, "random", fail)
        if name in knobs:
            where = "[grid]" if name in grid else "[[sets]]"
            raise fail(f"random.{name}: already in {where}; sweep a name one way")
        if not isinstance(spec, dict) or set(spec) != {"min", "max"}:
            raise fail(f"random.{name}: must be {{ min = .., max = .. }}, got {spec!r}")
        lo, hi = spec["min"], spec["max"]
        for end, v in (("min", lo), ("max", hi)):
            reason = k.check(v)
            if reason is not None:
                raise fail(f"random.{name}.{end}: {reason}")
        if lo > hi:
            raise fail(f"random.{name}: min {lo} is above max {hi}")
        knobs[name] = k
        ranges[name] = (float(lo), float(hi))
    if ranges and not samples:
        raise fail("random.samples: ranges are given but no samples (samples = 0)")
    return ranges, int(samples), str(method), int(seed)


def _range_section(value: Any) -> bool:
    """In [random], a table that is not a { min, max } range is a section of the boat's."""
    return isinstance(value, dict) and not {"min", "max"} & set(value)


def _flatten(table: dict[str, Any], is_section: Any) -> list[tuple[str, Any]]:
    """`gps.noise_m = ...` (or a `[grid.gps]` table) is TOML's nested table: section.key."""
    out = []
    for name, value in table.items():
        if is_section(value):
            out += [(f"{name}.{key}", inner) for key, inner in value.items()]
        else:
            out.append((name, value))
    return out


def _knob(name: str, table: str, fail: Any) -> Knob:
    k = knob(name)
    if k is None:
        raise fail(f"{table}.{name}: unknown name: not {known_names()}")
    return k


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _whole(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)
