"""The vehicle's modes (ArduPilot Rover numbers), armed state, and the per-tick output.

`ModeMachine` owns the mode, the armed flag, the guidance `Navigator` and the
`Controllers`; `update` is one control tick and returns the ActuatorCommand.

Modes:
- MANUAL 0: MANUAL_CONTROL straight through. x -1000..1000 is the motor,
  forward (bucket up) when positive, astern (bucket down, throttle |x|) when
  negative; when x is 0, z 0..1000 drives forward. y -1000..1000 is the
  nozzle (r when y is 0), positive to starboard, not flipped astern (as a jet
  boat's helm). Stick silent for FS_MAN_TIMEOUT: motor idle, nozzle centred.
  A ground station's RC override (RC_CHANNELS_OVERRIDE, autopilot/rc_override.py)
  drives the same way, throttle as x and steering as y, and times out by
  RC_OVERRIDE_TIME; when both come, the newer one drives.
- ACRO 1 and STEERING 3: manual-like, exactly as MANUAL (no rate or speed
  stabilisation on this boat), so ground stations that pick them still drive.
- HOLD 4: motor idle, nozzle centred, bucket up.
- LOITER 5: station keeping where the mode was entered.
- AUTO 10: the mission, resumed at the current item.
- RTL 11 and SMART_RTL 12: SMART_RTL behaves as RTL (straight line home),
  then loiter or hold by RTL_DONE_BEHAVE.
- GUIDED 15: loiter where entered until a go-to target or heading hold arrives.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from autopilot.control.loops import Controllers
from autopilot.guidance import IDLE, GuidanceEvent, GuidanceOutput, Navigator
from autopilot.mission_items import MissionItem
from autopilot.mode_numbers import (
    ACRO,
    AUTO,
    GUIDED,
    HOLD,
    LOITER,
    MANUAL,
    MODE_NAMES,
    RTL,
    SMART_RTL,
    STEERING,
)
from autopilot.params import Params
from autopilot.types import NavState, Setpoint
from drivers.geo import LocalFrame
from drivers.samples import ActuatorCommand

MANUAL_MODES = frozenset({MANUAL, ACRO, STEERING})
POSITION_MODES = frozenset({LOITER, AUTO, RTL, SMART_RTL, GUIDED})
# Arming starts the motor under the mode's control; going home is not a way to start.
ARMABLE_MODES = frozenset({MANUAL, ACRO, STEERING, HOLD, LOITER, AUTO, GUIDED})


def mode_name(mode: int) -> str:
    return MODE_NAMES.get(mode, f"mode {mode}")


@dataclass(frozen=True, slots=True)
class ManualInput:
    """A MANUAL_CONTROL message, decoded: axes in -1000..1000 (z 0..1000)."""

    time_usec: int
    x: float
    y: float
    z: float
    r: float


def manual_command(stick: ManualInput, time_usec: int) -> ActuatorCommand:
    """The MANUAL mapping (see the module doc)."""
    thrust = stick.x / 1000.0 if stick.x != 0.0 else max(0.0, stick.z) / 1000.0
    steer = stick.y if stick.y != 0.0 else stick.r
    throttle = min(1.0, abs(thrust))
    nozzle = max(-1.0, min(1.0, steer / 1000.0))
    return ActuatorCommand(time_usec, throttle, nozzle, 1.0 if thrust < 0.0 else 0.0)


def safe_command(time_usec: int) -> ActuatorCommand:
    return ActuatorCommand(time_usec, 0.0, 0.0, 0.0)


@dataclass(slots=True)  # made every frame: a value, not frozen (drivers/samples.py)
class VehicleOutput:
    command: ActuatorCommand
    setpoint: Setpoint | None  # what the loops were given; None in manual modes or disarmed
    guidance: GuidanceOutput | None
    events: tuple[GuidanceEvent, ...] = ()


class ModeMachine:
    def __init__(self, params: Params, frame: LocalFrame) -> None:
        self.params = params
        self.navigator = Navigator(params, frame)
        self.controllers = Controllers(params)
        self.mode = HOLD
        self.armed = False
        self.changed = True  # mode or arming changed since the shell last looked (heartbeat now)
        self._stick: ManualInput | None = None
        self._rc_stick: ManualInput | None = None
        self._last_command = safe_command(0)

    # --- mode and arming ------------------------------------------------------------

    def mode_refusal(self, mode: int, nav: NavState | None) -> str | None:
        """Why `mode` cannot be entered now, or None."""
        if mode not in MODE_NAMES:
            return f"mode {mode} unknown"
        name = MODE_NAMES[mode]
        if mode in POSITION_MODES and (nav is None or not nav.healthy):
            return f"{name} needs a healthy position estimate"
        if mode == AUTO:
            mission = self.navigator.mission
            if mission is None or not mission.has_nav_items:
                return "AUTO needs a mission with a waypoint"
        return None

    def set_mode(self, mode: int, nav: NavState | None) -> str | None:
        """Enter `mode`; the reason it was refused (the mode stays) or None."""
        reason = self.mode_refusal(mode, nav)
        if reason is not None:
            return reason
        if mode in POSITION_MODES:
            assert nav is not None
        previous = self.mode
        nav_ok = nav if nav is not None and nav.healthy else None
        if mode == HOLD or mode in MANUAL_MODES:
            self.navigator.hold()
        elif mode in (LOITER, GUIDED) and nav_ok is not None:
            self.navigator.loiter_at(nav_ok.north_m, nav_ok.east_m)
        elif mode == AUTO and nav_ok is not None:
            refused = self.navigator.resume_mission(nav_ok)
            if refused is not None:
                return refused
        elif mode in (RTL, SMART_RTL) and nav_ok is not None:
            self.navigator.start_rtl(nav_ok)
        if previous in MANUAL_MODES and mode not in MANUAL_MODES:
            # Automatic control takes over from the stick without a jump.
            self.controllers.reset(self._last_command)
        if mode != previous:
            self.changed = True
        self.mode = mode
        return None

    def set_armed(self, armed: bool) -> None:
        if armed != self.armed:
            self.changed = True
        self.armed = armed
        if not armed:
            self.controllers.reset(None)

    def take_changed(self) -> bool:
        changed, self.changed = self.changed, False
        return changed

    # --- commands from the ground station ----------------------------------------------

    def set_mission(self, items: Sequence[MissionItem]) -> None:
        self.navigator.set_mission(items)

    def manual_control(self, stick: ManualInput) -> None:
        self._stick = stick

    def rc_sticks(self, stick: ManualInput | None) -> None:
        """The RC override's sticks now (None: no live override); the shell's RcOverride
        keeps its channels and their timeout."""
        self._rc_stick = stick

    def _live_stick(self, time_usec: int) -> ManualInput | None:
        """The newer of MANUAL_CONTROL (within FS_MAN_TIMEOUT) and the RC override."""
        stick = self._stick
        if stick is not None and time_usec - stick.time_usec > self.params["FS_MAN_TIMEOUT"] * 1e6:
            stick = None
        rc = self._rc_stick
        if rc is not None and (stick is None or rc.time_usec >= stick.time_usec):
            return rc
        return stick

    def mission_start(self, nav: NavState | None, seq: int = 1) -> str | None:
        """MISSION_START: AUTO from item `seq` (1 = the beginning)."""
        reason = self.mode_refusal(AUTO, nav)
        if reason is not None:
            return reason
        assert nav is not None
        refused = self.navigator.start_mission(nav, seq)
        if refused is not None:
            return refused
        if self.mode in MANUAL_MODES:
            self.controllers.reset(self._last_command)
        self.changed |= self.mode != AUTO
        self.mode = AUTO
        return None

    def guided_goto(
        self, nav: NavState | None, north_m: float, east_m: float, speed: float | None = None
    ) -> str | None:
        """DO_REPOSITION / SET_POSITION_TARGET: switches to GUIDED if needed, then goes there."""
        if self.mode != GUIDED:
            reason = self.set_mode(GUIDED, nav)
            if reason is not None:
                return reason
        assert nav is not None
        self.navigator.goto(nav, north_m, east_m, speed)
        return None

    def guided_heading(self, yaw_rad: float, speed_mps: float) -> str | None:
        if self.mode != GUIDED:
            return "heading hold needs GUIDED"
        if not (math.isfinite(yaw_rad) and math.isfinite(speed_mps)):
            return "heading and speed must be finite"
        self.navigator.hold_heading(math.remainder(yaw_rad, math.tau), speed_mps)
        return None

    # --- the tick ---------------------------------------------------------------------

    def update(self, nav: NavState | None, rpm: float | None, time_usec: int) -> VehicleOutput:
        if not self.armed:
            self.controllers.idle(time_usec)
            return self._out(safe_command(time_usec), None, None)
        if self.mode in MANUAL_MODES:
            stick = self._live_stick(time_usec)
            if stick is None:
                return self._out(safe_command(time_usec), None, None)
            return self._out(manual_command(stick, time_usec), None, None)
        if nav is None:
            self.controllers.idle(time_usec)
            return self._out(safe_command(time_usec), IDLE, None)
        guidance = self.navigator.update(nav, time_usec)
        command = self.controllers.update(nav, guidance.setpoint, rpm, time_usec)
        return self._out(command, guidance.setpoint, guidance)

    def _out(
        self, command: ActuatorCommand, setpoint: Setpoint | None, guidance: GuidanceOutput | None
    ) -> VehicleOutput:
        self._last_command = command
        events = guidance.events if guidance is not None else ()
        return VehicleOutput(command, setpoint, guidance, events)
