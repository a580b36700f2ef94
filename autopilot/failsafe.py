"""Failsafes: what the vehicle does when a link, a sensor or the control loop fails.

Each failsafe latches: when its cause appears it acts and says so once (a
STATUSTEXT line), when the cause goes away it says so once and clears. Like
ArduPilot, clearing never switches the mode back; the operator does.

- gcs: no heartbeat from the ground station (SYSID_MYGCS; the GCS layer
  decides which heartbeats count) for FS_GCS_TIMEOUT, only after one was seen,
  only while armed and only with FS_GCS_ENABLE on. As in ArduPilot Rover, the
  action comes once the loss has lasted FS_TIMEOUT more, never in RTL, and in
  HOLD only with FS_OPTIONS bit 0 ("Failsafe enabled in Hold mode"):
  FS_GCS_ENABLE 2 carries on in AUTO, otherwise FS_ACTION acts: 0 nothing,
  1 RTL (HOLD if RTL is impossible), 2 HOLD.
  The silence is counted on the vehicle's clock; when the host also gives its
  wall clock (a simulation sped up outside lockstep, where a live ground station
  beats once a wall second while vehicle time runs faster), it is the shorter
  of the two: at 1x they agree and nothing is weakened, at 10x ten vehicle
  seconds between two beats of a live station are one wall second, not a loss.
  In lockstep the host gives none, and the runner's ground station beats on
  vehicle time.
- gps: GPS silent past FS_GPS_TIMEOUT or without a 3D fix: reported only. The
  estimator dead-reckons through an outage and the mission goes on while its
  position stays healthy; a short outage must not stop a mission.
- position: the estimator's position unhealthy (its uncertainty past its
  threshold, or never initialised): HOLD in the modes that need a position.
  Enforced while active, so entering such a mode again falls back to HOLD
  (said each time).
- imu: IMU silent past FS_IMU_TIMEOUT (after it was heard): HOLD in any
  automatic mode; the estimate cannot be trusted.
- mag: magnetometer silent past FS_MAG_TIMEOUT: reported only; the
  estimator coasts on the gyro and reports its own health.
- overrun: FS_OVERRUN_N control ticks in a row overran: safe outputs
  (throttle 0, nozzle 0, bucket 0) and HOLD, until a tick keeps its deadline.
- battery: ArduPilot's two levels, checked only while armed. Low: the voltage
  below BATT_LOW_VOLT for BATT_LOW_TIMER, or the charge left (BATT_CAPACITY less
  the consumed) below BATT_LOW_MAH; BATT_FS_LOW_ACT acts: 0 nothing, 1 RTL (HOLD if
  RTL is impossible), 2 HOLD. Critical: the same with BATT_CRT_VOLT, BATT_CRT_MAH
  and BATT_FS_CRT_ACT. Each level acts once and says why; as in ArduPilot a
  battery failsafe never clears (a pack does not recharge while afloat: its
  voltage comes back as the current falls, which must not undo the action), and
  a level already passed is not acted on again. A reboot starts them afresh.
"""

from __future__ import annotations

import math

from autopilot.arming import GPS_FIX_3D, SensorWatch
from autopilot.battery import BatteryReading
from autopilot.modes import AUTO, HOLD, MANUAL_MODES, POSITION_MODES, RTL, ModeMachine, mode_name
from autopilot.params import (
    BATT_FS_HOLD,
    BATT_FS_RTL,
    FS_ACTION_NOTHING,
    FS_ACTION_RTL,
    FS_GCS_CONTINUE_AUTO,
    FS_GCS_DISABLED,
    FS_OPTION_ACTIVE_IN_HOLD,
    Params,
)
from autopilot.types import NavState
from drivers.samples import ActuatorCommand

FAILSAFES = ("gcs", "gps", "position", "imu", "mag", "overrun", "battery")
BATTERY_LOW = 1
BATTERY_CRITICAL = 2


