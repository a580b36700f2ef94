"""Where the simulated hull can hold still under thrust: static station-keeping equilibria.

    .venv/bin/python -m sitl.station_physics [--config FILE] [--wind MPS] [--current MPS]

A jet boat holding a point has two controls, the thrust and the nozzle, for three
balances: surge, sway and yaw. The jet sits `x_m` behind the centre of gravity, so
its side force and its yaw moment are tied (N = x_m Y): a heading can be held still
over ground only where the side force of the air and the water on the still hull
acts through the jet, N_env = x_m Y_env. At such a heading the jet must give
-(X_env, Y_env), which it can only within its nozzle's deflection: ahead with the
bucket up, astern with it down, |atan(Y / X)| <= the nozzle's largest angle.

For each direction of the current against the wind this prints every such heading,
the thrust it needs and the nozzle angle that takes. Where no heading needs less than
the nozzle has, no controller holds the boat still: it can only circle, or drift and
come back. Waves are left out: their forces average to zero, though through the
quadratic drag they change the mean a little.

`--moving` asks the same of a boat under way: for a steady ground velocity (every 15
degrees, at 0.1 to 0.4 m/s) is there a heading where the jet balances the air and the
water within its nozzle? Each line lists the directions over ground that can be held
(F ahead, A astern, with the heading). With the current at right angles to the wind
the boat can creep against the push under control, but no slow drift (0.1-0.2 m/s)
between the wind's way and the current's way can be held: with the push behind it
the jet has too little thrust to hold a heading. A hold near the point must then pass
through uncontrolled phases (or use the bucket) however it is steered.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import dataclass

import numpy as np

from sitl.config import BoatConfig, EnvironmentConfig, load_boat_config
from sitl.environment import Environment
from sitl.hull import BoatModel, stage_derivative, wind_forces

HEADING_STEP_DEG = 0.1
DRIFT_STEP_DEG = 15.0  # `--moving`: the directions over ground tried
DRIFT_SPEEDS_MPS = (0.1, 0.2, 0.3, 0.4)
MOVING_HEADING_STEP_DEG = 0.5  # coarser: 24 directions x 4 speeds of headings to try


@dataclass(frozen=True)
class Equilibrium:
    heading_deg: float  # the bow's heading from north
    thrust_n: float  # the jet's force, ahead or astern
    astern: bool  # the jet pushes towards the stern (bucket down)
    nozzle_deg: float  # the deflection that force needs
    feasible: bool  # within the nozzle's largest angle


def still_hull_forces(
    model: BoatModel,
    environment: Environment,
    yaw_rad: float,
    ground_velocity: tuple[float, float] = (0.0, 0.0),
) -> tuple[float, float, float]:
    """(X, Y, N) in body axes of the air and the water on the hull held still over ground,
    or moving steadily at `ground_velocity` (north, east) without turning."""
    c = model.constants
    cos_y, sin_y = math.cos(yaw_rad), math.sin(yaw_rad)
    vn, ve = ground_velocity
    u, v = cos_y * vn + sin_y * ve, -sin_y * vn + cos_y * ve
    fx, fy, n = wind_forces(environment.wind, cos_y, sin_y, u, v)
    cn, ce = environment.current_steady_ned
    # The derivatives with the motor stopped (no thrust) are the external forces over
    # the masses: index 15..17 of the constants are 1/m_u, 1/m_v, 1/I_z.
    _, _, u_dot, v_dot, r_dot, _ = stage_derivative(
        c, yaw_rad, u, v, 0.0, 0.0, 0.0, 0.0, 0.0, cn, ce, 0.0,
        fx * c[15], fy * c[16], n * c[17],
    )  # fmt: skip
    return u_dot * model.mu, v_dot * model.mv, r_dot / model.inv_mr


def equilibria(
    config: BoatConfig,
    environment: EnvironmentConfig,
    ground_velocity: tuple[float, float] = (0.0, 0.0),
    heading_step_deg: float = HEADING_STEP_DEG,
) -> list[Equilibrium]:
    """Every heading where the hull's side force acts through the jet, held still or
    moving steadily at `ground_velocity` (north, east in m/s)."""
    model = BoatModel(config)
    env = Environment(
        environment, config.wind_model, config.wave_model, 0.01, np.random.default_rng(0)
    )
    x_jet = config.waterjet.x_m
    max_angle = config.nozzle.max_angle_deg
    found = []
    steps = round(360.0 / heading_step_deg)
    previous: float | None = None
    for k in range(-1, steps):  # from just below north: a hold at 0 deg is a crossing too
        heading = k * heading_step_deg
        x, y, n = still_hull_forces(model, env, math.radians(heading), ground_velocity)
        imbalance = n - x_jet * y  # the moment left when the jet cancels the side force
        if previous is not None and (previous > 0.0) != (imbalance > 0.0):
            jet_x, jet_y = -x, -y
            astern = jet_x < 0.0
            nozzle = math.degrees(math.atan2(abs(jet_y), abs(jet_x)))
            found.append(
                Equilibrium(
                    round(heading % 360.0, 1),
                    round(math.hypot(jet_x, jet_y), 3),
                    astern,
                    round(nozzle, 1),
                    nozzle <= max_angle,
                )
            )
        previous = imbalance
    return found


def holdable_drifts(
    config: BoatConfig, environment: EnvironmentConfig, speed_mps: float
) -> list[tuple[float, Equilibrium]]:
    """(direction over ground, deg; the hold) for each steady drift at `speed_mps`, every
    `DRIFT_STEP_DEG`, that some heading holds within the nozzle's deflection."""
    held: list[tuple[float, Equilibrium]] = []
    for step in range(round(360.0 / DRIFT_STEP_DEG)):
        towards = step * DRIFT_STEP_DEG
        rad = math.radians(towards)
        velocity = (speed_mps * math.cos(rad), speed_mps * math.sin(rad))
        found = equilibria(config, environment, velocity, MOVING_HEADING_STEP_DEG)
        held.extend((towards, e) for e in found if e.feasible)
    return held


