"""Tilt (roll, pitch) from the IMU, and heading from the magnetometer.

The boat is nearly level, so roll and pitch are not Kalman states: a
complementary filter integrates the gyro's body rates and pulls slowly toward
the tilt the accelerometer sees. The pull uses the specific force with the
boat's own acceleration taken out, or every steady turn would read as a heel
toward the outside and every speed-up as the bow rising. Tilt is used three
ways: to turn the gyro into a yaw rate, to level the accelerometer before it
drives the velocity, and to tilt-compensate the magnetometer.
"""

from __future__ import annotations

import math

GRAVITY_MPS2 = 9.80665
INIT_GRAVITY_TOLERANCE = 0.005  # of g: a first sample this close to g is read as tilt
_TWO_PI = 2.0 * math.pi
_PITCH_LIMIT = 1.5


def wrap_angle(angle_rad: float) -> float:
    """`angle_rad` wrapped to (-pi, pi]."""
    if -math.pi < angle_rad <= math.pi:
        return angle_rad  # exact, and the common case
    wrapped = math.fmod(angle_rad + math.pi, _TWO_PI)
    if wrapped <= 0.0:
        wrapped += _TWO_PI
    return wrapped - math.pi


def tilt_from_accel(fx: float, fy: float, fz: float) -> tuple[float, float]:
    """(roll, pitch) of a body whose only acceleration is gravity, from its specific force."""
    roll = math.atan2(-fy, -fz)
    pitch = math.atan2(fx, math.hypot(fy, fz))
    return roll, pitch


class TiltEstimator:
    """Roll and pitch by a complementary filter: gyro at high frequency, accel at low.

    The sines and cosines of roll and pitch are kept with them: every IMU sample
    needs them three times (the Euler rates, the yaw rate, levelling), and the tilt
    only changes in `update`.
    """

    __slots__ = ("_cp", "_cr", "_pitch", "_roll", "_sp", "_sr", "_tau_s", "initialised")

    def __init__(self, time_constant_s: float) -> None:
        self._tau_s = time_constant_s
        self._set(0.0, 0.0)
        self.initialised = False

    @property
    def roll_rad(self) -> float:
        return self._roll

    @property
    def pitch_rad(self) -> float:
        return self._pitch

    def _set(self, roll: float, pitch: float) -> None:
        self._roll, self._pitch = roll, pitch
        self._sr, self._cr = math.sin(roll), math.cos(roll)
        self._sp, self._cp = math.sin(pitch), math.cos(pitch)

    def update(
        self,
        accel: tuple[float, float, float],
        gyro: tuple[float, float, float],
        dt_s: float,
        kinematic_fwd_mps2: float,
        kinematic_right_mps2: float,
    ) -> None:
        """Advance by `dt_s` (0 on the first sample, which sets the tilt from the accelerometer).

        The kinematic accelerations are the boat's own horizontal acceleration along
        and across the bow (speeding up; the turn's centripetal pull), removed from the
        specific force before what is left is read as gravity.
        """
        fx, fy, fz = accel
        fx -= kinematic_fwd_mps2
        fy -= kinematic_right_mps2
        # tilt_from_accel, inlined: this runs at the IMU rate.
        acc_roll = math.atan2(-fy, -fz)
        acc_pitch = math.atan2(fx, math.hypot(fy, fz))
        if not self.initialised or dt_s <= 0.0:
            if not self.initialised:
                # A boat floats level. Its first sample is read as tilt only if it feels
                # gravity alone: one pushed by a wave or a current at power-up (the
                # specific force off g) would start tilted by the push, and a heading
                # from a magnetometer levelled with that tilt would be off by tens of
                # degrees. Level, the filter then converges on the true tilt.
                magnitude = math.sqrt(fx * fx + fy * fy + fz * fz)
                if abs(magnitude - GRAVITY_MPS2) <= INIT_GRAVITY_TOLERANCE * GRAVITY_MPS2:
                    self._set(acc_roll, acc_pitch)
                self.initialised = True
            return
        _, q, r = gyro
        sr, cr = self._sr, self._cr
        roll_rate = gyro[0] + (q * sr + r * cr) * (self._sp / self._cp)
        pitch_rate = q * cr - r * sr
        gain = dt_s / (self._tau_s + dt_s)
        roll = self._roll + roll_rate * dt_s
        pitch = self._pitch + pitch_rate * dt_s
        roll_error = acc_roll - roll
        if not -math.pi < roll_error <= math.pi:  # wrap_angle only when needed: it costs a call
            roll_error = wrap_angle(roll_error)
        roll += gain * roll_error
        # Held short of vertical so that the yaw rate's 1/cos(pitch) stays finite.
        pitch = min(max(pitch + gain * (acc_pitch - pitch), -_PITCH_LIMIT), _PITCH_LIMIT)
        self._roll, self._pitch = roll, pitch
        self._sr, self._cr = math.sin(roll), math.cos(roll)
        self._sp, self._cp = math.sin(pitch), math.cos(pitch)

    def yaw_rate(self, gyro: tuple[float, float, float]) -> float:
        """The rate of change of heading (Euler yaw rate) from the body rates."""
        _, q, r = gyro
        return (q * self._sr + r * self._cr) / self._cp

    def level(self, vector: tuple[float, float, float]) -> tuple[float, float]:
        """A body-frame vector rotated into the level, heading-aligned frame: (forward, right).

        For the specific force, gravity lies along the level frame's down axis, so
        these two are the horizontal kinematic acceleration.
        """
        fx, fy, fz = vector
        sr, cr = self._sr, self._cr
        forward = fx * self._cp + (fy * sr + fz * cr) * self._sp
        right = fy * cr - fz * sr
        return forward, right

    def mag_heading(
        self,
        field_gauss: tuple[float, float, float],
        offset_gauss: tuple[float, float, float],
        declination_rad: float,
    ) -> tuple[float, float]:
        """`mag_heading` at the current tilt, levelling with the kept sines and cosines."""
        mx_h, my_h = self.level(
            (
                field_gauss[0] - offset_gauss[0],
                field_gauss[1] - offset_gauss[1],
                field_gauss[2] - offset_gauss[2],
            )
        )
        return wrap_angle(math.atan2(-my_h, mx_h) + declination_rad), math.hypot(mx_h, my_h)


def mag_heading(
    field_gauss: tuple[float, float, float],
    roll_rad: float,
    pitch_rad: float,
    offset_gauss: tuple[float, float, float],
    declination_rad: float,
) -> tuple[float, float]:
    """(true heading, horizontal field strength) from a body-frame field, tilt-compensated.

    The field is first corrected for the hard-iron `offset_gauss`, then levelled
    with roll and pitch; the heading is atan2(-my_h, mx_h) + declination, wrapped.
    """
    mx = field_gauss[0] - offset_gauss[0]
    my = field_gauss[1] - offset_gauss[1]
    mz = field_gauss[2] - offset_gauss[2]
    sr, cr = math.sin(roll_rad), math.cos(roll_rad)
    sp, cp = math.sin(pitch_rad), math.cos(pitch_rad)
    mx_h = mx * cp + (my * sr + mz * cr) * sp
    my_h = my * cr - mz * sr
    return wrap_angle(math.atan2(-my_h, mx_h) + declination_rad), math.hypot(mx_h, my_h)
