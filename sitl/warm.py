"""`python -m sitl.warm`: compile the simulator's numba functions into their cache.

The hull, the waves and the IMU are compiled on first use and cached in
`sitl/__pycache__`: a fresh clone or install spends 3-4 s compiling in the first
simulator it starts (longer when several start at once, each compiling for
itself). `make` runs this once first, so the timed runs and the tests start warm;
with the cache warm it takes well under a second.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence

from drivers.cli import ArgumentParser


def main(argv: Sequence[str] | None = None) -> int:
    ArgumentParser(
        prog="python -m sitl.warm",
        description="Compile the simulator's numba functions (hull, waves, IMU) into their "
        "cache in sitl/__pycache__, or load them from it, and say how long it took. Every make "
        "target runs it first, so timed runs and tests start warm. Takes no options.",
    ).parse_args(argv)
    started = time.perf_counter()
    # Imported here, not above: `--help` need not load numba and numpy.
    from drivers.samples import ActuatorCommand
    from sitl.cli import DEFAULT_HOME
    from sitl.config import EnvironmentConfig, load_boat_config
    from sitl.world import World

    # Waves, wind and a wandering current, so every compiled path runs once.
    rough = EnvironmentConfig(
        current_speed_mps=0.3, wind_speed_mps=4.0, wave_height_m=0.2, current_variation_mps=0.1
    )
    config = load_boat_config()
    world = World(config, DEFAULT_HOME, seed=0, environment=rough)
    world.advance(ActuatorCommand(0, 0.5, 0.2, 0.0), config.frame_period_usec)
    print(f"sitl.warm: compiled or loaded in {time.perf_counter() - started:.1f} s",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
