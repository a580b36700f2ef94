"""Which source feeds which measurement, when several are combined (`--sensors fc,nmea:...`).

The `[sensors]` table of the autopilot's config names, for each measurement, the
one source whose samples the vehicle takes; the others' samples of that kind are
refused by the runner (`ControlRunner(routes=...)`) and counted there. An empty
name takes the measurement from any source, which is right when only one source
gives it. The source names are "hil", "fc" and "nmea".

```toml
[sensors]
imu = "fc"
mag = "fc"
gps = "nmea"       # the NMEA receiver's fixes, not the flight controller's GPS
heading = "nmea"   # a GPS compass (HDT/THS)
```
"""

from __future__ import annotations

from dataclasses import dataclass, fields

from drivers.tomlconfig import ConfigError

SOURCE_NAMES = ("hil", "fc", "nmea")


@dataclass(frozen=True, slots=True)
class SensorRoutes:
    imu: str = ""
    mag: str = ""
    gps: str = ""
    heading: str = ""
    rpm: str = ""
    pressure: str = ""
    battery: str = ""
    esc: str = ""

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if value and value not in SOURCE_NAMES:
                raise ConfigError(
                    f"sensors.{f.name}: must be one of {', '.join(SOURCE_NAMES)} (or empty: "
                    f"any), got {value!r}"
                )

    def as_mapping(self) -> dict[str, str]:
        """Measurement -> source, for `ControlRunner(routes=...)`; unnamed ones left out."""
        return {f.name: getattr(self, f.name) for f in fields(self) if getattr(self, f.name)}

    def check_against(self, sources: tuple[str, ...]) -> None:
        """Refuse a route to a source that is not running (`--sensors` lacks it)."""
        for measurement, source in self.as_mapping().items():
            if source not in sources:
                raise ConfigError(
                    f"sensors.{measurement}: routed to {source!r}, which --sensors does not "
                    f"start ({', '.join(sources)})"
                )

    @classmethod
    def default_for(cls, sources: tuple[str, ...]) -> SensorRoutes:
        """`fc,nmea` without a [sensors] table: motion from the FC, position and heading from
        the NMEA receiver (a boat adds one for a better GPS or a GPS compass)."""
        if "fc" in sources and "nmea" in sources:
            return cls(imu="fc", mag="fc", gps="nmea", heading="nmea")
        return cls()

