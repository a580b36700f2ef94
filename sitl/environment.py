"""Water and air around the boat: current, wind and waves, as a `Forcing` per step.

Current: constant over ground, optionally with a slow sinusoidal change of speed.
Wind: drag of the apparent wind (wind minus boat velocity) on the frontal and side
areas, with the side force acting at a centre of pressure ahead of the centre of
gravity. Waves: three independent band-limited random signals (a resonant AR(2)
filter on white noise, centred on the wave period) scaled by the wave height, for
the surge force, sway force and yaw moment. The only randomness is the Generator
passed in, drawn in a fixed order.

`forcing_at` is the world's hot path (plain floats in and out); `forcing` wraps it
for callers holding a BoatState.
"""

from __future__ import annotations

import math

import numpy as np

from sitl.config import EnvironmentConfig, WaveModelConfig, WindModelConfig
from sitl.hull import BoatState, Forcing
from sitl.sensors import NormalStream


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
        self.y1 = [0.0, 0.0, 0.0]
        self.y2 = [0.0, 0.0, 0.0]

    def step(self, noise: list[float]) -> list[float]:
        a1, a2, g = self.a1, self.a2, self.gain
        y1, y2 = self.y1, self.y2
        out = [a1 * y1[0] - a2 * y2[0] + g * noise[0], a1 * y1[1] - a2 * y2[1] + g * noise[1],
               a1 * y1[2] - a2 * y2[2] + g * noise[2]]
        self.y2 = y1
        self.y1 = out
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
        self.normals = NormalStream(rng)
        towards = math.radians(env.current_towards_deg)
        self.current_dir = (math.cos(towards), math.sin(towards))
        wind_towards = math.radians(env.wind_towards_deg)
        self.wind_north = env.wind_speed_mps * math.cos(wind_towards)
        self.wind_east = env.wind_speed_mps * math.sin(wind_towards)
        q = 0.5 * wind.air_density_kgpm3
        self.wind_kx = q * wind.drag_coeff_x * wind.frontal_area_m2
        self.wind_ky = q * wind.drag_coeff_y * wind.lateral_area_m2
        self.wind_cp_x = wind.pressure_center_x_m
        self._wind = (self.wind_north, self.wind_east, self.wind_kx, self.wind_ky, self.wind_cp_x)
        h = env.wave_height_m
        self.wave_scale = (
            h * waves.surge_force_n_per_m,
            h * waves.sway_force_n_per_m,
            h * waves.yaw_moment_nm_per_m,
        )
        self.waves = WaveFilter(waves, dt_s) if h > 0.0 else None
        self.variation_omega = 2.0 * math.pi / env.current_variation_period_s
        self.steady_current = env.current_variation_mps <= 0.0
        self.current_steady_ned = self.current_ned(0.0)

    def current_ned(self, time_s: float) -> tuple[float, float]:
        speed = self.env.current_speed_mps
        if self.env.current_variation_mps > 0.0:
            swing = self.env.current_variation_mps * math.sin(self.variation_omega * time_s)
            speed = max(0.0, speed + swing)
        return speed * self.current_dir[0], speed * self.current_dir[1]

    def forcing(self, time_s: float, state: BoatState) -> Forcing:
        """The forcing over the step that starts at `time_s` in `state`."""
        yaw = state.yaw_rad
        return Forcing(*self.forcing_at(time_s, math.cos(yaw), math.sin(yaw), state.u_mps,
                                        state.v_mps))

    def forcing_at(
        self, time_s: float, cos_yaw: float, sin_yaw: float, u_mps: float, v_mps: float
    ) -> tuple[float, float, float, float, float]:
        """(current north, current east, force x, force y, moment z) over the step at time_s.

        The heading comes as its cosine and sine, which the world has at hand already.
        """
        cn, ce = self.current_steady_ned if self.steady_current else self.current_ned(time_s)
        wind_n, wind_e, kx, ky, cp_x = self._wind
        # Apparent wind in body axes: the wind rotated into the body minus the boat's velocity.
        ax = cos_yaw * wind_n + sin_yaw * wind_e - u_mps
        ay = cos_yaw * wind_e - sin_yaw * wind_n - v_mps
        fx = kx * ax * (ax if ax > 0.0 else -ax)
        fy = ky * ay * (ay if ay > 0.0 else -ay)
        n = cp_x * fy
        waves = self.waves
        if waves is not None:
            wx, wy, wn = waves.step(self.normals.take(3))
            sx, sy, sn = self.wave_scale
            fx += sx * wx
            fy += sy * wy
            n += sn * wn
        return cn, ce, fx, fy, n
