"""Sensor models: IMU, magnetometer, GPS and shaft RPM, each with its own Generator.

All samples are taken at IMU sample instants (the other rates divide the IMU rate),
because the link packs IMU and magnetometer into the same HIL_SENSOR message.
The hull is 3-DOF, so roll and pitch are zero: the accelerometer reads the body
acceleration (u' - r v, v' + r u) plus -g on z, the gyro reads (0, 0, r).
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from drivers.geo import LocalFrame
from drivers.samples import GpsFix, ImuSample, MagSample, RpmSample
from sitl.config import GpsConfig, ImuConfig, MagConfig, RpmSensorConfig
from sitl.hull import BoatState

GRAVITY_MPS2 = 9.80665
NAN = float("nan")


class Imu:
    def __init__(self, config: ImuConfig, period_s: float, rng: np.random.Generator) -> None:
        self.c = config
        self.rng = rng
        self.accel_bias = list(config.accel_bias_mps2)
        self.gyro_bias = list(config.gyro_bias_radps)
        self.accel_walk = config.accel_bias_walk_mps2_rts * math.sqrt(period_s)
        self.gyro_walk = config.gyro_bias_walk_radps_rts * math.sqrt(period_s)

    def sample(self, state: BoatState, valid: bool = True) -> ImuSample:
        """One sample; an invalid one (an IMU outage) carries NaN, as a failed chip reads."""
        n = self.rng.standard_normal(12).tolist()
        ab, gb, c = self.accel_bias, self.gyro_bias, self.c
        for k in range(3):
            ab[k] += self.accel_walk * n[6 + k]
            gb[k] += self.gyro_walk * n[9 + k]
        if not valid:
            return ImuSample(state.time_usec, (NAN, NAN, NAN), (NAN, NAN, NAN))
        r = state.r_radps
        ax = state.u_dot_mps2 - r * state.v_mps
        ay = state.v_dot_mps2 + r * state.u_mps
        sa, sg = c.accel_noise_mps2, c.gyro_noise_radps
        return ImuSample(
            state.time_usec,
            (ax + ab[0] + sa * n[0], ay + ab[1] + sa * n[1], -GRAVITY_MPS2 + ab[2] + sa * n[2]),
            (gb[0] + sg * n[3], gb[1] + sg * n[4], r + gb[2] + sg * n[5]),
        )


def earth_field_ned(config: MagConfig) -> tuple[float, float, float]:
    dec, inc = math.radians(config.declination_deg), math.radians(config.inclination_deg)
    f = config.strength_gauss
    return (f * math.cos(inc) * math.cos(dec), f * math.cos(inc) * math.sin(dec), f * math.sin(inc))


class Magnetometer:
    def __init__(self, config: MagConfig, rng: np.random.Generator) -> None:
        self.c = config
        self.rng = rng
        self.field = earth_field_ned(config)

    def sample(self, state: BoatState) -> MagSample:
        n = self.rng.standard_normal(3).tolist()
        bn, be, bd = self.field
        c, s = math.cos(state.yaw_rad), math.sin(state.yaw_rad)
        hi, sd = self.c.hard_iron_gauss, self.c.noise_gauss
        return MagSample(
            state.time_usec,
            (
                c * bn + s * be + hi[0] + sd * n[0],
                -s * bn + c * be + hi[1] + sd * n[1],
                bd + hi[2] + sd * n[2],
            ),
        )


class Gps:
    """Fixes of where the boat was `latency_s` ago, with white noise and a Gauss-Markov bias."""

    def __init__(
        self,
        config: GpsConfig,
        frame: LocalFrame,
        sample_period_s: float,
        imu_period_s: float,
        rng: np.random.Generator,
    ) -> None:
        self.c = config
        self.frame = frame
        self.rng = rng
        self.lag = round(config.latency_s / imu_period_s)
        # (north, east, vel_north, vel_east) at each IMU instant, newest last.
        self.history: deque[tuple[float, float, float, float]] = deque(maxlen=self.lag + 1)
        self.decay = math.exp(-sample_period_s / config.bias_tau_s)
        self.bias_drive = config.bias_sigma_m * math.sqrt(1.0 - self.decay * self.decay)
        first = rng.standard_normal(2).tolist()
        self.bias = [config.bias_sigma_m * first[0], config.bias_sigma_m * first[1]]

    def record(self, state: BoatState) -> None:
        """Remember the truth at every IMU instant, for the latency."""
        self.history.append((state.north_m, state.east_m, state.vel_north_mps, state.vel_east_mps))

    def sample(self, time_usec: int, valid: bool = True) -> GpsFix | None:
        """The fix due at `time_usec`, or None during an outage (the bias keeps wandering)."""
        n = self.rng.standard_normal(8).tolist()
        b, c = self.bias, self.c
        b[0] = self.decay * b[0] + self.bias_drive * n[0]
        b[1] = self.decay * b[1] + self.bias_drive * n[1]
        if not valid:
            return None
        north, east, vn, ve = self.history[0]
        lat, lon, alt = self.frame.to_geodetic(
            north + b[0] + c.noise_m * n[2], east + b[1] + c.noise_m * n[3]
        )
        return GpsFix(
            time_usec=time_usec,
            lat_deg=lat,
            lon_deg=lon,
            alt_m=alt + c.alt_noise_m * n[4],
            vel_north_mps=vn + c.vel_noise_mps * n[5],
            vel_east_mps=ve + c.vel_noise_mps * n[6],
            vel_down_mps=c.vel_noise_mps * n[7],
            eph_m=c.eph_m,
            epv_m=c.epv_m,
            fix_type=3,
            satellites=c.satellites,
        )


class RpmSensor:
    def __init__(self, config: RpmSensorConfig, rng: np.random.Generator) -> None:
        self.c = config
        self.rng = rng

    def sample(self, state: BoatState) -> RpmSample:
        rpm = state.rpm + self.c.noise_rpm * float(self.rng.standard_normal())
        return RpmSample(state.time_usec, max(0.0, rpm))
