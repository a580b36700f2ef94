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


@dataclass(frozen=True)
class Equilibrium:
    heading_deg: float  # the bow's heading from north
    thrust_n: float  # the jet's force, ahead or astern
    astern: bool  # the jet pushes towards the stern (bucket down)
    nozzle_deg: float  # the deflection that force needs
    feasible: bool  # within the nozzle's largest angle


def still_hull_forces(
    model: BoatModel, environment: Environment, yaw_rad: float
) -> tuple[float, float, float]:
    """(X, Y, N) in body axes of the air and the water on the hull held still over ground."""
    c = model.constants
    fx, fy, n = wind_forces(environment.wind, math.cos(yaw_rad), math.sin(yaw_rad), 0.0, 0.0)
    cn, ce = environment.current_steady_ned
    # The derivatives with the motor stopped (no thrust) are the external forces over
    # the masses: index 15..17 of the constants are 1/m_u, 1/m_v, 1/I_z.
    _, _, u_dot, v_dot, r_dot, _ = stage_derivative(
        c, yaw_rad, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, cn, ce, 0.0,
        fx * c[15], fy * c[16], n * c[17],
    )  # fmt: skip
    return u_dot * model.mu, v_dot * model.mv, r_dot / model.inv_mr


def equilibria(config: BoatConfig, environment: EnvironmentConfig) -> list[Equilibrium]:
    """Every heading where the still hull's side force acts through the jet."""
    model = BoatModel(config)
    env = Environment(
        environment, config.wind_model, config.wave_model, 0.01, np.random.default_rng(0)
    )
    x_jet = config.waterjet.x_m
    max_angle = config.nozzle.max_angle_deg
    found = []
    steps = round(360.0 / HEADING_STEP_DEG)
    previous: float | None = None
    for k in range(-1, steps):  # from just below north: a hold at 0 deg is a crossing too
        heading = k * HEADING_STEP_DEG
        x, y, n = still_hull_forces(model, env, math.radians(heading))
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


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", help="boat config (default configs/boat.toml)")
    parser.add_argument("--wind", type=float, default=4.5, help="wind speed, m/s")
    parser.add_argument("--current", type=float, default=0.35, help="current speed, m/s")
    args = parser.parse_args(argv)
    config = load_boat_config(args.config)
    print(
        f"wind {args.wind} m/s towards 0 deg, current {args.current} m/s; nozzle up to "
        f"{config.nozzle.max_angle_deg:g} deg"
    )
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
