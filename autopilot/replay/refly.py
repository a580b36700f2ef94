"""`--refly`: the log's mission flown again in the simulator, as logged and with other gains.

A re-run (`--rerun --param`) feeds the logged inputs: open loop, it can only
say how the commands would have differed. `--refly` closes the loop: it turns
the log into a scenario (CONTRACT.md's format) and flies it twice with the
scenario runner (`python -m sitl.scenario`, the real simulator and autopilot in
lockstep; a process, since the autopilot's packages never import the
simulator's): once with the parameters the log started with, once with the
`--param` changes on top. Both runs share the scenario and its seed, so the
parameters are the only difference, and the two are compared side by side.

From the log:

- the mission: its last complete upload (item 0 is home), the waypoints in
  metres from home and the speeds its DO_CHANGE_SPEED items set;
- home: HOME_POSITION, else the mission's item 0; the heading at start: the
  vehicle's first ATTITUDE;
- the parameters: the start record's (our logs), else the defaults;
- the current: from the log's own drift. A boat's ground velocity is its speed
  through the water along its heading plus the current; across the heading only
  the current shows. Least squares over every moment the boat moves, on the
  component of the ground velocity (GLOBAL_POSITION_INT) across its heading
  (ATTITUDE), gives the current's two components once the boat has held more
  than one heading (a mission with a turn);
- the seed: the start record does not hold the simulator's, so SEED (both runs
  alike).

The metrics of each run: cross-track RMS and maximum (the runner's, from the
simulator's truth against each leg), the mission's time (AUTO to the last
waypoint), and an energy proxy, the integral of the cube of the jets' shaft
speed (brake power grows with RPM^3, DESIGN.md appendix A), in krpm^3 s.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.mission_items import DO_CHANGE_SPEED, GLOBAL_FRAMES, NAV_WAYPOINT
from autopilot.params import PARAMETERS
from autopilot.replay.feed import plan
from autopilot.replay.load import LoadedLog
from autopilot.replay.setup import setup
from drivers.errors import JetpilotError
from drivers.geo import LocalFrame

SEED = 1
# What --refly reads from a log besides what every use of it decodes (load.LOGGED_TYPES).
REFLY_TYPES = ("GLOBAL_POSITION_INT", "ATTITUDE")
MOVING_MPS = 0.3
MIN_HEADING_SPREAD_DEG = 20.0
RUN_TIMEOUT_S = 600.0
DEFAULT_AUTO_START_S = 5.0
_DEFAULTS = {spec.name: spec.default for spec in PARAMETERS}


class ReflyError(JetpilotError):
    """The log cannot be flown again (no mission, no home), or a run failed."""


@dataclass(frozen=True)
class Current:
    speed_mps: float
    towards_deg: float
    samples: int
    how: str


def estimate_current(log: LoadedLog) -> Current:
    """The current from the log's drift (see the module doc); zero when it cannot tell."""
    vehicle = log.origins.vehicle
    gpi = [m for _k, m in log.index.of("GLOBAL_POSITION_INT") if _mine(m, vehicle)]
    att = [m for _k, m in log.index.of("ATTITUDE") if _mine(m, vehicle)]
    if len(gpi) < 10 or len(att) < 10:
        return Current(0.0, 0.0, 0, "none: the log lacks GLOBAL_POSITION_INT or ATTITUDE")
    t_att = np.array([m.time_boot_ms for m in att], dtype=np.float64)
    yaw = np.unwrap(np.array([m.yaw for m in att], dtype=np.float64))
    t = np.array([m.time_boot_ms for m in gpi], dtype=np.float64)
    vn = np.array([m.vx for m in gpi], dtype=np.float64) / 100.0
    ve = np.array([m.vy for m in gpi], dtype=np.float64) / 100.0
    order = np.argsort(t_att, kind="stable")
    heading = np.interp(t, t_att[order], yaw[order])
    moving = np.hypot(vn, ve) > MOVING_MPS
    if moving.sum() < 10:
        return Current(0.0, 0.0, 0, "none: the boat never moved")
    h = heading[moving]
    spread = np.degrees(np.ptp(np.mod(h - h[0] + math.pi, 2 * math.pi)))
    if spread < MIN_HEADING_SPREAD_DEG:
        return Current(0.0, 0.0, int(moving.sum()), "none: one heading only, the current "
                       "along it cannot be told from the boat's own speed")  # fmt: skip
    # Across the heading: (-sin h, cos h) . v_ground = (-sin h, cos h) . c
    a = np.column_stack((-np.sin(h), np.cos(h)))
    b = a[:, 0] * vn[moving] + a[:, 1] * ve[moving]
    (cn, ce), *_ = np.linalg.lstsq(a, b, rcond=None)
    speed = float(math.hypot(cn, ce))
    towards = float(math.degrees(math.atan2(ce, cn)) % 360.0)
    return Current(
        round(speed, 3),
        round(towards, 1),
        int(moving.sum()),
        "least squares of the ground velocity across the heading",
    )


def _mine(msg: Any, vehicle: int | None) -> bool:
    return vehicle is None or msg.get_srcSystem() << 8 | msg.get_srcComponent() == vehicle


