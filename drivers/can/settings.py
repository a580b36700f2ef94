"""The DroneCAN settings: bus, node id, rates, ESC slots, servo ids and their units.

A frozen dataclass in the `drivers.tomlconfig` style (bounded fields, unknown
keys refused), validated once when it is made, whether from a TOML table
(`from_dict(DroneCanSettings, table, "dronecan")`) or from flags
(`dataclasses.replace(settings, channel=...)`), so a bad value is one line
(`ConfigError`) before anything opens.

The servo mapping. The command's meaning is fixed (`drivers.samples`): nozzle
-1..1, bucket 0 (up) .. 1 (down). Each servo is sent
`uavcan.equipment.actuator.Command` values in its own units: unitless -1..1
(COMMAND_TYPE_UNITLESS, the servo maps it onto its travel) or radians
(COMMAND_TYPE_POSITION). The nozzle is sent `nozzle_trim` at 0 and goes
linearly to `nozzle_min` at -1 and `nozzle_max` at +1 (reverse a servo by
swapping them); the bucket goes from `bucket_up` at 0 to `bucket_down` at 1.
Trim (disarmed, safe) is the nozzle at `nozzle_trim` and the bucket up.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

from drivers.tomlconfig import ConfigError, bounded

UNITS = ("unitless", "radians")
COMMAND_TYPE_UNITLESS = 0
COMMAND_TYPE_POSITION = 1
RAW_MAX = 8191  # uavcan.equipment.esc.RawCommand: int14, 8191 is full forward
RAW_SLOTS = 20  # RawCommand carries at most 20 ESCs


@dataclass(frozen=True)
class DroneCanSettings:
    interface: str = "socketcan"
    channel: str = "can0"
    bitrate: int = bounded(1_000_000, lo=10_000, hi=8_000_000, unit="bit/s",
                           doc="bus bitrate (ignored by virtual and udp_multicast)")  # fmt: skip
    node_id: int = bounded(10, lo=1, hi=127, doc="our DroneCAN node id")
    rate_hz: float = bounded(50.0, lo=1.0, hi=1000.0, unit="Hz",
                             doc="RawCommand and ArrayCommand stream rate")  # fmt: skip
    esc_indices: tuple[int, ...] = (0, 1)  # RawCommand slots of the port and starboard jets
    priority: int = bounded(8, lo=0, hi=31, doc="priority of our commands (0 is highest)")
    nozzle_actuator_id: int = bounded(1, lo=0, hi=255)
    bucket_actuator_id: int = bounded(2, lo=0, hi=255)
    servo_units: str = "unitless"  # one of UNITS
    nozzle_min: float = bounded(-1.0, lo=-math.pi, hi=math.pi, doc="servo value at nozzle -1")
    nozzle_trim: float = bounded(0.0, lo=-math.pi, hi=math.pi, doc="servo value at nozzle 0")
    nozzle_max: float = bounded(1.0, lo=-math.pi, hi=math.pi, doc="servo value at nozzle +1")
    bucket_up: float = bounded(-1.0, lo=-math.pi, hi=math.pi, doc="servo value, bucket up")
    bucket_down: float = bounded(1.0, lo=-math.pi, hi=math.pi, doc="servo value, bucket down")
    esc_silence_s: float = bounded(
        0.5, lo=0.05, hi=60.0, unit="s", doc="an ESC silent this long is reported, its RPM unused"
    )
    sync_marks: bool = False  # lockstep SITL: mark each simulator answer on the bus (sync.py)

    def __post_init__(self) -> None:
        for field in dataclasses.fields(self):
            _check_field(field, getattr(self, field.name))
        if self.servo_units not in UNITS:
            raise ConfigError(f"servo_units: must be one of {', '.join(UNITS)}, "
                              f"got {self.servo_units!r}")  # fmt: skip
        slots = self.esc_indices
        if len(slots) != 2 or len(set(slots)) != 2:
            raise ConfigError(f"esc_indices: two different RawCommand slots (port, starboard), "
                              f"got {list(slots)}")  # fmt: skip
        for slot in slots:
            if isinstance(slot, bool) or not isinstance(slot, int) or not 0 <= slot < RAW_SLOTS:
                raise ConfigError(f"esc_indices: slots are 0..{RAW_SLOTS - 1}, got {slot!r}")
        if self.nozzle_actuator_id == self.bucket_actuator_id:
            raise ConfigError("nozzle_actuator_id and bucket_actuator_id: must differ")
        limit = 1.0 if self.servo_units == "unitless" else math.pi
        for name in ("nozzle_min", "nozzle_trim", "nozzle_max", "bucket_up", "bucket_down"):
            value = getattr(self, name)
            if not -limit <= value <= limit:
                raise ConfigError(f"{name}: must be within ±{limit:g} for {self.servo_units} "
                                  f"servos, got {value}")  # fmt: skip
        lo, hi = sorted((self.nozzle_min, self.nozzle_max))
        if not lo < self.nozzle_trim < hi:
            raise ConfigError(f"nozzle_trim: must lie strictly between nozzle_min and nozzle_max, "
                              f"got {self.nozzle_trim}")  # fmt: skip
        if self.bucket_up == self.bucket_down:
            raise ConfigError("bucket_up and bucket_down: must differ")

    @property
    def command_type(self) -> int:
        return COMMAND_TYPE_UNITLESS if self.servo_units == "unitless" else COMMAND_TYPE_POSITION

    def nozzle_value(self, nozzle: float) -> float:
        """The servo value for a nozzle command -1..1 (see the module doc)."""
        if nozzle >= 0.0:
            return self.nozzle_trim + nozzle * (self.nozzle_max - self.nozzle_trim)
        return self.nozzle_trim + nozzle * (self.nozzle_trim - self.nozzle_min)

    def bucket_value(self, bucket: float) -> float:
        return self.bucket_up + bucket * (self.bucket_down - self.bucket_up)

    def nozzle_from_value(self, value: float) -> float:
        """The inverse of `nozzle_value` (the simulator's servo reads commands with it)."""
        high = (value - self.nozzle_trim) / (self.nozzle_max - self.nozzle_trim)
        if high >= 0.0:
            return min(high, 1.0)
        low = (value - self.nozzle_trim) / (self.nozzle_trim - self.nozzle_min)
        return max(low, -1.0)

    def bucket_from_value(self, value: float) -> float:
        return min(max((value - self.bucket_up) / (self.bucket_down - self.bucket_up), 0.0), 1.0)


def _check_field(field: dataclasses.Field[Any], value: Any) -> None:
    """The bounds and types a TOML load checks, for settings made in code or from flags."""
    meta = field.metadata
    name = field.name
    kind = type(field.default)
    if kind is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{name}: must be true or false, got {value!r}")
        return
    if kind is int and (isinstance(value, bool) or not isinstance(value, int)):
        raise ConfigError(f"{name}: must be an integer, got {value!r}")
    number = isinstance(value, int | float) and not isinstance(value, bool)
    if kind is float and not (number and math.isfinite(value)):
        raise ConfigError(f"{name}: must be a finite number, got {value!r}")
    if kind is str and not isinstance(value, str):
        raise ConfigError(f"{name}: must be a string, got {value!r}")
    lo, hi = meta.get("lo"), meta.get("hi")
    unit = f" {meta['unit']}" if meta.get("unit") else ""
    if lo is not None and value < lo:
        raise ConfigError(f"{name}: must be >= {lo:g}{unit}, got {value}")
    if hi is not None and value > hi:
        raise ConfigError(f"{name}: must be <= {hi:g}{unit}, got {value}")
