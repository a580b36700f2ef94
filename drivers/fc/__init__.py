"""A flight controller (ArduPilot, PX4) as the sensor head and the servo outputs.

`open_fc` opens the link and returns the source and, for `--actuators servo`,
the sink, both over one `FcConnection`.
"""

from drivers.fc.connection import FcConnection
from drivers.fc.decode import DECODED, FcDecode, decode
from drivers.fc.open import open_fc
from drivers.fc.servo import ServoOutput, ServoSettings, ServoSink
from drivers.fc.settings import FcSettings
from drivers.fc.source import FcSource

__all__ = [
    "DECODED",
    "FcConnection",
    "FcDecode",
    "FcSettings",
    "FcSource",
    "ServoOutput",
    "ServoSettings",
    "ServoSink",
    "decode",
    "open_fc",
]
