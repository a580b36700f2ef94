"""Water and air around the boat: current, wind and waves, as the forcing of each step.

Current: constant over ground, optionally with a slow sinusoidal change of speed.
Wind: drag of the apparent wind (wind minus boat velocity) on the frontal and side
areas, with the side force acting at a centre of pressure ahead of the centre of
gravity. Waves: three independent band-limited random signals (a resonant AR(2)
filter on white noise, centred on the wave period) scaled by the wave height, for
the surge force, sway force and yaw moment. The only randomness is the Generator
passed in, drawn in a fixed order.

The wind's drag depends on the boat's velocity, so it is worked out inside the
hull's compiled step loop (`sitl.hull.wind_forces`, from `Environment.wind`). Current
and waves do not: the world reads them from `forcing_table`, filled a block of steps
ahead, the waves' AR(2) compiled with numba. `forcing` gives the whole forcing of one
step for callers holding a BoatState; an Environment serves one or the other, as
both draw the wave noise.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from sitl.config import EnvironmentConfig, WaveModelConfig, WindModelConfig
from sitl.hull import BoatState, FloatArray, Forcing, wind_forces

FORCING_BLOCK_STEPS = 256


@numba.njit(cache=True)
def _resonate(a1: float, a2: float, gain: float, y: FloatArray, noise: FloatArray) -> FloatArray:
    """The AR(2) outputs for each row of `noise` (n x 3); `y` (last outputs, then the ones
    before) is carried over in place."""
    out = np.empty_like(noise)
    for k in range(noise.shape[0]):
        for axis in range(3):
            value = a1 * y[axis] - a2 * y[3 + axis] + gain * noise[k, axis]
            y[3 + axis] = y[axis]
            y[axis] = value
            out[k, axis] = value
    return out


class WaveFilter:
    """AR(2) resonator y_k = a1 y_{k-1} - a2 y_{k-2} + g w_k with unit stationary variance."""

    def __init__(self, model: WaveModelConfig, dt_s: float) -> None:
        omega = 2.0 * math.pi / model.period_s
        zeta = model.damping_ratio
        radius = math.exp(-zeta * omega * dt_s)
        theta = omega * dt_s * math.sqrt(1.0 - zeta * zeta)
        self.a1 = 2.0 * radius * math.cos(theta)
        self.a2 = radius * radius
        # Stationary variance of an AR(2) driven by unit white noise.
        var = (1.0 + self.a2) / ((1.0 - self.a2) * ((1.0 + self.a2) ** 2 - self.a1**2))
        self.gain = 1.0 / math.sqrt(var)
        self.y = np.zeros(6)  # y_{k-1} of the three signals, then y_{k-2}

    def run(self, noise: FloatArray) -> FloatArray:
        """The three signals at the steps whose white noise are the rows of `noise`."""
        out: FloatArray = _resonate(self.a1, self.a2, self.gain, self.y, noise)
        return out


class Environment:
    """The forcing on the hull at each physics step."""

    def __init__(
        self,
        env: EnvironmentConfig,
        wind: WindModelConfig,
        waves: WaveModelConfig,
        dt_s: float,
        rng: np.random.Generator,
    ) -> None:
        self.env = env
        self.rng = rng
        towards = math.radians(env.current_towards_deg)
        self.current_dir = (math.cos(towards), math.sin(towards))
        wind_towards = math.radians(env.wind_towards_deg)
        q = 0.5 * wind.air_density_kgpm3
        # What `sitl.hull.wind_forces` reads: wind north, wind east, kx, ky, lever arm.
        self.wind: FloatArray = np.array((
            env.wind_speed_mps * math.cos(wind_towards),
            env.wind_speed_mps * math.sin(wind_towards),
            q * wind.drag_coeff_x * wind.frontal_area_m2,
            q * wind.drag_coeff_y * wind.lateral_area_m2,
            wind.pressure_center_x_m,
        ))
        h = env.wave_height_m
        self.wave_scale = np.array((
            h * waves.surge_force_n_per_m,
            h * waves.sway_force_n_per_m,
            h * waves.yaw_moment_nm_per_m,
        ))
        self.waves = WaveFilter(waves, dt_s) if h > 0.0 else None
        self.variation_omega = 2.0 * math.pi / env.current_variation_period_s
        self.steady_current = env.current_variation_mps <= 0.0
        self.current_steady_ned = self.current_ned(0.0)
        self._table = np.empty((0, 5))
        self._table_start_usec = 0

    def current_ned(self, time_s: float) -> tuple[float, float]:
        speed = self.env.current_speed_mps
        if self.env.current_variation_mps > 0.0:
            swing = self.env.current_variation_mps * math.sin(self.variation_omega * time_s)
            speed = max(0.0, speed + swing)
        return speed * self.current_dir[0], speed * self.current_dir[1]

    def wave_forces(self, steps: int) -> FloatArray:
        """(force x, force y, moment z) of the waves over the next `steps` steps."""
        if self.waves is None:
            # -0.0 is the additive identity: added to the wind's drag it leaves every
            # float as it is, the sign of a zero included.
            return np.full((steps, 3), -0.0)
        forces: FloatArray = self.waves.run(self.rng.standard_normal((steps, 3))) * self.wave_scale
        return forces

    def forcing(self, time_s: float, state: BoatState) -> Forcing:
        """The forcing over the step that starts at `time_s` in `state`."""
        yaw = state.yaw_rad
        cn, ce = self.current_steady_ned if self.steady_current else self.current_ned(time_s)
        fx, fy, n = wind_forces(self.wind, math.cos(yaw), math.sin(yaw), state.u_mps,
                                state.v_mps)
        if self.waves is not None:
            wx, wy, wn = self.wave_forces(1)[0].tolist()
            fx += wx
            fy += wy
            n += wn
        return Forcing(cn, ce, fx, fy, n)

    def forcing_table(self, time_usec: int, step_usec: int, steps: int) -> tuple[FloatArray, int]:
        """Rows (current north, current east, force x, force y, moment z) without the wind,
        for the `steps` steps of `step_usec` from `time_usec` on: a table and the row of
        the first. The steps are asked for in order, without gaps, all of one length."""
        row = (time_usec - self._table_start_usec) // step_usec
        if row + steps > len(self._table):
            # The rows not yet stepped through keep the wave noise they were drawn with.
            ahead = self._table[row:]
            fresh = self._fill(time_usec + len(ahead) * step_usec, step_usec,
                               max(steps, FORCING_BLOCK_STEPS))
            self._table = np.concatenate((ahead, fresh))
            self._table_start_usec, row = time_usec, 0
        return self._table, row

    def _fill(self, time_usec: int, step_usec: int, steps: int) -> FloatArray:
        table = np.empty((steps, 5))
        if self.steady_current:
            table[:, :2] = self.current_steady_ned
        else:
            table[:, :2] = [self.current_ned((time_usec + k * step_usec) * 1e-6)
                            for k in range(steps)]
        table[:, 2:] = self.wave_forces(steps)
        return table