class Failsafes:
    def __init__(self, params: Params) -> None:
        self._params = params
        self.active: dict[str, bool] = dict.fromkeys(FAILSAFES, False)
        self._gcs_usec: int | None = None
        self._gcs_wall_s: float | None = None
        self._gcs_lost_usec: int | None = None  # when the ground station's loss began
        self._last_time_usec = 0
        self._overruns = 0
        self.battery_level = 0  # 0 none, BATTERY_LOW, BATTERY_CRITICAL: the highest acted on
        self._below_since: dict[str, int] = {}  # "LOW"/"CRT": when the voltage went below

    def note_gcs_heartbeat(self, time_usec: int, wall_s: float | None = None) -> None:
        self._gcs_usec = time_usec
        self._gcs_wall_s = wall_s

    def note_tick(self, overran: bool) -> None:
        """One control tick finished: did it miss its deadline?"""
        self._overruns = self._overruns + 1 if overran else 0

    @property
    def safe_outputs(self) -> bool:
        return self.active["overrun"]

    def apply(self, command: ActuatorCommand) -> ActuatorCommand:
        """The command to send: safe outputs while the overrun failsafe holds."""
        if self.safe_outputs:
            return ActuatorCommand(command.time_usec, 0.0, 0.0, 0.0)
        return command

    def update(
        self,
        machine: ModeMachine,
        nav: NavState | None,
        sensors: SensorWatch,
        time_usec: int,
        wall_s: float | None = None,
        battery: BatteryReading | None = None,
    ) -> list[str]:
        """Check every failsafe, act on the machine, return the messages to send. `wall_s` is
        the host's monotonic clock, given only outside lockstep (see the module's doc)."""
        p = self._params
        out: list[str] = []
        self._last_time_usec = time_usec

        gcs_silent = self._gcs_silent_s(time_usec, wall_s)
        gcs_lost = (
            gcs_silent is not None
            and gcs_silent > p["FS_GCS_TIMEOUT"]
            and p["FS_GCS_ENABLE"] != FS_GCS_DISABLED
        )
        if not gcs_lost:
            self._gcs_lost_usec = None
        elif self._gcs_lost_usec is None:
            self._gcs_lost_usec = time_usec
        if gcs_lost and machine.armed and not self.active["gcs"] and self._gcs_acts(machine):
            self.active["gcs"] = True
            out.append(
                f"Failsafe: GCS lost for {gcs_silent:.1f} s, {self._gcs_action(machine, nav)}"
            )
        elif not gcs_lost and self.active["gcs"]:
            self.active["gcs"] = False
            disabled = p["FS_GCS_ENABLE"] == FS_GCS_DISABLED
            out.append(
                f"Failsafe cleared: {'FS_GCS_ENABLE 0' if disabled else 'GCS heartbeat back'}"
            )

        gps_cause = self._gps_cause(sensors, time_usec)
        if gps_cause is not None and not self.active["gps"]:
            self.active["gps"] = True
            out.append(f"Failsafe: {gps_cause}, dead reckoning")
        elif gps_cause is None and self.active["gps"]:
            self.active["gps"] = False
            out.append("Failsafe cleared: GPS fix back")

        cause = self._position_cause(nav)
        if cause is not None:
            if not self.active["position"]:
                self.active["position"] = True
                action = self._hold_if(machine, nav, machine.mode in POSITION_MODES)
                out.append(
                    f"Failsafe: {cause}, {action or 'no action in ' + mode_name(machine.mode)}"
                )
            elif machine.mode in POSITION_MODES:
                out.append(f"Failsafe: {cause}, {self._hold_if(machine, nav, True)}")
        elif self.active["position"]:
            self.active["position"] = False
            out.append("Failsafe cleared: position estimate back")

        imu_silent = sensors.silent_s("imu", time_usec)
        if imu_silent is not None and imu_silent > p["FS_IMU_TIMEOUT"]:
            if not self.active["imu"]:
                self.active["imu"] = True
                automatic = machine.mode not in MANUAL_MODES
                action = self._hold_if(machine, nav, automatic)
                reason = f"Failsafe: IMU silent for {imu_silent:.2f} s"
                out.append(f"{reason}, {action or 'no action in ' + mode_name(machine.mode)}")
        elif self.active["imu"]:
            self.active["imu"] = False
            out.append("Failsafe cleared: IMU data back")

        mag_silent = sensors.silent_s("mag", time_usec)
        if mag_silent is not None and mag_silent > p["FS_MAG_TIMEOUT"]:
            if not self.active["mag"]:
                self.active["mag"] = True
                out.append(f"Failsafe: compass silent for {mag_silent:.1f} s, heading from gyro")
        elif self.active["mag"]:
            self.active["mag"] = False
            out.append("Failsafe cleared: compass data back")

        if self._overruns >= p["FS_OVERRUN_N"]:
            if not self.active["overrun"]:
                self.active["overrun"] = True
                action = self._hold_if(machine, nav, True) or "HOLD"
                out.append(
                    f"Failsafe: {self._overruns} control ticks overran, safe outputs, {action}"
                )
        elif self.active["overrun"]:
            self.active["overrun"] = False
            out.append("Failsafe cleared: control loop on time")
        out += self._battery(machine, nav, battery, time_usec)
        return out

    def _gcs_silent_s(self, time_usec: int, wall_s: float | None) -> float | None:
        if self._gcs_usec is None:
            return None
        silent = (time_usec - self._gcs_usec) * 1e-6
        if wall_s is not None and self._gcs_wall_s is not None:
            silent = min(silent, wall_s - self._gcs_wall_s)
        return silent

    def _gcs_acts(self, machine: ModeMachine) -> bool:
        """ArduPilot Rover's gate on the action: the loss lasted FS_TIMEOUT, the boat is not
        going home already, and HOLD only with FS_OPTIONS' "Failsafe enabled in Hold mode"."""
        p = self._params
        assert self._gcs_lost_usec is not None
        lasted_s = (self._last_time_usec - self._gcs_lost_usec) * 1e-6
        if lasted_s < p["FS_TIMEOUT"] or machine.mode == RTL:
            return False
        return machine.mode != HOLD or bool(int(p["FS_OPTIONS"]) & FS_OPTION_ACTIVE_IN_HOLD)

    def _battery(
        self, machine: ModeMachine, nav: NavState | None, battery: BatteryReading | None,
        time_usec: int,
    ) -> list[str]:
        """The battery failsafe's two levels (see the module doc); the messages of this tick."""
        p = self._params
        low = self._battery_cause("LOW", battery, time_usec)
        critical = self._battery_cause("CRT", battery, time_usec)
        if not machine.armed:
            return []
        level, cause, key = (
            (BATTERY_CRITICAL, critical, "BATT_FS_CRT_ACT") if critical is not None
            else (BATTERY_LOW, low, "BATT_FS_LOW_ACT")
        )  # fmt: skip
        if cause is None or level <= self.battery_level:
            return []
        self.battery_level = level
        self.active["battery"] = True
        action = int(p[key])
        if action == BATT_FS_RTL:
            done = self._rtl_or_hold(machine, nav)
        elif action == BATT_FS_HOLD:
            done = self._hold_if(machine, nav, True)
        else:
            done = f"no action ({key} {action}), staying in {mode_name(machine.mode)}"
        name = "critical" if level == BATTERY_CRITICAL else "low"
        return [f"Failsafe: battery {name} ({cause}), {done}"]

    def _battery_cause(
        self, level: str, battery: BatteryReading | None, time_usec: int
    ) -> str | None:
        """Why the battery is past `level` ("LOW" or "CRT") now, or None.

        The voltage counts once it has stayed below its threshold for BATT_LOW_TIMER
        (ArduPilot's timer, so a moment of sag under full throttle does not count); the
        charge left counts at once.
        """
        p = self._params
        volts_limit, mah_limit = p[f"BATT_{level}_VOLT"], p[f"BATT_{level}_MAH"]
        timer_s = p["BATT_LOW_TIMER"]
        if battery is None:
            self._below_since.pop(level, None)
            return None
        volts = battery.voltage_v
        if volts_limit > 0.0 and timer_s > 0.0 and volts < volts_limit:
            since = self._below_since.setdefault(level, time_usec)
            if time_usec - since >= timer_s * 1e6:
                return f"{volts:.2f} V < BATT_{level}_VOLT {volts_limit:g} V for {timer_s:g} s"
        else:
            self._below_since.pop(level, None)
        capacity, consumed = p["BATT_CAPACITY"], battery.consumed_mah
        if mah_limit > 0.0 and capacity > 0.0 and not math.isnan(consumed):
            left = capacity - consumed
            if left < mah_limit:
                return f"{left:.0f} mAh left < BATT_{level}_MAH {mah_limit:g} mAh"
        return None
    def _gps_cause(self, sensors: SensorWatch, time_usec: int) -> str | None:
        gps_silent = sensors.silent_s("gps", time_usec)
        if gps_silent is not None and gps_silent > self._params["FS_GPS_TIMEOUT"]:
            return f"GPS silent for {gps_silent:.1f} s"
        if gps_silent is not None and sensors.gps_fix_type < GPS_FIX_3D:
            return f"GPS lost its fix (type {sensors.gps_fix_type})"
        return None

    @staticmethod
    def _position_cause(nav: NavState | None) -> str | None:
        if nav is not None and not nav.position_healthy:
            return f"position estimate unhealthy ({nav.position_std_m:.1f} m)"
        return None

    def _hold_if(self, machine: ModeMachine, nav: NavState | None, condition: bool) -> str:
        """Switch to HOLD when `condition`; what was done, or "" when nothing."""
        if not condition:
            return ""
        if machine.mode == HOLD:
            return "already in HOLD"
        before = mode_name(machine.mode)
        reason = machine.set_mode(HOLD, nav)
        if reason is not None:  # HOLD needs nothing, so this is a bug
            raise RuntimeError(f"failsafe could not enter HOLD: {reason}")
        return f"{before} -> HOLD"

    def _gcs_action(self, machine: ModeMachine, nav: NavState | None) -> str:
        if self._params["FS_GCS_ENABLE"] == FS_GCS_CONTINUE_AUTO and machine.mode == AUTO:
            return "continuing AUTO"
        action = int(self._params["FS_ACTION"])
        if action == FS_ACTION_NOTHING:
            return f"no action (FS_ACTION {action}), staying in {mode_name(machine.mode)}"
        if action == FS_ACTION_RTL:
            return self._rtl_or_hold(machine, nav)
        return self._hold_if(machine, nav, True)

    def _rtl_or_hold(self, machine: ModeMachine, nav: NavState | None) -> str:
        """Switch to RTL, or HOLD when RTL is refused; what was done."""
        if machine.mode == RTL:
            return "already in RTL"
        before = mode_name(machine.mode)
        refused = machine.set_mode(RTL, nav)
        if refused is None:
            return f"{before} -> RTL"
        return f"RTL refused ({refused}), {self._hold_if(machine, nav, True)}"
