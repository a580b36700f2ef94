"""RC_CHANNELS_OVERRIDE from the ground station: the sticks and the mode switch of a radio.

MAVProxy's `rc CHANNEL PWM` (and `switch N`) and other ground stations drive a
boat without a radio receiver by sending the values a receiver would: one
pulse width per channel, 1000..2000 µs nominally. This module keeps them as
ArduPilot Rover reads them:

- a channel value stays until the next message changes it; MAVLink's 0
  releases channels 1-8 (UINT16_MAX leaves one as it is; for 9-18, 0 and
  UINT16_MAX leave it, UINT16_MAX - 1 releases it); a channel not refreshed
  within RC_OVERRIDE_TIME is released too, and RC_OVERRIDE_TIME 0 takes no
  override at all;
- the steering is channel RCMAP_ROLL (Rover steers with its roll channel), the
  throttle channel RCMAP_THROTTLE; each is scaled by its RCn_MIN, RCn_TRIM and
  RCn_MAX to -1..1 around the trim (Rover's throttle is centred too: below the
  trim is astern);
- the mode switch is channel MODE_CH, read in ArduPilot's six bands (1231,
  1361, 1491, 1621, 1750 µs; the limits of `RC_Channel::read_6pos_switch`) and
  acted on once a new position has held for 0.2 s, as Rover debounces it.

Pure: time is the vehicle's, in microseconds; the values were checked at the
edge (autopilot/gcs/inbound.py).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

from autopilot.params import RC_CHANNELS, Params

IGNORE = None  # a channel the message leaves as it is
RELEASE = 0  # a channel the message gives back (no override)
SWITCH_BANDS_US = (1231, 1361, 1491, 1621, 1750)  # the upper ends of positions 1..5
SWITCH_DEBOUNCE_USEC = 200_000
PWM_VALID = (800, 2200)  # ArduPilot's RC_MIN_LIMIT_PWM .. RC_MAX_LIMIT_PWM


@dataclass(frozen=True, slots=True)
class Sticks:
    """The override's throttle and steering, each -1..1, and when they were last sent."""

    time_usec: int
    throttle: float  # + ahead, - astern
    steering: float  # + starboard


def switch_position(pwm: int) -> int:
    """ArduPilot's six-position switch: 1..6 for a pulse width."""
    for position, upper in enumerate(SWITCH_BANDS_US, start=1):
        if pwm < upper:
            return position
    return 6


def scaled(pwm: int, low: float, trim: float, high: float) -> float:
    """-1..1 around `trim` (RCn_MIN/TRIM/MAX), clamped; 0 for a degenerate range."""
    if pwm >= trim:
        span = high - trim
        value = (pwm - trim) / span if span > 0 else 0.0
    else:
        span = trim - low
        value = (pwm - trim) / span if span > 0 else 0.0
    return max(-1.0, min(1.0, value))


class RcOverride:
    """The channels a ground station overrides, each with when it was last set."""

    def __init__(self, params: Params) -> None:
        self._params = params
        self._pwm: list[int | None] = [None] * RC_CHANNELS
        self._at: list[int] = [0] * RC_CHANNELS
        self._switch_seen: tuple[int, int] | None = None  # (position, since)
        self._switch_done: int | None = None  # the position last acted on

    def update(self, channels: Sequence[int | None], time_usec: int) -> None:
        """One message: for each of channels 1..RC_CHANNELS a pulse width, IGNORE or RELEASE."""
        if self._params["RC_OVERRIDE_TIME"] <= 0.0:
            return  # overrides refused
        for index, value in enumerate(channels[:RC_CHANNELS]):
            if value is IGNORE:
                continue
            if value == RELEASE:
                self._pwm[index] = None
                continue
            self._pwm[index] = value
            self._at[index] = time_usec

    def pwm(self, channel: int, time_usec: int) -> int | None:
        """The live override of channel 1..RC_CHANNELS, None when released or timed out."""
        if not 1 <= channel <= RC_CHANNELS:
            return None
        index = channel - 1
        value = self._pwm[index]
        timeout_s = self._params["RC_OVERRIDE_TIME"]
        if value is None or timeout_s <= 0.0:
            return None
        if time_usec - self._at[index] > timeout_s * 1e6:
            self._pwm[index] = None  # released by its silence
            return None
        return value

    def sticks(self, time_usec: int) -> Sticks | None:
        """Throttle and steering while the throttle channel is overridden; None otherwise."""
        p = self._params
        throttle_channel = int(p["RCMAP_THROTTLE"])
        throttle = self.pwm(throttle_channel, time_usec)
        if throttle is None:
            return None
        steer_channel = int(p["RCMAP_ROLL"])
        steer = self.pwm(steer_channel, time_usec)
        return Sticks(
            self._at[throttle_channel - 1],
            self._scale(throttle_channel, throttle),
            0.0 if steer is None else self._scale(steer_channel, steer),
        )

    def _scale(self, channel: int, pwm: int) -> float:
        p = self._params
        return scaled(
            pwm, p[f"RC{channel}_MIN"], p[f"RC{channel}_TRIM"], p[f"RC{channel}_MAX"]
        )

    def switch_change(self, time_usec: int) -> int | None:
        """A mode-switch position to act on now (1..6), once per change; else None."""
        channel = int(self._params["MODE_CH"])
        pwm = self.pwm(channel, time_usec) if channel else None
        if pwm is None:
            self._switch_seen = None
            self._switch_done = None  # a switch that comes back acts again
            return None
        position = switch_position(pwm)
        seen = self._switch_seen
        if seen is None or seen[0] != position:
            self._switch_seen = (position, time_usec)
            return None
        if position == self._switch_done or time_usec - seen[1] < SWITCH_DEBOUNCE_USEC:
            return None
        self._switch_done = position
        return position