def scenario_from_log(log: LoadedLog) -> tuple[str, dict[str, Any]]:
    """The scenario TOML for the log, and what it was made of."""
    mission = log.vehicle.mission
    if mission is None or len(mission.items) < 2:
        raise ReflyError(f"{log.path}: no mission in the log to fly again")
    items = mission.items
    home = log.vehicle.home
    if home is None and items[0].frame in GLOBAL_FRAMES:
        home = (items[0].lat_deg, items[0].lon_deg)
    if home is None:
        raise ReflyError(f"{log.path}: no home (HOME_POSITION or mission item 0) to fly from")
    frame = LocalFrame(*home)
    waypoints: list[tuple[float, float, float | None]] = []
    speed: float | None = None
    skipped = 0
    for item in items[1:]:
        if item.command == DO_CHANGE_SPEED and item.param2 > 0:
            speed = item.param2
        elif item.command == NAV_WAYPOINT and item.frame in GLOBAL_FRAMES:
            north, east, _ = frame.to_ned(item.lat_deg, item.lon_deg)
            waypoints.append((north, east, speed))
            speed = None
        else:
            skipped += 1
    if not waypoints:
        raise ReflyError(f"{log.path}: the mission has no waypoint to fly")
    vehicle = log.origins.vehicle
    attitude = [m for _k, m in log.index.of("ATTITUDE") if _mine(m, vehicle)]
    heading = math.degrees(attitude[0].yaw) % 360.0 if attitude else 0.0
    current = estimate_current(log)
    feed = plan(log)
    how = setup(log, feed)
    params = {k: v for k, v in how.params.items() if _DEFAULTS.get(k) != v}
    auto_start = _auto_start_s(log)
    duration = round(max(60.0, 3.0 * log.timeline.duration_s), 1)
    lines = [
        f"# Made by python -m autopilot.replay --refly from {log.path.name}",
        f"seed = {SEED}",
        f"auto_start_s = {auto_start!r}",
        f"duration_s = {duration!r}",
        "",
        "[home]",
        f"lat_deg = {home[0]!r}",
        f"lon_deg = {home[1]!r}",
        f"heading_deg = {round(heading, 2)!r}",
        "",
        "[environment]",
        f"current_speed_mps = {current.speed_mps!r}",
        f"current_towards_deg = {current.towards_deg!r}",
        "",
    ]
    for north, east, wp_speed in waypoints:
        lines += ["[[mission]]", f"north_m = {round(north, 3)!r}", f"east_m = {round(east, 3)!r}"]
        if wp_speed is not None:
            lines.append(f"speed_mps = {round(wp_speed, 3)!r}")  # a float32 on the wire
        lines.append("")
    if params:
        lines.append("[params]")
        lines += [f"{name} = {value!r}" for name, value in sorted(params.items())]
    made = {
        "home": {"lat_deg": home[0], "lon_deg": home[1], "heading_deg": round(heading, 2)},
        "waypoints": len(waypoints),
        "mission_items_not_flown": skipped,
        "current": {
            "speed_mps": current.speed_mps,
            "towards_deg": current.towards_deg,
            "samples": current.samples,
            "how": current.how,
        },
        "params_from": how.source,
        "params_not_default": params,
        "auto_start_s": auto_start,
        "seed": SEED,
    }
    return "\n".join(lines) + "\n", made


def _auto_start_s(log: LoadedLog) -> float:
    """When the log's vehicle went into AUTO armed (on its timeline), if late enough."""
    t = log.timeline.t_s
    for change in log.vehicle.modes:
        if change.armed and change.custom_mode == 10:
            at = float(t[change.record])
            return round(at, 3) if at >= 1.0 else DEFAULT_AUTO_START_S
    return DEFAULT_AUTO_START_S


