"""Validation of the simulated boat against the paper and against seamanship.

`python -m sitl.validate [--config FILE] [--plot DIR] [--json]` runs each check on
the hull and jets in calm water, prints one line per check (PASS/FAIL, the figure,
the expected range) or one JSON object, optionally writes PNGs, and exits 1 if a
check fails. The checks:

- thrust_vs_rpm, power_vs_rpm: the hull held still as on the paper's testbed
  (Fig. A1), throttle swept; log-log slope of static thrust (~2) and of brake power
  P = (T_M - T_f) omega, eq. A10 (~3), as Figs. A2/A3; and eq. A8 holds.
- speed_vs_throttle: steady speed rises with throttle; top speed 2.5-3 m/s at ~15,000 rpm.
- turning_circle: full throttle, full starboard nozzle: turns to starboard, diameter
  a few boat lengths.
- zigzag_20_20: the 20/20 zig-zag manoeuvre completes with bounded overshoot.
- no_thrust_no_turn: zero throttle with the nozzle hard over gives no yaw rate.
- bucket_reverses: bucket down drives astern and turns the other way for the same nozzle.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from drivers.samples import ActuatorCommand
from drivers.tomlconfig import ConfigError
from sitl.config import BoatConfig, load_boat_config
from sitl.hull import BoatModel, BoatState, initial_state
from sitl.waterjet import JetConstants, friction_nm


@dataclass(frozen=True)
class Check:
    name: str
    passed: bool
    figure: str
    expected: str
    data: dict[str, Any]


def simulate(
    model: BoatModel,
    command: ActuatorCommand | Callable[[BoatState], ActuatorCommand],
    seconds: float,
    state: BoatState | None = None,
    hold_still: bool = False,
    step_usec: int | None = None,
) -> list[BoatState]:
    """States after each step (default: the configured physics step); `hold_still` clamps
    the hull as the paper's load cell does."""
    s = state if state is not None else initial_state()
    step_usec = model.step_usec if step_usec is None else step_usec
    out = []
    for _ in range(round(seconds * 1e6 / step_usec)):
        cmd = command(s) if callable(command) else command
        s = model.step(s, cmd, step_usec)
        if hold_still:
            s = replace(s, north_m=0.0, east_m=0.0, yaw_rad=0.0, u_mps=0.0, v_mps=0.0, r_radps=0.0)
        out.append(s)
    return out


def loglog_slope(xs: list[float], ys: list[float]) -> float:
    lx = [math.log(x) for x in xs]
    ly = [math.log(y) for y in ys]
    mx, my = sum(lx) / len(lx), sum(ly) / len(ly)
    return sum((a - mx) * (b - my) for a, b in zip(lx, ly, strict=True)) / sum(
        (a - mx) ** 2 for a in lx
    )


def thrust_and_power(config: BoatConfig) -> dict[str, list[float]]:
    """Steady rpm, static thrust and brake power (eq. A10) over a throttle sweep."""
    model = BoatModel(config)
    jc: JetConstants = model.jets
    rows: dict[str, list[float]] = {"throttle": [], "rpm": [], "thrust_n": [], "power_w": [],
                                    "thrust_eq_a8_n": []}
    area = 1.0 / jc.inv_area
    for k in range(2, 11):
        throttle = k / 10.0
        s = simulate(model, ActuatorCommand(0, throttle, 0.0, 0.0), 1.0, hold_still=True)[-1]
        w = s.motor_radps
        shaft_power = jc.count * (jc.torque_k * s.motor_current_a - friction_nm(jc, w)) * w
        hydraulic = shaft_power * config.waterjet.pump_efficiency
        rows["throttle"].append(throttle)
        rows["rpm"].append(s.rpm)
        rows["thrust_n"].append(s.thrust_n)
        rows["power_w"].append(shaft_power)
        # Eq. A8 per jet, summed: Psi = (4 rho A7 P^2)^(1/3) with P the hydraulic power.
        per_jet = hydraulic / jc.count
        rows["thrust_eq_a8_n"].append(jc.count * (4.0 * jc.rho * area * per_jet**2) ** (1 / 3))
    return rows


def check_curves(config: BoatConfig) -> list[Check]:
    rows = thrust_and_power(config)
    thrust_exp = loglog_slope(rows["rpm"], rows["thrust_n"])
    power_exp = loglog_slope(rows["rpm"], rows["power_w"])
    a8_err = max(abs(a - b) / b for a, b in zip(rows["thrust_eq_a8_n"], rows["thrust_n"],
                                                 strict=True))
    top = rows["rpm"][-1]
    return [
        Check("thrust_vs_rpm", 1.9 <= thrust_exp <= 2.1 and a8_err < 0.01,
              f"exponent {thrust_exp:.3f}, eq. A8 error {a8_err:.2e}, "
              f"{rows['thrust_n'][-1]:.2f} N at {top:.0f} rpm",
              "exponent 1.9-2.1, eq. A8 within 1 %", rows),
        Check("power_vs_rpm", 2.85 <= power_exp <= 3.15 and 13000 <= top <= 17000,
              f"exponent {power_exp:.3f}, {rows['power_w'][-1]:.1f} W at {top:.0f} rpm",
              "exponent 2.85-3.15, 13,000-17,000 rpm at full throttle", rows),
    ]


