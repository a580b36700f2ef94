"""Sensor models: IMU, magnetometer, GPS and shaft RPM, each with its own Generator.

All samples are taken at IMU sample instants (the other rates divide the IMU rate),
because the link packs IMU and magnetometer into the same HIL_SENSOR message.
The hull is 3-DOF, so roll and pitch are zero: the accelerometer reads the body
acceleration (u' - r v, v' + r u) plus -g on z, the gyro reads (0, 0, r).

The sensors take plain floats of the truth, not a BoatState, so the world's loop
need not build one per sample. Normal deviates come from a `NormalStream`, which
draws them from its Generator in blocks: a Generator call costs about a microsecond
whatever its size, and the simulator needs some fifty deviates per frame.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

from drivers.geo import LocalFrame
from drivers.samples import GpsFix, ImuSample, MagSample, RpmSample
from sitl.config import GpsConfig, ImuConfig, MagConfig, RpmSensorConfig

GRAVITY_MPS2 = 9.80665
NAN = float("nan")
NORMAL_BLOCK = 1024


class NormalStream:
    """Standard normal deviates of one Generator, drawn a block at a time, in order.

    The values handed out are the Generator's own sequence, so a seed fixes them bit
    for bit whatever the sizes asked for.
    """

    def __init__(self, rng: np.random.Generator, block: int = NORMAL_BLOCK) -> None:
        self.rng = rng
        self.block = block
        self.buffer: list[float] = []
        self.pos = 0

    def take(self, k: int) -> list[float]:
        pos, end = self.pos, self.pos + k
        if end > len(self.buffer):
            self.buffer = self.buffer[pos:] + self.rng.standard_normal(
                max(self.block, k)).tolist()
            pos, end = 0, k
        self.pos = end
        return self.buffer[pos:end]


class Imu:
    def __init__(self, config: ImuConfig, period_s: float, rng: np.random.Generator) -> None:
        self.c = config
        self.normals = NormalStream(rng)
        self.accel_bias = list(config.accel_bias_mps2)
        self.gyro_bias = list(config.gyro_bias_radps)
        self.accel_walk = config.accel_bias_walk_mps2_rts * math.sqrt(period_s)
        self.gyro_walk = config.gyro_bias_walk_radps_rts * math.sqrt(period_s)
        self.accel_noise = config.accel_noise_mps2
        self.gyro_noise = config.gyro_noise_radps

    def sample(
        self, time_usec: int, u: float, v: float, r: float, u_dot: float, v_dot: float,
        valid: bool = True,
    ) -> ImuSample:
        """One sample; an invalid one (an IMU outage) carries NaN, as a failed chip reads."""
        n0, n1, n2, n3, n4, n5, n6, n7, n8, n9, n10, n11 = self.normals.take(12)
        ab, gb, aw, gw = self.accel_bias, self.gyro_bias, self.accel_walk, self.gyro_walk
        ab0, ab1, ab2 = ab[0] + aw * n6, ab[1] + aw * n7, ab[2] + aw * n8
        gb0, gb1, gb2 = gb[0] + gw * n9, gb[1] + gw * n10, gb[2] + gw * n11
        ab[0], ab[1], ab[2] = ab0, ab1, ab2
        gb[0], gb[1], gb[2] = gb0, gb1, gb2
        if not valid:
            return ImuSample(time_usec, (NAN, NAN, NAN), (NAN, NAN, NAN))
        sa, sg = self.accel_noise, self.gyro_noise
        return ImuSample(
            time_usec,
            (u_dot - r * v + ab0 + sa * n0, v_dot + r * u + ab1 + sa * n1,
             -GRAVITY_MPS2 + ab2 + sa * n2),
            (gb0 + sg * n3, gb1 + sg * n4, r + gb2 + sg * n5),
        )


def earth_field_ned(config: MagConfig) -> tuple[float, float, float]:
    dec, inc = math.radians(config.declination_deg), math.radians(config.inclination_deg)
    f = config.strength_gauss
    return (f * math.cos(inc) * math.cos(dec), f * math.cos(inc) * math.sin(dec), f * math.sin(inc))


class Magnetometer:
    def __init__(self, config: MagConfig, rng: np.random.Generator) -> None:
        self.c = config
        self.normals = NormalStream(rng)
        self.field = earth_field_ned(config)

    def sample(self, time_usec: int, cos_yaw: float, sin_yaw: float) -> MagSample:
        n0, n1, n2 = self.normals.take(3)
        bn, be, bd = self.field
        c, s = cos_yaw, sin_yaw
        hi, sd = self.c.hard_iron_gauss, self.c.noise_gauss
        return MagSample(
            time_usec,
            (
                c * bn + s * be + hi[0] + sd * n0,
                -s * bn + c * be + hi[1] + sd * n1,
                bd + hi[2] + sd * n2,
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
        self.normals = NormalStream(rng)
        self.lag = round(config.latency_s / imu_period_s)
        # (north, east, vel_north, vel_east) at each IMU instant, newest last.
        self.history: deque[tuple[float, float, float, float]] = deque(maxlen=self.lag + 1)
        self.decay = math.exp(-sample_period_s / config.bias_tau_s)
        self.bias_drive = config.bias_sigma_m * math.sqrt(1.0 - self.decay * self.decay)
        first = self.normals.take(2)
        self.bias = [config.bias_sigma_m * first[0], config.bias_sigma_m * first[1]]

    def record(self, north_m: float, east_m: float, vel_north_mps: float,
               vel_east_mps: float) -> None:
        """Remember the truth at every IMU instant, for the latency."""
        self.history.append((north_m, east_m, vel_north_mps, vel_east_mps))

    def sample(self, time_usec: int, valid: bool = True) -> GpsFix | None:
        """The fix due at `time_usec`, or None during an outage (the bias keeps wandering)."""
        n = self.normals.take(8)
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
        self.normals = NormalStream(rng)

    def sample(self, time_usec: int, rpm: float) -> RpmSample:
        measured = rpm + self.c.noise_rpm * self.normals.take(1)[0]
        return RpmSample(time_usec, measured if measured > 0.0 else 0.0)
