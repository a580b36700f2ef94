"""Sensor models: IMU, magnetometer, GPS, shaft RPM and the battery monitor, each with its
own Generator.

All samples are taken at IMU sample instants (the other rates divide the IMU rate),
because the link packs IMU and magnetometer into the same HIL_SENSOR message.
The hull is 3-DOF, so roll and pitch are zero: the accelerometer reads the body
acceleration (u' - r v, v' + r u) plus -g on z, the gyro reads (0, 0, r).

The sensors take the truth as plain floats or, the IMU, as the world's rows of step
truth, not as a BoatState, so the world's loop need not build one per sample. Normal
deviates are drawn from each Generator in blocks, because a Generator call costs
about a microsecond whatever its size and the simulator needs some fifty deviates per
frame: the IMU works out a frame's samples (and its bias walk) in one compiled call,
the magnetometer a block of samples' noise with numpy at once, GPS and RPM take
theirs from a `NormalStream`. Either way a seed fixes the output bit for bit.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence

import numba
import numpy as np
import numpy.typing as npt

from drivers.geo import LocalFrame
from drivers.samples import BatterySample, GpsFix, ImuSample, MagSample, RpmSample
from sitl.config import BatteryMonitorConfig, GpsConfig, ImuConfig, MagConfig, RpmSensorConfig

GRAVITY_MPS2 = 9.80665
NAN = float("nan")
NORMAL_BLOCK = 1024

FloatArray = npt.NDArray[np.float64]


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


@numba.njit(cache=True)
def _imu_readings(
    normals: FloatArray, first: int, bias: FloatArray, scales: FloatArray, truth: FloatArray,
    row: int, every: int, column: int, out: FloatArray,
) -> None:
    """Fill `out` with (accel x, y, z, gyro x, y, z), one line a sample, walking `bias`.

    Sample k reads the truth in `truth[row + k * every]`, whose columns from `column` on
    are u, v, r, u', v', and the deviates `normals[first + k]`: 0-2 accel noise, 3-5
    gyro noise, 6-8 accel bias walk, 9-11 gyro bias walk. `bias` holds the accel biases
    then the gyro ones; `scales` the walk of each and the noise of each per sample.
    """
    accel_walk, gyro_walk, accel_noise, gyro_noise = scales
    for k in range(out.shape[0]):
        n = normals[first + k]
        u, v, r, u_dot, v_dot = truth[row + k * every, column:column + 5]
        for axis in range(3):
            bias[axis] += accel_walk * n[6 + axis]
            bias[3 + axis] += gyro_walk * n[9 + axis]
        out[k, :] = (u_dot - r * v + bias[0] + accel_noise * n[0],
                     v_dot + r * u + bias[1] + accel_noise * n[1],
                     -GRAVITY_MPS2 + bias[2] + accel_noise * n[2],
                     bias[3] + gyro_noise * n[3], bias[4] + gyro_noise * n[4],
                     r + bias[5] + gyro_noise * n[5])


class Imu:
    """Accelerometer and gyro with white noise and random-walk biases.

    The deviates (12 a sample) are drawn `block` samples at a time; the readings of
    all the samples of a frame are worked out in one compiled call, in the order and
    with the float operations of a sample-at-a-time model, so a seed fixes them bit for
    bit whatever the block.
    """

    def __init__(self, config: ImuConfig, period_s: float, rng: np.random.Generator,
                 block: int = NORMAL_BLOCK // 4) -> None:
        self.c = config
        self.rng = rng
        self.block = block
        self.bias = np.array((*config.accel_bias_mps2, *config.gyro_bias_radps), dtype=float)
        self.scales = np.array((config.accel_bias_walk_mps2_rts * math.sqrt(period_s),
                                config.gyro_bias_walk_radps_rts * math.sqrt(period_s),
                                config.accel_noise_mps2, config.gyro_noise_radps))
        self.normals = np.empty((0, 12))
        self.pos = 0
        self._readings = np.empty((0, 6))

    def samples(
        self, time_usec: int, period_usec: int, truth: FloatArray, row: int, every: int,
        column: int, count: int, valid: Sequence[bool] = (),
    ) -> list[ImuSample]:
        """`count` samples, the first at time_usec and one every period_usec after, of the
        truth in rows row, row + every, ... of `truth`, whose columns from `column` on are
        u, v, r, u', v'. Where `valid` (one flag a sample; empty: all valid) is False, an
        IMU outage, the sample carries NaN, as a failed chip reads."""
        if self.pos + count > len(self.normals):
            self.normals = np.concatenate((self.normals[self.pos:], self.rng.standard_normal(
                (max(self.block, count), 12))))
            self.pos = 0
        readings = self._readings
        if len(readings) != count:
            readings = self._readings = np.empty((count, 6))
        _imu_readings(self.normals, self.pos, self.bias, self.scales, truth, row, every, column,
                      readings)
        self.pos += count
        out = []
        t = time_usec
        for k, (ax, ay, az, gx, gy, gz) in enumerate(readings.tolist()):
            if valid and not valid[k]:
                out.append(ImuSample(t, (NAN, NAN, NAN), (NAN, NAN, NAN)))
            else:
                out.append(ImuSample(t, (ax, ay, az), (gx, gy, gz)))
            t += period_usec
        return out


def earth_field_ned(config: MagConfig) -> tuple[float, float, float]:
    dec, inc = math.radians(config.declination_deg), math.radians(config.inclination_deg)
    f = config.strength_gauss
    return (f * math.cos(inc) * math.cos(dec), f * math.cos(inc) * math.sin(dec), f * math.sin(inc))


class Magnetometer:
    """Earth field rotated into the body, hard iron and white noise (worked out per block)."""

    def __init__(self, config: MagConfig, rng: np.random.Generator,
                 block: int = NORMAL_BLOCK // 4) -> None:
        self.c = config
        self.rng = rng
        self.block = block
        self.field = earth_field_ned(config)
        bn, be, bd = self.field
        hi = config.hard_iron_gauss
        self._terms = (bn, be, hi[0], hi[1])
        self._down = bd + hi[2]
        self.rows: list[tuple[float, ...]] = []
        self.pos = 0

    def _refill(self) -> None:
        # Noise x, noise y and the whole z reading, from 3 deviates per sample in order.
        noise = self.c.noise_gauss * self.rng.standard_normal((self.block, 3))
        noise[:, 2] += self._down
        self.rows = list(map(tuple, noise.tolist()))
        self.pos = 0

    def sample(self, time_usec: int, cos_yaw: float, sin_yaw: float) -> MagSample:
        if self.pos == len(self.rows):
            self._refill()
        nx, ny, z = self.rows[self.pos]
        self.pos += 1
        bn, be, hx, hy = self._terms
        c, s = cos_yaw, sin_yaw
        return MagSample(time_usec, (c * bn + s * be + hx + nx, -s * bn + c * be + hy + ny, z))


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
            fix_type=c.fix_type,
            satellites=c.satellites,
        )


class RpmSensor:
    def __init__(self, config: RpmSensorConfig, rng: np.random.Generator) -> None:
        self.c = config
        self.normals = NormalStream(rng)

    def sample(self, time_usec: int, rpm: float) -> RpmSample:
        measured = rpm + self.c.noise_rpm * self.normals.take(1)[0]
        return RpmSample(time_usec, measured if measured > 0.0 else 0.0)


class BatteryMonitor:
    """A power module on the pack: voltage and current with noise, and the charge consumed.

    The consumed charge is what a flight controller makes of it: the measured current
    summed over the samples since the start (the monitor cannot know how full the pack
    was when it was connected, so it counts from zero, as ArduPilot's does).
    """

    def __init__(self, config: BatteryMonitorConfig, rng: np.random.Generator) -> None:
        self.c = config
        self.period_s = 1.0 / config.rate_hz
        self.normals = NormalStream(rng)
        self.consumed_mah = 0.0

    def sample(self, time_usec: int, voltage_v: float, current_a: float) -> BatterySample:
        noise_v, noise_a = self.normals.take(2)
        volts = voltage_v + self.c.voltage_noise_v * noise_v
        amps = current_a + self.c.current_noise_a * noise_a
        self.consumed_mah += amps * self.period_s / 3.6
        return BatterySample(time_usec, volts if volts > 0.0 else 0.0, amps, self.consumed_mah)