def _print_moving(config: BoatConfig, wind: float, current: float) -> None:
    for towards in range(0, 360, 45):
        env = EnvironmentConfig(
            current_speed_mps=current,
            current_towards_deg=float(towards),
            wind_speed_mps=wind,
            wind_towards_deg=0.0,
        )
        print(f"current towards {towards:3d} deg:")
        for speed in DRIFT_SPEEDS_MPS:
            cells = " ".join(
                f"{d:g}:{'A' if e.astern else 'F'}{e.heading_deg:.0f}"
                for d, e in holdable_drifts(config, env, speed)
            )
            print(f"  {speed:.1f} m/s towards {cells or 'none'}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", help="boat config (default configs/boat.toml)")
    parser.add_argument("--wind", type=float, default=4.5, help="wind speed, m/s")
    parser.add_argument("--current", type=float, default=0.35, help="current speed, m/s")
    parser.add_argument(
        "--moving", action="store_true", help="the steady drifts over ground that can be held"
    )
    args = parser.parse_args(argv)
    config = load_boat_config(args.config)
    print(
        f"wind {args.wind} m/s towards 0 deg, current {args.current} m/s; nozzle up to "
        f"{config.nozzle.max_angle_deg:g} deg"
    )
    if args.moving:
        _print_moving(config, args.wind, args.current)
        return 0
    for towards in range(0, 360, 45):
        env = EnvironmentConfig(
            current_speed_mps=args.current,
            current_towards_deg=float(towards),
            wind_speed_mps=args.wind,
            wind_towards_deg=0.0,
        )
        found = equilibria(config, env)
        held = [e for e in found if e.feasible]
        cells = ", ".join(
            f"{e.heading_deg:g} deg {'astern' if e.astern else 'ahead'} {e.thrust_n:.2f} N "
            f"nozzle {e.nozzle_deg:g} deg" for e in found
        )  # fmt: skip
        verdict = "holds still" if held else "NO still hold"
        print(f"current towards {towards:3d} deg: {verdict:13} | {cells}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
