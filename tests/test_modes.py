"""Modes and arming: refusals with reasons, MANUAL mapping, bumpless hand-over, arming checks."""

from __future__ import annotations

import math

import pytest

from autopilot.arming import SensorWatch, arming_refusal, request_arm
from autopilot.guidance import Task
from autopilot.mission_items import NAV_WAYPOINT, MissionItem
from autopilot.modes import (
    ACRO,
    AUTO,
    GUIDED,
    HOLD,
    LOITER,
    MANUAL,
    RTL,
    SMART_RTL,
    STEERING,
    ManualInput,
    ModeMachine,
)
from autopilot.params import Params
from autopilot.types import NavState
from drivers.geo import LocalFrame
from drivers.samples import GpsFix, ImuSample, MagSample

FRAME = LocalFrame(37.9838, 23.7275)


def nav(healthy: bool = True, n: float = 0.0, e: float = 0.0, speed: float = 0.0) -> NavState:
    return NavState(0, n, e, speed, 0.0, 0.0, 0.0, 0.0, 0.5, 0.01, healthy, True)


def mission() -> list[MissionItem]:
    def wp(seq: int, n: float, e: float) -> MissionItem:
        lat, lon, _ = FRAME.to_geodetic(n, e)
        return MissionItem(seq, NAV_WAYPOINT, 0, 0, 0, 0, 0, lat, lon, 0)

    return [wp(0, 0, 0), wp(1, 50, 0)]


def fresh_sensors(t: int = 1_000_000, fix: int = 3) -> SensorWatch:
    s = SensorWatch()
    s.note_imu(ImuSample(t, (0.0, 0.0, -9.81), (0.0, 0.0, 0.0)))
    s.note_mag(MagSample(t, (0.2, 0.0, 0.4)))
    s.note_gps(GpsFix(t, 37.9838, 23.7275, 0.0, 0.0, 0.0, 0.0, 1.0, 2.0, fix, 10))
    return s


def test_mode_refusals_say_why() -> None:
    m = ModeMachine(Params(), FRAME)
    assert m.set_mode(7, nav()) == "mode 7 unknown"
    assert m.set_mode(AUTO, nav()) == "AUTO needs a mission with a waypoint"
    for mode, name in ((GUIDED, "GUIDED"), (LOITER, "LOITER"), (RTL, "RTL"), (AUTO, "AUTO")):
        assert m.set_mode(mode, nav(healthy=False)) == f"{name} needs a healthy position estimate"
        assert m.set_mode(mode, None) == f"{name} needs a healthy position estimate"
    assert m.mode == HOLD  # unchanged by every refusal
    m.set_mission(mission())
    assert m.set_mode(AUTO, nav()) is None and m.mode == AUTO


def test_modes_set_the_navigator_task() -> None:
    m = ModeMachine(Params(), FRAME)
    m.set_mission(mission())
    expected = {
        LOITER: Task.LOITER,
        GUIDED: Task.LOITER,
        AUTO: Task.MISSION,
        RTL: Task.RTL,
        SMART_RTL: Task.RTL,  # SMART_RTL behaves as RTL
        HOLD: Task.HOLD,
        MANUAL: Task.HOLD,
    }
    for mode, task in expected.items():
        assert m.set_mode(mode, nav(n=10.0)) is None
        assert m.navigator.task is task, mode


def test_disarmed_outputs_are_safe_in_any_mode() -> None:
    m = ModeMachine(Params(), FRAME)
    m.set_mode(MANUAL, None)
    m.manual_control(ManualInput(0, 1000, 500, 0, 0))
    cmd = m.update(nav(), None, 1000).command
    assert (cmd.throttle, cmd.nozzle, cmd.bucket) == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("mode", [MANUAL, ACRO, STEERING])
def test_manual_mapping(mode: int) -> None:
    m = ModeMachine(Params(), FRAME)
    m.set_mode(mode, None)
    m.set_armed(True)
    m.manual_control(ManualInput(0, 500, -300, 0, 0))
    cmd = m.update(None, None, 10_000).command
    assert (cmd.throttle, cmd.nozzle, cmd.bucket) == pytest.approx((0.5, -0.3, 0.0))
    m.manual_control(ManualInput(20_000, -400, 0, 0, 700))  # astern; r steers when y is 0
    cmd = m.update(None, None, 30_000).command
    assert (cmd.throttle, cmd.nozzle, cmd.bucket) == pytest.approx((0.4, 0.7, 1.0))
    m.manual_control(ManualInput(40_000, 0, 0, 600, 0))  # z drives forward when x is 0
    assert m.update(None, None, 50_000).command.throttle == pytest.approx(0.6)
    # The stick goes silent: motor idle after FS_MAN_TIMEOUT.
    cmd = m.update(None, None, 40_000 + int(Params()["FS_MAN_TIMEOUT"] * 1e6) + 1).command
    assert (cmd.throttle, cmd.nozzle, cmd.bucket) == (0.0, 0.0, 0.0)


