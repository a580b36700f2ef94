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

from drivers.samples import ActuatorCommand
from sitl.cli import DEFAULT_HOME
from sitl.config import EnvironmentConfig, load_boat_config
from sitl.world import World

# Waves, wind and a wandering current, so every compiled path runs once.
_ROUGH = EnvironmentConfig(
    current_speed_mps=0.3, wind_speed_mps=4.0, wave_height_m=0.2, current_variation_mps=0.1
)


def main() -> int:
    started = time.perf_counter()
    config = load_boat_config()
    world = World(config, DEFAULT_HOME, seed=0, environment=_ROUGH)
    world.advance(ActuatorCommand(0, 0.5, 0.2, 0.0), config.frame_period_usec)
    print(f"sitl.warm: compiled or loaded in {time.perf_counter() - started:.1f} s",
          file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
