"""The vehicle's SERVO_OUTPUT_RAW channels: what pulse width each output command is, and back.

Channels 1..3 as a flight controller would drive them for this boat: 1 the
motor (1000 us stopped .. 2000 us full), 2 the nozzle (1500 us centred, +-500 us
at full deflection, more to starboard), 3 the bucket (1000 us up .. 2000 us
down). The vehicle reports its command this way to ground stations
(autopilot/gcs/messages.py); the tune reads it back from a ground station's
log (autopilot/tuning/logdata.py), where it is the only record of the commands.
"""

from __future__ import annotations

SERVO_NEUTRAL_US = 1500
SERVO_SPAN_US = 500
SERVO_ZERO_US = 1000  # a one-way channel's 0 (motor, bucket); 2000 us is its 1
SERVO_RANGE_US = 1000
# A pulse this far past a channel's ends is no reading of ours (1000..2000 us, rounded).
SLACK_US = 2


def servo_us(throttle: float, nozzle: float, bucket: float) -> tuple[int, int, int]:
    """Channels 1..3 for a command (throttle 0..1, nozzle -1..1, bucket 0..1)."""
    return (
        SERVO_ZERO_US + round(SERVO_RANGE_US * throttle),
        SERVO_NEUTRAL_US + round(SERVO_SPAN_US * nozzle),
        SERVO_ZERO_US + round(SERVO_RANGE_US * bucket),
    )


def command_of_servo_us(motor: int, nozzle: int, bucket: int) -> tuple[float, float, float] | None:
    """(throttle, nozzle, bucket) back from channels 1..3; None when a pulse is out of range."""
    lo, hi = SERVO_ZERO_US - SLACK_US, SERVO_ZERO_US + SERVO_RANGE_US + SLACK_US
    if not all(lo <= us <= hi for us in (motor, nozzle, bucket)):
        return None
    return (
        min(1.0, max(0.0, (motor - SERVO_ZERO_US) / SERVO_RANGE_US)),
        min(1.0, max(-1.0, (nozzle - SERVO_NEUTRAL_US) / SERVO_SPAN_US)),
        min(1.0, max(0.0, (bucket - SERVO_ZERO_US) / SERVO_RANGE_US)),
    )