def test_hold_is_idle_and_auto_takes_over_from_manual_bumplessly() -> None:
    m = ModeMachine(Params(), FRAME)
    m.set_mission(mission())
    m.set_armed(True)
    m.set_mode(MANUAL, None)
    m.manual_control(ManualInput(0, 650, 0, 0, 0))
    assert m.update(nav(speed=1.0), None, 30_000).command.throttle == pytest.approx(0.65)
    assert m.set_mode(AUTO, nav(speed=1.0)) is None
    out = m.update(nav(speed=1.0), None, 60_000)
    assert out.command.throttle == pytest.approx(0.65, abs=0.01)
    assert out.setpoint is not None and out.setpoint.speed_mps > 0.0
    m.set_mode(HOLD, nav())
    cmd = m.update(nav(speed=1.0), None, 90_000).command
    assert (cmd.throttle, cmd.nozzle, cmd.bucket) == (0.0, 0.0, 0.0)


def test_changed_flag_for_heartbeats() -> None:
    m = ModeMachine(Params(), FRAME)
    assert m.take_changed() and not m.take_changed()
    m.set_mode(MANUAL, None)
    assert m.take_changed()
    m.set_mode(MANUAL, None)
    assert not m.take_changed()
    m.set_armed(True)
    assert m.take_changed()


def test_guided_goto_switches_to_guided_and_heading_hold_needs_guided() -> None:
    m = ModeMachine(Params(), FRAME)
    assert m.guided_heading(1.0, 1.0) == "heading hold needs GUIDED"
    assert m.guided_goto(None, 10.0, 10.0) == "GUIDED needs a healthy position estimate"
    assert m.guided_goto(nav(), 10.0, 10.0) is None
    assert m.mode == GUIDED and m.navigator.task is Task.GOTO
    assert m.guided_heading(math.nan, 1.0) == "heading and speed must be finite"
    assert m.guided_heading(4.0, 1.0) is None and m.navigator.task is Task.HEADING


def test_mission_start_goes_to_auto_from_item() -> None:
    m = ModeMachine(Params(), FRAME)
    assert m.mission_start(nav()) == "AUTO needs a mission with a waypoint"
    m.set_mission(mission())
    assert m.mission_start(nav(), 1) is None and m.mode == AUTO


def test_arming_refusals_name_the_first_failing_check() -> None:
    p = Params()
    t = 1_000_000
    assert arming_refusal(p, None, fresh_sensors(), HOLD, t) == "PreArm: no position estimate yet"
    assert arming_refusal(p, nav(False), fresh_sensors(), HOLD, t) == (
        "PreArm: position estimate unhealthy"
    )
    assert arming_refusal(p, nav(), fresh_sensors(fix=1), HOLD, t) == (
        "PreArm: GPS needs a 3D fix (fix type 1)"
    )
    assert (
        arming_refusal(p, nav(), SensorWatch(), HOLD, t)
        == "PreArm: GPS needs a 3D fix (fix type 0)"
    )
    stale = fresh_sensors()
    stale.note_imu(ImuSample(t - 900_000, (0.0, 0.0, -9.81), (0.0, 0.0, 0.0)))
    assert arming_refusal(p, nav(), stale, HOLD, t) == "PreArm: IMU silent for 0.9 s"
    assert arming_refusal(p, nav(), fresh_sensors(), RTL, t) == "PreArm: cannot arm in RTL"
    assert arming_refusal(p, nav(), fresh_sensors(), HOLD, t) is None


def test_request_arm_checks_unless_forced_or_disabled() -> None:
    m = ModeMachine(Params(), FRAME)
    assert request_arm(m, None, SensorWatch(), 0) == "PreArm: no position estimate yet"
    assert not m.armed
    assert request_arm(m, None, SensorWatch(), 0, force=True) is None and m.armed
    m.set_armed(False)
    assert m.params.set("ARMING_CHECK", 0) is None
    assert request_arm(m, None, SensorWatch(), 0) is None and m.armed