def check_speed(config: BoatConfig) -> Check:
    model = BoatModel(config)
    throttles = [0.2, 0.4, 0.6, 0.8, 1.0]
    speeds, rpms = [], []
    for throttle in throttles:
        s = simulate(model, ActuatorCommand(0, throttle, 0.0, 0.0), 40.0)[-1]
        speeds.append(s.u_mps)
        rpms.append(s.rpm)
    rising = all(b > a for a, b in itertools.pairwise(speeds))
    static = thrust_and_power(config)["thrust_n"][-1]
    moving = simulate(model, ActuatorCommand(0, 1.0, 0.0, 0.0), 40.0)[-1].thrust_n
    ok = rising and 2.5 <= speeds[-1] <= 3.0 and moving < static
    return Check("speed_vs_throttle", ok,
                 f"top speed {speeds[-1]:.2f} m/s at {rpms[-1]:.0f} rpm, thrust {moving:.2f} N "
                 f"moving vs {static:.2f} N static",
                 "rising, 2.5-3.0 m/s at full throttle, thrust falls with speed",
                 {"throttle": throttles, "speed_mps": speeds, "rpm": rpms})


def check_turn(config: BoatConfig) -> Check:
    model = BoatModel(config)
    states = simulate(model, ActuatorCommand(0, 1.0, 1.0, 0.0), 60.0)
    last = [s for s in states if s.time_usec >= 30_000_000]
    north = [s.north_m for s in last]
    east = [s.east_m for s in last]
    diameter = 0.5 * ((max(north) - min(north)) + (max(east) - min(east)))
    r = last[-1].r_radps
    lengths = diameter / config.hull.length_m
    return Check("turning_circle", r > 0.0 and 2.0 <= lengths <= 8.0,
                 f"yaw rate {r:+.3f} rad/s, diameter {diameter:.2f} m = {lengths:.1f} boat lengths",
                 "starboard (r > 0), 2-8 boat lengths",
                 {"north_m": [s.north_m for s in states], "east_m": [s.east_m for s in states],
                  "diameter_m": diameter, "yaw_rate_radps": r})


def check_zigzag(config: BoatConfig, throttle: float = 1.0) -> Check:
    """20/20 zig-zag: nozzle hard over until the heading is 20 deg off, then reverse."""
    model = BoatModel(config)
    limit = math.radians(20.0)
    side = [1.0]
    switches: list[float] = []

    def helm(s: BoatState) -> ActuatorCommand:
        if s.time_usec < 10_000_000:
            return ActuatorCommand(s.time_usec, throttle, 0.0, 0.0)
        if (side[0] > 0 and s.yaw_rad >= limit) or (side[0] < 0 and s.yaw_rad <= -limit):
            side[0] = -side[0]
            switches.append(s.time_usec * 1e-6)
        return ActuatorCommand(s.time_usec, throttle, side[0], 0.0)

    states = simulate(model, helm, 40.0)
    after = [s for s in states if s.time_usec >= 10_000_000]
    overshoot = math.degrees(max(abs(s.yaw_rad) for s in after)) - 20.0
    ok = len(switches) >= 4 and 0.0 < overshoot < 25.0
    return Check("zigzag_20_20", ok,
                 f"{len(switches)} rudder reversals, overshoot {overshoot:.1f} deg",
                 ">= 4 reversals in 30 s, overshoot 0-25 deg",
                 {"time_s": [s.time_usec * 1e-6 for s in states],
                  "yaw_deg": [math.degrees(s.yaw_rad) for s in states],
                  "nozzle_deg": [math.degrees(s.nozzle_rad) for s in states]})


def check_no_thrust(config: BoatConfig) -> Check:
    model = BoatModel(config)
    coasting = replace(initial_state(), u_mps=2.0)
    states = simulate(model, ActuatorCommand(0, 0.0, 1.0, 0.0), 10.0)
    states += simulate(model, ActuatorCommand(0, 0.0, 1.0, 0.0), 10.0, state=coasting)
    worst = max(abs(s.r_radps) for s in states)
    return Check("no_thrust_no_turn", worst < 1e-12, f"max |yaw rate| {worst:.1e} rad/s",
                 "< 1e-12 rad/s with zero throttle and full nozzle, at rest and coasting",
                 {"max_yaw_rate_radps": worst})


