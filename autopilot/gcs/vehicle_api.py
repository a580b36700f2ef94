"""What the ground-station layer needs from the vehicle: a few requests and one snapshot.

The GCS protocols never touch the vehicle's internals. They call `VehicleApi`
methods for requests (each returns None when done, or a one-line reason when
refused, which becomes a DENIED ACK plus a STATUSTEXT) and read one frozen
`VehicleSnapshot` per tick to build telemetry. The integrator implements the
protocol on top of the mode machine, guidance, estimator and parameter table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

from autopilot.battery import EscState
from autopilot.control.loops import LoopTerms
from autopilot.mission_items import MissionItem

# MAV_STATE values the vehicle reports as system_status.
MAV_STATE_BOOT = 1
MAV_STATE_STANDBY = 3
MAV_STATE_ACTIVE = 4
MAV_STATE_CRITICAL = 5

NAN = math.nan


@dataclass(slots=True)
class NavReport:
    """Guidance while it follows a leg or holds a target point (NAV_CONTROLLER_OUTPUT,
    POSITION_TARGET_GLOBAL_INT). Bearings from north, clockwise; cross-track error
    positive right of the leg, 0 with no leg (a target point held)."""

    nav_bearing_rad: float  # the heading guidance asks for
    target_bearing_rad: float  # from the boat to the target point
    wp_distance_m: float
    cross_track_m: float
    speed_error_mps: float  # wanted minus achieved
    target_lat_deg: float
    target_lon_deg: float


@dataclass(slots=True)  # a value, not frozen: ~50 fields, built on every telemetry tick
class VehicleSnapshot:
    """Everything telemetry shows, at one instant. NaN means unknown.

    Position is the estimate (WGS84, altitude above mean sea level); `home_*`
    are None until home is set. Speeds: `water_speed_mps` is through the water
    along the bow, `ground_speed_mps` over ground. Actuators use the project's
    meaning (throttle 0..1, nozzle -1..1, bucket 0 up .. 1 down). The variances
    are the estimator's normalised test ratios (0 good, above 1 rejected), as
    ArduPilot reports them in EKF_STATUS_REPORT.
    """

    time_boot_ms: int
    armed: bool = False
    custom_mode: int = 4  # HOLD
    system_status: int = MAV_STATE_STANDBY
    lat_deg: float = NAN
    lon_deg: float = NAN
    alt_m: float = 0.0
    home_lat_deg: float | None = None
    home_lon_deg: float | None = None
    home_alt_m: float = 0.0
    vel_north_mps: float = 0.0
    vel_east_mps: float = 0.0
    vel_down_mps: float = 0.0
    roll_rad: float = 0.0
    pitch_rad: float = 0.0
    yaw_rad: float = 0.0
    roll_rate_radps: float = 0.0
    pitch_rate_radps: float = 0.0
    yaw_rate_radps: float = 0.0
    water_speed_mps: float = 0.0
    ground_speed_mps: float = 0.0
    throttle: float = 0.0
    nozzle: float = 0.0
    bucket: float = 0.0
    servo_us: tuple[int, ...] = field(default_factory=tuple)  # output channels 1..16, µs
    battery_voltage_v: float = NAN
    battery_current_a: float = NAN
    battery_remaining_pct: int = -1
    gyro_healthy: bool = False
    accel_healthy: bool = False
    mag_healthy: bool = False
    gps_healthy: bool = False
    attitude_healthy: bool = False  # estimator heading usable
    position_healthy: bool = False  # estimator position usable
    prearm_ok: bool = False
    velocity_variance: float = 0.0
    pos_horiz_variance: float = 0.0
    compass_variance: float = 0.0
    gps_time_usec: int = 0
    gps_fix_type: int = 0
    gps_lat_deg: float = NAN
    gps_lon_deg: float = NAN
    gps_alt_m: float = 0.0
    gps_eph_m: float = NAN
    gps_epv_m: float = NAN
    gps_speed_mps: float = NAN
    gps_course_rad: float = NAN
    gps_satellites: int = -1
    mission_current: int = 0
    mission_count: int = 0  # items including home at 0
    unix_time_usec: int = 0  # 0 when the vehicle has no wall-clock time (e.g. no GPS time)
    load_permille: int = 0
    battery_consumed_mah: float = NAN
    battery_present: bool = False  # a battery monitor or an ESC has reported
    battery_healthy: bool = False  # a fresh reading, no battery failsafe
    battery_charge_state: int = 0  # MAV_BATTERY_CHARGE_STATE (0 undefined)
    escs: tuple[EscState, ...] = ()  # fresh ESC reports, by index
    mission_done: bool = False  # the mission's last item was reached
    nav: NavReport | None = None  # None while no leg or target is followed
    pid_mask: int = 0  # GCS_PID_MASK
    pid_speed: LoopTerms | None = None  # None while the loop does not run
    pid_heading: LoopTerms | None = None

    @property
    def home_set(self) -> bool:
        return self.home_lat_deg is not None and self.home_lon_deg is not None


class VehicleApi(Protocol):
    """Requests from ground stations. A returned string is the reason of a refusal."""

    def arm(self, arm: bool, force: bool) -> str | None:
        """Arm or disarm; `force` skips the pre-arm checks (ArduPilot's magic 2989/21196)."""
        ...

    def set_mode(self, custom_mode: int) -> str | None:
        """Switch to a Rover mode number (MANUAL 0 .. GUIDED 15)."""
        ...

    def start_mission(self) -> str | None:
        """MAV_CMD_MISSION_START: run the stored mission (switch to AUTO)."""
        ...

    def reposition(self, lat_deg: float, lon_deg: float, speed_mps: float | None) -> str | None:
        """Guided go-to; None speed keeps the current guided speed. Switches to GUIDED."""
        ...

    def set_guided_heading(self, yaw_rad: float, speed_mps: float) -> str | None:
        """Guided: hold a heading at a speed (SET_POSITION_TARGET with velocity or yaw only)."""
        ...

    def change_speed(self, speed_mps: float) -> str | None: ...

    def set_home(self, lat_deg: float | None, lon_deg: float | None) -> str | None:
        """Set home there, or at the current position when both are None."""
        ...

    def set_mission_current(self, seq: int) -> str | None: ...

    def set_mission(self, items: list[MissionItem]) -> None:
        """A checked mission, item 0 the home slot as uploaded; [] clears the mission."""
        ...

    def manual_control(self, x: float, y: float, z: float, r: float, buttons: int) -> None:
        """MANUAL_CONTROL axes scaled to -1..1 (z 0..1); an unused axis comes as 0."""
        ...

    def rc_override(self, channels: tuple[int | None, ...]) -> None:
        """RC_CHANNELS_OVERRIDE's channels 1..8: a pulse width in 800..2200, None (leave the
        channel as it is) or 0 (release it)."""
        ...

    def reboot(self) -> str | None:
        """Asked only when disarmed; the vehicle decides what a reboot means."""
        ...

    def note_gcs_heartbeat(self, now: float) -> None:
        """The ground station (SYSID_MYGCS) was heard at `now` (the server's seconds):
        the ground-station failsafe counts from here. The server decides which
        messages count, so the shell never does."""
        ...

    def snapshot(self) -> VehicleSnapshot: ...
