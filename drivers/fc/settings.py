"""The flight-controller link's settings: the `[fc]` table of the autopilot's config.

Typed and bounded as every config here (`drivers.tomlconfig`): an unknown key
or a value out of range is a one-line ConfigError naming it.

```toml
[fc]
sysid = 255              # ours towards the FC: ArduPilot takes RC overrides only from SYSID_MYGCS
compid = 191             # MAV_COMP_ID_ONBOARD_COMPUTER
fc_sysid = 0             # 0: the first autopilot whose heartbeat is heard
imu_message = "auto"     # RAW_IMU on ArduPilot, HIGHRES_IMU on PX4; or SCALED_IMU2, ...
gps_message = "GPS_RAW_INT"
imu_hz = 50.0
gps_hz = 5.0
```
"""

from __future__ import annotations

from dataclasses import dataclass

from drivers.tomlconfig import ConfigError, bounded

IMU_MESSAGES = ("auto", "RAW_IMU", "SCALED_IMU", "SCALED_IMU2", "SCALED_IMU3", "HIGHRES_IMU")
GPS_MESSAGES = ("GPS_RAW_INT", "GPS2_RAW")


@dataclass(frozen=True, slots=True)
class FcSettings:
    sysid: int = bounded(255, lo=1, hi=255, doc="our MAVLink system id towards the FC")
    compid: int = bounded(191, lo=1, hi=255, doc="our component id (onboard computer)")
    fc_sysid: int = bounded(0, lo=0, hi=255, doc="the FC's system id; 0: the first heard")
    imu_message: str = "auto"
    gps_message: str = "GPS_RAW_INT"
    imu_hz: float = bounded(50.0, lo=1.0, hi=400.0, unit="Hz", doc="IMU and compass stream")
    gps_hz: float = bounded(5.0, lo=0.5, hi=50.0, unit="Hz")
    pressure_hz: float = bounded(2.0, lo=0.0, hi=50.0, unit="Hz", doc="0: not asked for")
    battery_hz: float = bounded(1.0, lo=0.0, hi=10.0, unit="Hz", doc="SYS_STATUS; 0: not asked")
    rpm_hz: float = bounded(0.0, lo=0.0, hi=50.0, unit="Hz", doc="RPM; 0: not asked")
    esc_hz: float = bounded(0.0, lo=0.0, hi=50.0, unit="Hz", doc="ESC_TELEMETRY; 0: not asked")
    request_timeout_s: float = bounded(
        2.0, lo=0.5, hi=30.0, unit="s", doc="a stream slower than half its rate for this long is "
        "asked for again")  # fmt: skip
    stale_s: float = bounded(
        1.0, lo=0.1, hi=30.0, unit="s", doc="an IMU silent this long is reported")
    timesync_hz: float = bounded(
        1.0, lo=0.0, hi=10.0, unit="Hz", doc="TIMESYNC round trips; 0: the running offset alone")
    jump_s: float = bounded(
        1.0, lo=0.05, hi=60.0, unit="s", doc="a step of the FC's clock past this is a jump")

    def __post_init__(self) -> None:
        if self.imu_message not in IMU_MESSAGES:
            raise ConfigError(
                f"imu_message: must be one of {', '.join(IMU_MESSAGES)}, got {self.imu_message!r}"
            )
        if self.gps_message not in GPS_MESSAGES:
            raise ConfigError(
                f"gps_message: must be one of {', '.join(GPS_MESSAGES)}, got {self.gps_message!r}"
            )