def check_bucket(config: BoatConfig) -> Check:
    model = BoatModel(config)
    ahead = simulate(model, ActuatorCommand(0, 1.0, 0.5, 0.0), 10.0)[-1]
    astern = simulate(model, ActuatorCommand(0, 1.0, 0.5, 1.0), 10.0)[-1]
    forward_force = ahead.thrust_n
    ok = ahead.u_mps > 0.0 > astern.u_mps and ahead.r_radps > 0.0 > astern.r_radps
    return Check("bucket_reverses", ok and forward_force > 0.0,
                 f"bucket up u {ahead.u_mps:+.2f} m/s r {ahead.r_radps:+.3f} rad/s; "
                 f"down u {astern.u_mps:+.2f} m/s r {astern.r_radps:+.3f} rad/s",
                 "up: u > 0, r > 0; down: u < 0, r < 0 (same nozzle +0.5)",
                 {"ahead_u": ahead.u_mps, "astern_u": astern.u_mps,
                  "ahead_r": ahead.r_radps, "astern_r": astern.r_radps})


def run_checks(config: BoatConfig) -> list[Check]:
    return [*check_curves(config), check_speed(config), check_turn(config), check_zigzag(config),
            check_no_thrust(config), check_bucket(config)]


def write_plots(checks: list[Check], directory: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    directory.mkdir(parents=True, exist_ok=True)
    by_name = {c.name: c for c in checks}
    written = []
    curves = by_name["thrust_vs_rpm"].data
    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 4))
    ax1.plot(curves["rpm"], [t / 9.80665 for t in curves["thrust_n"]], "o-", label="simulated")
    ax1.plot(curves["rpm"], [t / 9.80665 for t in curves["thrust_eq_a8_n"]], "x--", label="eq. A8")
    ax1.set(xlabel="shaft speed [rpm]", ylabel="static thrust [kgf]", title="Thrust (cf. Fig. A2a)")
    ax1.legend()
    ax2.plot(curves["rpm"], curves["power_w"], "o-")
    ax2.set(xlabel="shaft speed [rpm]", ylabel="brake power [W]", title="Brake power (Fig. A2b)")
    written.append(_save(fig, directory / "thrust_power.png"))
    speed = by_name["speed_vs_throttle"].data
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.plot(speed["throttle"], speed["speed_mps"], "o-")
    ax.set(xlabel="throttle", ylabel="steady speed [m/s]", title="Speed vs throttle")
    written.append(_save(fig, directory / "speed_throttle.png"))
    turn = by_name["turning_circle"].data
    fig, ax = plt.subplots(figsize=(5, 5))
    ax.plot(turn["east_m"], turn["north_m"])
    ax.set(xlabel="east [m]", ylabel="north [m]", aspect="equal",
           title=f"Turning circle, D = {turn['diameter_m']:.2f} m")
    written.append(_save(fig, directory / "turning_circle.png"))
    zz = by_name["zigzag_20_20"].data
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(zz["time_s"], zz["yaw_deg"], label="heading")
    ax.plot(zz["time_s"], zz["nozzle_deg"], label="nozzle")
    ax.set(xlabel="time [s]", ylabel="deg", title="20/20 zig-zag")
    ax.legend()
    written.append(_save(fig, directory / "zigzag.png"))
    return written


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sitl.validate", description=__doc__.split(
        "\n")[0])
    parser.add_argument("--config", help="boat TOML (default: configs/boat.toml)")
    parser.add_argument("--plot", metavar="DIR", help="write PNG plots into DIR")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    args = parser.parse_args(argv)
    try:
        config = load_boat_config(args.config)
    except ConfigError as exc:
        print(f"sitl.validate: {exc}", file=sys.stderr)
        return 2
    checks = run_checks(config)
    plots: list[Path] = []
    if args.plot:
        try:
            plots = write_plots(checks, Path(args.plot))
        except OSError as exc:
            print(f"sitl.validate: cannot write plots to {args.plot}: {exc}", file=sys.stderr)
            return 2
    if args.json:
        print(json.dumps({"passed": all(c.passed for c in checks),
                          # bool(): under NUMBA_DISABLE_JIT the physics hands back numpy
                          # floats, and their comparisons numpy bools.
                          "checks": {c.name: {"passed": bool(c.passed), "figure": c.figure,
                                              "expected": c.expected} for c in checks},
                          "plots": [str(p) for p in plots]}))
    else:
        for c in checks:
            print(f"{'PASS' if c.passed else 'FAIL'} {c.name}: {c.figure} (expected {c.expected})")
        for p in plots:
            print(f"wrote {p}")
    return 0 if all(c.passed for c in checks) else 1


if __name__ == "__main__":
    sys.exit(main())
