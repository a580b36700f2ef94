"""The vehicle: estimator, modes, guidance, loops and failsafes behind one face.

`Vehicle` is the pure core the shell drives. Samples go in through `on_imu`,
`on_gps`, `on_mag`, `on_heading`, `on_rpm`, `on_battery` and `on_esc` (the last two for
the battery failsafe and the ground station only: no control loop reads them, so
an ESC report arriving at a time no frame fixes cannot change a lockstep run);
`tick(time_usec)` is one control cycle and
returns the actuator command; the ground-station layer reaches it through the
`VehicleApi` methods and reads `snapshot()`. Messages for the operator
(refusals, failsafes, rejected samples) collect in `messages`, which the shell
drains into STATUSTEXT and its log. Nothing here reads a clock or does I/O.

Calibration parameters act on the samples before the estimator sees them:
INS_ACCOFFS_* are taken from the accelerometer, and COMPASS_OFS_* (ArduPilot's
sign: added to the field, in milligauss) correct the magnetometer by their
change since start (the estimator's config holds the offset the process
started with: autopilot/params.py's `compass_offset_gauss` makes it from them).

The local frame's origin is the first good GPS fix (the estimator sets it);
home starts there, as ArduPilot sets home at the first fix. The mode machine,
whose guidance needs that frame, is built at that moment; until then the
vehicle holds, refuses to arm and keeps any uploaded mission for later.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.arming import SensorWatch, arming_refusal, request_arm
from autopilot.battery import BatteryWatch, remaining_pct
from autopilot.control.loops import LoopTerms
from autopilot.estimation import Estimator, EstimatorConfig
from autopilot.failsafe import BATTERY_CRITICAL, BATTERY_LOW, Failsafes
from autopilot.gcs.vehicle_api import (
    MAV_STATE_ACTIVE,
    MAV_STATE_CRITICAL,
    MAV_STATE_STANDBY,
    NavReport,
    VehicleSnapshot,
)
from autopilot.guidance.events import CurrentItemChanged, MissionComplete, WaypointReached
from autopilot.guidance.navigator import Task
from autopilot.mission_items import MissionItem
from autopilot.mode_numbers import GUIDED, RTL, SMART_RTL
from autopilot.modes import AUTO, HOLD, ManualInput, ModeMachine, VehicleOutput, mode_name
from autopilot.params import (
    COMPASS_OFS_NAMES,
    INS_ACCOFFS_NAMES,
    MILLIGAUSS_PER_GAUSS,
    Params,
)
from autopilot.rc_override import RcOverride
from autopilot.servo_channels import servo_us
from autopilot.types import NavState
from drivers.geo import LocalFrame
from drivers.samples import (
    ActuatorCommand,
    BatterySample,
    EscTelemetry,
    GpsFix,
    HeadingSample,
    ImuSample,
    MagSample,
    RpmSample,
)

# MAV_SEVERITY values, kept here so the core need not import pymavlink.
SEVERITY_CRITICAL = 2
SEVERITY_ERROR = 3
SEVERITY_WARNING = 4
SEVERITY_NOTICE = 5
SEVERITY_INFO = 6

RPM_FRESH_S = 0.5  # an RPM sample older than this is not fed to the RPM loop
# MAV_BATTERY_CHARGE_STATE: what BATTERY_STATUS says of the pack.
CHARGE_STATE_OK = 1
CHARGE_STATE_LOW = 2
CHARGE_STATE_CRITICAL = 3


@dataclass(frozen=True, slots=True)
class Message:
    severity: int
    text: str



class Vehicle:
    def __init__(self, params: Params, estimator_config: EstimatorConfig) -> None:
        self.params = params
        self.estimator = Estimator(estimator_config)
        self.sensors = SensorWatch()
        self.failsafes = Failsafes(params)
        self.battery = BatteryWatch()
        self.machine: ModeMachine | None = None
        self.messages: list[Message] = []
        self.rejected: dict[str, int] = {}
        self.command = ActuatorCommand(0, 0.0, 0.0, 0.0)
        self.output: VehicleOutput | None = None
        self.home: tuple[float, float] | None = None  # lat, lon
        self._estimator_config = estimator_config
        self._mission: list[MissionItem] = []
        self._mission_current = 0
        self._gps: GpsFix | None = None
        self._rpm: RpmSample | None = None
        self._said: set[str] = set()
        self._bad_seen: dict[str, int] = {}
        self._time_usec = 0
        self.rc = RcOverride(params)
        self._wall_s: float | None = None  # the host's clock, outside lockstep only
        # COMPASS_OFS_* at start: the estimator's config already holds that offset.
        self._compass_ofs0 = tuple(params[name] for name in COMPASS_OFS_NAMES)
        self._mag_fix_gauss = (0.0, 0.0, 0.0)
        self._accel_offset = (0.0, 0.0, 0.0)
        self._calibrations_changed()
        params.observe(self._on_param)

    def _on_param(self, name: str, _value: float) -> None:
        if name in COMPASS_OFS_NAMES or name in INS_ACCOFFS_NAMES:
            self._calibrations_changed()

    def _calibrations_changed(self) -> None:
        p = self.params
        fix = tuple(
            (p[name] - start) / MILLIGAUSS_PER_GAUSS
            for name, start in zip(COMPASS_OFS_NAMES, self._compass_ofs0, strict=True)
        )
        self._mag_fix_gauss = (fix[0], fix[1], fix[2])
        self._accel_offset = (p["INS_ACCOFFS_X"], p["INS_ACCOFFS_Y"], p["INS_ACCOFFS_Z"])

    # --- samples ---------------------------------------------------------------------------

    def on_imu(self, sample: ImuSample) -> None:
        self._time_usec = max(self._time_usec, sample.time_usec)
        ox, oy, oz = self._accel_offset
        if ox or oy or oz:
            ax, ay, az = sample.accel_mps2
            sample = ImuSample(sample.time_usec, (ax - ox, ay - oy, az - oz), sample.gyro_radps)
        if self._valid("imu", self.estimator.on_imu(sample)):
            self.sensors.note_imu(sample)

    def on_mag(self, sample: MagSample) -> None:
        fx, fy, fz = self._mag_fix_gauss
        if fx or fy or fz:
            mx, my, mz = sample.field_gauss
            sample = MagSample(sample.time_usec, (mx + fx, my + fy, mz + fz))
        if self._valid("mag", self.estimator.on_mag(sample)):
            self.sensors.note_mag(sample)

    def on_heading(self, sample: HeadingSample) -> None:
        """A GPS compass's true heading (NMEA HDT/THS, a dual-antenna GPS): to the estimator,
        which gates it as it does the magnetometer's; refusals are counted and said once."""
        self._valid("heading", self.estimator.on_heading(sample))

    def on_gps(self, fix: GpsFix) -> None:
        if self._valid("gps", self.estimator.on_gps(fix)):
            self._gps = fix
            self.sensors.note_gps(fix)
            if self.machine is not None:
                self.machine.navigator.note_gps_velocity(
                    fix.vel_north_mps, fix.vel_east_mps, fix.time_usec
                )
        if self.machine is None and self.estimator.origin is not None:
            self._start(self.estimator.origin)

    def on_rpm(self, sample: RpmSample) -> None:
        if math.isfinite(sample.rpm) and sample.rpm >= 0.0:
            self._rpm = sample
        else:
            self.rejected["rpm"] = self.rejected.get("rpm", 0) + 1
            self._say_once("rpm", f"RPM sample rejected: {sample.rpm}")

    def on_battery(self, sample: BatterySample) -> None:
        self._refused_if("battery", self.battery.on_battery(sample))

    def on_esc(self, sample: EscTelemetry) -> None:
        self._refused_if("esc", self.battery.on_esc(sample))

    def _refused_if(self, sensor: str, reason: str | None) -> None:
        if reason is not None:
            self.rejected[sensor] = self.rejected.get(sensor, 0) + 1
            self._say_once(sensor, f"{sensor.capitalize()} sample rejected: {reason}")

    def _valid(self, sensor: str, remark: str | None) -> bool:
        """Whether the sample was valid (fresh, finite), reporting each kind of remark once.

        A valid sample may still have been gated out by the filter: the sensor
        is alive, its data disagreed. Only invalid samples count as rejected.
        """
        if remark is None:
            return True
        self._say_once(remark.split(":", 1)[0], remark)
        bad = self.estimator.counters[f"{sensor}_bad"]
        if bad == self._bad_seen.get(sensor, 0):
            return True
        self._bad_seen[sensor] = bad
        self.rejected[sensor] = self.rejected.get(sensor, 0) + 1
        return False

    def _say_once(self, kind: str, text: str) -> None:
        if kind not in self._said:
            self._said.add(kind)
            self.say(SEVERITY_WARNING, text)

    def _start(self, origin: LocalFrame) -> None:
        self.machine = ModeMachine(self.params, origin)
        self.home = (origin.lat0_deg, origin.lon0_deg)
        if self._mission:
            self.machine.set_mission(self._mission)
        self.say(SEVERITY_INFO, f"Home set at {origin.lat0_deg:.7f}, {origin.lon0_deg:.7f}")

    # --- the control cycle -----------------------------------------------------------------

    def nav(self) -> NavState | None:
        return self.estimator.nav_state() if self.estimator.origin is not None else None

    def tick(self, time_usec: int, last_tick_overran: bool = False) -> ActuatorCommand:
        """One control cycle at `time_usec`: failsafes, modes, guidance, loops."""
        self._time_usec = max(self._time_usec, time_usec)
        self.failsafes.note_tick(last_tick_overran)
        machine = self.machine
        if machine is None:
            self.command = ActuatorCommand(time_usec, 0.0, 0.0, 0.0)
            return self.command
        nav = self.nav()
        self._read_rc(machine, nav, time_usec)
        battery = self.battery.reading(time_usec)
        failsafe_texts = self.failsafes.update(
            machine, nav, self.sensors, time_usec, self._wall_s, battery
        )
        for text in failsafe_texts:
            self.say(SEVERITY_CRITICAL, text)
        rpm = self._rpm
        fresh_rpm = (
            rpm.rpm if rpm is not None and time_usec - rpm.time_usec <= RPM_FRESH_S * 1e6 else None
        )
        task = machine.navigator.task
        output = machine.update(nav, fresh_rpm, time_usec)
        self.output = output
        self._say_arrival(machine, task)
        for event in output.events:
            if isinstance(event, WaypointReached):
                self.say(SEVERITY_INFO, f"Reached waypoint #{event.seq}")
            elif isinstance(event, MissionComplete):
                self.say(SEVERITY_INFO, "Mission complete")
            elif isinstance(event, CurrentItemChanged):
                self._mission_current = event.seq
        self.command = self.failsafes.apply(output.command)
        return self.command

    def _read_rc(self, machine: ModeMachine, nav: NavState | None, time_usec: int) -> None:
        """The RC override: its sticks for the manual modes, its mode switch."""
        sticks = self.rc.sticks(time_usec)
        machine.rc_sticks(
            None
            if sticks is None
            else ManualInput(
                sticks.time_usec, sticks.throttle * 1000.0, sticks.steering * 1000.0, 0.0, 0.0
            )
        )
        position = self.rc.switch_change(time_usec)
        if position is None:
            return
        mode = int(self.params[f"MODE{position}"])
        if mode == machine.mode:
            return
        reason = machine.set_mode(mode, nav)
        if reason is None:
            self.say(SEVERITY_INFO, f"Mode {mode_name(mode)} (RC switch position {position})")
        else:
            self.say(SEVERITY_WARNING, f"RC switch position {position}: {reason}")
    def _say_arrival(self, machine: ModeMachine, task_before: Task) -> None:
        """A guided target or home reached: guidance turns its leg into a loiter (or a hold)
        within the tick, which is the arrival (a mode change happens between ticks)."""
        task = machine.navigator.task
        if task is task_before or task not in (Task.LOITER, Task.HOLD):
            return
        if task_before is Task.GOTO and machine.mode == GUIDED:
            self.say(SEVERITY_INFO, "Reached destination")
        elif task_before is Task.RTL and machine.mode in (RTL, SMART_RTL):
            then = "loitering" if task is Task.LOITER else "holding"
            self.say(SEVERITY_INFO, f"Reached home, {then}")

    def take_events(self) -> tuple[object, ...]:
        """Guidance events of the last tick (waypoint reached, current item, complete)."""
        return self.output.events if self.output is not None else ()

    def take_changed(self) -> bool:
        """Mode or arming changed since the last call: the shell sends a heartbeat now."""
        return self.machine.take_changed() if self.machine is not None else False

    def say(self, severity: int, text: str) -> None:
        self.messages.append(Message(severity, text))

    def drain_messages(self) -> list[Message]:
        out, self.messages = self.messages, []
        return out

    # --- VehicleApi --------------------------------------------------------------------------

    def _need_machine(self) -> ModeMachine | str:
        return self.machine if self.machine is not None else "waiting for a GPS fix to set home"

    def arm(self, arm: bool, force: bool) -> str | None:
        machine = self._need_machine()
        if isinstance(machine, str):
            return f"PreArm: {machine}" if arm else None
        if not arm:
            if machine.armed:
                machine.set_armed(False)
                self.say(SEVERITY_INFO, "Disarmed")
            return None
        if machine.armed:
            return None
        reason = request_arm(
            machine,
            self.nav(),
            self.sensors,
            self._time_usec,
            force,
            self.estimator.innovations_ok_s(self._time_usec),
        )
        if reason is None:
            self.say(SEVERITY_INFO, "Armed" + (" (forced)" if force else ""))
        return reason

    def set_mode(self, custom_mode: int) -> str | None:
        machine = self._need_machine()
        if isinstance(machine, str):
            return f"{mode_name(custom_mode)}: {machine}"
        reason = machine.set_mode(custom_mode, self.nav())
        if reason is None:
            self.say(SEVERITY_INFO, f"Mode {mode_name(custom_mode)}")
        return reason

    def start_mission(self) -> str | None:
        machine = self._need_machine()
        if isinstance(machine, str):
            return machine
        return machine.mission_start(self.nav())

    def reposition(self, lat_deg: float, lon_deg: float, speed_mps: float | None) -> str | None:
        machine = self._need_machine()
        if isinstance(machine, str):
            return machine
        if not (-90.0 <= lat_deg <= 90.0 and -180.0 <= lon_deg <= 180.0):
            return f"target {lat_deg}, {lon_deg} is not a position"
        if speed_mps is not None and (reason := self._speed_refusal(speed_mps, 0.0)):
            return reason
        north, east, _ = machine.navigator.frame.to_ned(lat_deg, lon_deg)
        return machine.guided_goto(self.nav(), north, east, speed_mps)

    def set_guided_heading(self, yaw_rad: float, speed_mps: float) -> str | None:
        machine = self._need_machine()
        if isinstance(machine, str):
            return machine
        if reason := self._speed_refusal(speed_mps, 0.0):
            return reason
        return machine.guided_heading(yaw_rad, speed_mps)

    def change_speed(self, speed_mps: float) -> str | None:
        machine = self._need_machine()
        if isinstance(machine, str):
            return machine
        if reason := self._speed_refusal(speed_mps, None):
            return reason
        machine.navigator.set_speed(speed_mps)
        return None

    def _speed_refusal(self, speed_mps: float, lowest: float | None) -> str | None:
        """Why a commanded speed cannot be flown: WP_SPEED's range bounds every speed.

        `lowest` is the smallest allowed (inclusive), None for strictly above zero.
        """
        hi = self.params.spec("WP_SPEED").hi
        low_ok = speed_mps > 0.0 if lowest is None else speed_mps >= lowest
        if not (math.isfinite(speed_mps) and low_ok and speed_mps <= hi):
            opening = "(0" if lowest is None else f"[{lowest:g}"
            return f"speed {speed_mps:g} m/s outside {opening}, {hi:g}]"
        return None

    def set_home(self, lat_deg: float | None, lon_deg: float | None) -> str | None:
        machine = self._need_machine()
        if isinstance(machine, str):
            return machine
        frame = machine.navigator.frame
        if lat_deg is None or lon_deg is None:
            position = self.estimator.position_geodetic()
            if position is None:
                return "no position estimate to set home at"
            lat_deg, lon_deg = position
        if not (-90.0 <= lat_deg <= 90.0 and -180.0 <= lon_deg <= 180.0):
            return f"home {lat_deg}, {lon_deg} is not a position"
        north, east, _ = frame.to_ned(lat_deg, lon_deg)
        machine.navigator.set_home(north, east)
        self.home = (lat_deg, lon_deg)
        self.say(SEVERITY_INFO, f"Home set at {lat_deg:.7f}, {lon_deg:.7f}")
        return None

    def set_mission_current(self, seq: int) -> str | None:
        machine = self._need_machine()
        if isinstance(machine, str):
            return machine
        nav = self.nav()
        if nav is None:
            return "no position estimate"
        reason = machine.navigator.set_current(seq, nav)
        if reason is None:
            self._mission_current = seq
        return reason

    def set_mission(self, items: list[MissionItem]) -> None:
        """Store a checked mission. Replaced while AUTO flies the old one, the boat carries on
        at the same item number in the new one (ArduPilot keeps its current index
        too), and says so; it never stops silently."""
        seq = self._seq_flown()
        self._mission = list(items)
        self._mission_current = 1 if len(items) > 1 else 0
        if self.machine is None:
            return
        self.machine.set_mission(self._mission)
        if seq is not None:
            self._carry_on(self.machine, seq)

    def _seq_flown(self) -> int | None:
        """The item AUTO is flying now, or None when no mission is being flown."""
        machine = self.machine
        if machine is None or machine.mode != AUTO or machine.navigator.task is not Task.MISSION:
            return None
        mission = machine.navigator.mission
        return None if mission is None or mission.done else mission.current_seq

    def _carry_on(self, machine: ModeMachine, seq: int) -> None:
        """AUTO after its mission was replaced: continue at item `seq` of the new one."""
        navigator = machine.navigator
        nav = self.nav()
        last = len(self._mission) - 1
        if nav is None or not nav.healthy:
            machine.set_mode(HOLD, nav)
            self.say(SEVERITY_WARNING, "Mission replaced in AUTO: no position to go on from, HOLD")
            return
        refused = navigator.start_mission(nav, seq)
        mission = navigator.mission
        if refused is None and mission is not None and not mission.done:
            self._mission_current = mission.current_seq
            text = f"Mission replaced in AUTO: continuing at item {mission.current_seq} of {last}"
            self.say(SEVERITY_NOTICE, text)
            return
        # Nothing left to fly from there: done, as a completed mission is, where the boat is.
        if self.params["MIS_DONE_BEHAVE"]:
            navigator.loiter_at(nav.north_m, nav.east_m)
            action = "loitering here"
        else:
            navigator.hold()
            action = "holding"
        text = f"Mission replaced in AUTO: nothing to fly from item {seq} of {last}, {action}"
        self.say(SEVERITY_NOTICE, text)

    def note_gcs_heartbeat(self, now: float) -> None:
        """The ground station was heard at `now` seconds of the vehicle clock (GcsServer's)."""
        self.failsafes.note_gcs_heartbeat(round(now * 1e6), self._wall_s)

    def set_wall_time(self, wall_s: float | None) -> None:
        """The host's monotonic clock now, for the ground-station failsafe outside lockstep
        (autopilot/failsafe.py); a host in lockstep never calls it."""
        self._wall_s = wall_s

    def rc_override(self, channels: tuple[int | None, ...]) -> None:
        """RC_CHANNELS_OVERRIDE's channels 1..8, checked: a pulse width, None (leave as it
        is) or 0 (release)."""
        self.rc.update(channels, self._time_usec)

    def manual_control(self, x: float, y: float, z: float, r: float, buttons: int) -> None:
        if self.machine is not None:
            self.machine.manual_control(
                ManualInput(self._time_usec, x * 1000.0, y * 1000.0, z * 1000.0, r * 1000.0)
            )

    def reboot(self) -> str | None:
        """A soft reboot: the estimate, home, modes and failsafes start again from nothing.

        The mission and the parameters stay, as they would in a flight controller's
        storage; the link and its logs go on.
        """
        if self.machine is not None and self.machine.armed:
            return "disarm before rebooting"
        self.estimator = Estimator(self._estimator_config)
        self.sensors = SensorWatch()
        self.failsafes = Failsafes(self.params)
        self.battery = BatteryWatch()
        if self.machine is not None:
            self.machine.controllers.close()
        self.machine = None
        self.home = None
        self._gps = None
        self._rpm = None
        self._bad_seen = {}
        self.say(SEVERITY_NOTICE, "Rebooting: estimator, home and modes start again")
        return None

    def snapshot(self) -> VehicleSnapshot:
        now = self._time_usec
        est = self.estimator
        health = est.health(now)
        nav = self.nav()
        machine = self.machine
        armed = machine.armed if machine is not None else False
        mode = machine.mode if machine is not None else HOLD
        position = est.position_geodetic()
        lat, lon = position if position is not None else (math.nan, math.nan)
        gps = self._gps
        cmd = self.command
        critical = any(self.failsafes.active.values())
        status = (
            MAV_STATE_CRITICAL if critical else MAV_STATE_ACTIVE if armed else MAV_STATE_STANDBY
        )
        vn = nav.vel_north_mps if nav is not None else 0.0
        ve = nav.vel_east_mps if nav is not None else 0.0
        yaw = nav.yaw_rad if nav is not None else 0.0
        ground_speed = math.hypot(vn, ve)
        along_bow = vn * math.cos(yaw) + ve * math.sin(yaw)
        prearm_ok = machine is not None and (
            not self.params["ARMING_CHECK"] or self._arming_refusal_now(machine, nav) is None
        )
        battery = self.battery.reading(now)
        battery_level = self.failsafes.battery_level
        charge_state = (
            CHARGE_STATE_CRITICAL if battery_level == BATTERY_CRITICAL
            else CHARGE_STATE_LOW if battery_level == BATTERY_LOW
            else CHARGE_STATE_OK if battery is not None else 0
        )  # fmt: skip
        mission = machine.navigator.mission if machine is not None else None
        return VehicleSnapshot(
            time_boot_ms=now // 1000,
            armed=armed,
            custom_mode=mode,
            system_status=status,
            lat_deg=lat,
            lon_deg=lon,
            home_lat_deg=self.home[0] if self.home else None,
            home_lon_deg=self.home[1] if self.home else None,
            vel_north_mps=vn,
            vel_east_mps=ve,
            yaw_rad=yaw,
            yaw_rate_radps=nav.yaw_rate_radps if nav is not None else 0.0,
            water_speed_mps=along_bow,
            ground_speed_mps=ground_speed,
            throttle=cmd.throttle,
            nozzle=cmd.nozzle,
            bucket=cmd.bucket,
            servo_us=self.servo_us(cmd),
            gyro_healthy=health.imu_healthy,
            accel_healthy=health.imu_healthy,
            mag_healthy=health.mag_healthy,
            gps_healthy=health.gps_healthy,
            attitude_healthy=health.heading_healthy,
            position_healthy=health.position_healthy,
            prearm_ok=prearm_ok,
            velocity_variance=health.velocity_variance,
            pos_horiz_variance=health.pos_horiz_variance,
            compass_variance=health.compass_variance,
            gps_time_usec=gps.time_usec if gps else 0,
            gps_fix_type=gps.fix_type if gps else 0,
            gps_lat_deg=gps.lat_deg if gps else math.nan,
            gps_lon_deg=gps.lon_deg if gps else math.nan,
            gps_alt_m=gps.alt_m if gps else 0.0,
            gps_eph_m=gps.eph_m if gps else math.nan,
            gps_epv_m=gps.epv_m if gps else math.nan,
            gps_speed_mps=math.hypot(gps.vel_north_mps, gps.vel_east_mps) if gps else math.nan,
            gps_course_rad=math.atan2(gps.vel_east_mps, gps.vel_north_mps) if gps else math.nan,
            gps_satellites=gps.satellites if gps else -1,
            mission_current=self._mission_current,
            mission_count=len(self._mission),
            load_permille=0,
            battery_voltage_v=battery.voltage_v if battery is not None else math.nan,
            battery_current_a=battery.current_a if battery is not None else math.nan,
            battery_remaining_pct=remaining_pct(battery, self.params["BATT_CAPACITY"]),
            battery_consumed_mah=battery.consumed_mah if battery is not None else math.nan,
            battery_present=self.battery.monitor is not None or bool(self.battery.escs),
            battery_healthy=battery is not None and battery_level == 0,
            battery_charge_state=charge_state,
            escs=tuple(self.battery.fresh_escs(now)),
            mission_done=mission is not None and mission.done,
            nav=self._nav_report(machine, nav),
            pid_mask=int(self.params["GCS_PID_MASK"]),
            pid_speed=self._loop_terms(machine, "speed"),
            pid_heading=self._loop_terms(machine, "heading"),
        )

    def _nav_report(self, machine: ModeMachine | None, nav: NavState | None) -> NavReport | None:
        """What NAV_CONTROLLER_OUTPUT and POSITION_TARGET_GLOBAL_INT show, while guidance
        follows a leg or holds a target point (and the boat is armed to follow it)."""
        output = self.output
        if machine is None or nav is None or not machine.armed or output is None:
            return None
        guidance = output.guidance
        if guidance is None or guidance.target_ne is None or output.setpoint is None:
            return None
        north, east = guidance.target_ne
        lat, lon, _ = machine.navigator.frame.to_geodetic(north, east)
        setpoint = output.setpoint
        desired = setpoint.yaw_rad
        terms = machine.controllers.speed_terms
        return NavReport(
            nav_bearing_rad=desired if desired is not None else nav.yaw_rad,
            target_bearing_rad=math.atan2(east - nav.east_m, north - nav.north_m),
            wp_distance_m=guidance.distance_m if guidance.distance_m is not None else math.nan,
            cross_track_m=guidance.cross_track_m if guidance.cross_track_m is not None else 0.0,
            speed_error_mps=terms.desired - terms.achieved,
            target_lat_deg=lat,
            target_lon_deg=lon,
        )

    def _loop_terms(self, machine: ModeMachine | None, loop: str) -> LoopTerms | None:
        """The loop's last step while it runs (armed, automatic, not idle), for PID_TUNING."""
        output = self.output
        if machine is None or not machine.armed or output is None or output.setpoint is None:
            return None
        if output.setpoint.idle:
            return None
        if loop == "speed":
            return machine.controllers.speed_terms
        steering = output.setpoint.yaw_rad is not None
        return machine.controllers.heading_terms if steering else None

    def _arming_refusal_now(self, machine: ModeMachine, nav: NavState | None) -> str | None:
        return arming_refusal(
            self.params,
            nav,
            self.sensors,
            machine.mode,
            self._time_usec,
            self.estimator.innovations_ok_s(self._time_usec),
        )

    @staticmethod
    def servo_us(cmd: ActuatorCommand) -> tuple[int, ...]:
        """Channels 1..3 as a flight controller would drive them (autopilot/servo_channels.py)."""
        return servo_us(cmd.throttle, cmd.nozzle, cmd.bucket)