def refly_log(
    log: LoadedLog,
    changes: Sequence[tuple[str, float]],
    work_dir: str | Path | None,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    text, made = scenario_from_log(log)
    work = Path(work_dir) if work_dir is not None else Path(tempfile.mkdtemp(prefix="refly-"))
    try:
        work.mkdir(parents=True, exist_ok=True)
        scenario = work / "scenario.toml"
        scenario.write_text(text, encoding="utf-8")
    except OSError as exc:
        raise ReflyError(f"--refly-dir {work}: cannot be written ({exc.strerror or exc})") from None
    extra = [arg for name, value in changes for arg in ("--param", f"{name}={value!r}")]
    if progress is not None:
        progress(f"refly: flying {scenario} as logged and with {_changes_text(changes)}")
    runs = {"as_logged": [], "changed": extra}
    procs = {
        name: subprocess.Popen(
            [
                sys.executable,
                "-m",
                "sitl.scenario",
                str(scenario),
                "--json",
                "--work-dir",
                str(work / name),
                *args,
            ],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for name, args in runs.items()
    }
    results: dict[str, dict[str, Any]] = {}
    for name, proc in procs.items():
        try:
            out, err = proc.communicate(timeout=RUN_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            for other in procs.values():
                other.kill()
            raise ReflyError(f"refly: the {name} run took over {RUN_TIMEOUT_S:g} s") from None
        try:
            results[name] = json.loads(out)
        except json.JSONDecodeError:
            why = (err.strip().splitlines() or ["no output"])[-1]
            raise ReflyError(f"refly: the {name} run failed: {why}") from None
    summary: dict[str, Any] = {
        "scenario": str(scenario),
        "made_from_log": made,
        "changes": dict(changes),
        "as_logged": _metrics(results["as_logged"], made["auto_start_s"]),
        "changed": _metrics(results["changed"], made["auto_start_s"]),
    }
    plot = work / "refly.png"
    _plot(results, summary, text, plot)
    summary["plot"] = str(plot)
    return summary


def _changes_text(changes: Sequence[tuple[str, float]]) -> str:
    return ", ".join(f"{n}={v:g}" for n, v in changes) or "no changes (the same run twice)"


def _metrics(result: dict[str, Any], auto_start_s: float) -> dict[str, Any]:
    reached = result.get("reached_at_s") or {}
    done = result.get("mission_complete") and reached
    truth_csv = result.get("truth_csv")
    energy = _energy(Path(truth_csv), auto_start_s, result.get("sim_time_s")) if truth_csv else None
    return {
        "mission_complete": bool(result.get("mission_complete")),
        "waypoints_reached": result.get("waypoints_reached"),
        "waypoints_total": result.get("waypoints_total"),
        "cross_track_rms_m": result.get("cross_track_rms_m"),
        "cross_track_max_m": result.get("cross_track_max_m"),
        "mission_time_s": round(max(reached.values()) - auto_start_s, 2) if done else None,
        "energy_krpm3_s": energy,
        "tlog": result.get("tlog"),
        "failure": result.get("failure"),
    }


def _energy(truth_csv: Path, from_s: float, to_s: float | None) -> float | None:
    try:
        data = np.genfromtxt(truth_csv, delimiter=",", names=True)
    except (OSError, ValueError):
        return None
    names = data.dtype.names or ()
    if "rpm" not in names or "time_usec" not in names or not len(data):
        return None
    t = np.asarray(data["time_usec"], dtype=np.float64) / 1e6
    keep = (t >= from_s) & (t <= (to_s if to_s is not None else t[-1]))
    if keep.sum() < 2:
        return None
    power = (np.asarray(data["rpm"], dtype=np.float64)[keep] / 1000.0) ** 3
    return round(float(np.trapezoid(power, t[keep])), 1)


def _plot(
    results: dict[str, dict[str, Any]], summary: dict[str, Any], text: str, path: Path
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    waypoints = [(0.0, 0.0)]
    north: float | None = None
    for line in text.splitlines():
        key, _, value = line.partition(" = ")
        if key == "north_m":
            north = float(value)
        elif key == "east_m" and north is not None:
            waypoints.append((north, float(value)))
    fig, axes = plt.subplots(1, 2, figsize=(12, 6), sharex=True, sharey=True)
    for ax, name in zip(axes, ("as_logged", "changed"), strict=True):
        metrics = summary[name]
        truth = results[name].get("truth_csv")
        if truth and Path(truth).exists():
            data = np.genfromtxt(truth, delimiter=",", names=True)
            ax.plot(data["east_m"], data["north_m"], "-", lw=1.2, label="true track")
        ax.plot([e for _n, e in waypoints], [n for n, _e in waypoints], "k--o", label="mission")
        label = "as logged" if name == "as_logged" else _changes_text(
            [(k, v) for k, v in summary["changes"].items()])  # fmt: skip
        ax.set_title(
            f"{label}\ncross-track RMS {metrics['cross_track_rms_m']} m, "
            f"time {metrics['mission_time_s']} s, energy {metrics['energy_krpm3_s']}"
        )
        ax.set_xlabel("east [m]")
        ax.set_aspect("equal")
        ax.grid(True)
    axes[0].set_ylabel("north [m]")
    axes[0].legend(loc="best")
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=90)
    except OSError as exc:
        raise ReflyError(f"{path}: cannot be written ({exc.strerror or exc})") from None
    finally:
        plt.close(fig)


def print_refly(summary: dict[str, Any]) -> None:
    made = summary["made_from_log"]
    current = made["current"]
    print(
        f"refly: {made['waypoints']} waypoints from {made['home']['lat_deg']:.6f}, "
        f"{made['home']['lon_deg']:.6f}; current {current['speed_mps']} m/s towards "
        f"{current['towards_deg']} deg ({current['how']}); parameters from {made['params_from']}"
    )
    print(f"  {'':22} {'as logged':>12} {'changed':>12}")
    for key, label in (
        ("cross_track_rms_m", "cross-track RMS (m)"),
        ("cross_track_max_m", "cross-track max (m)"),
        ("mission_time_s", "mission time (s)"),
        ("energy_krpm3_s", "energy (krpm^3 s)"),
        ("waypoints_reached", "waypoints reached"),
    ):
        a, b = summary["as_logged"][key], summary["changed"][key]
        print(f"  {label:22} {a!s:>12} {b!s:>12}")
    print(f"  changes: {_changes_text(list(summary['changes'].items()))}; plot {summary['plot']}")
