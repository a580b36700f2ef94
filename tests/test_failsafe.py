"""Failsafes: each one's trigger, action, single message and clearing (without switching back)."""

from __future__ import annotations

import pytest

from autopilot.arming import SensorWatch
from autopilot.failsafe import Failsafes
from autopilot.mission_items import NAV_WAYPOINT, MissionItem
from autopilot.modes import AUTO, HOLD, LOITER, MANUAL, RTL, ModeMachine
from autopilot.params import Params
from autopilot.types import NavState
from drivers.geo import LocalFrame
from drivers.samples import ActuatorCommand, GpsFix, ImuSample, MagSample

FRAME = LocalFrame(37.9838, 23.7275)
S = 1_000_000


def nav(healthy: bool = True) -> NavState:
    return NavState(0, 5.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.01, healthy, True)


class Rig:
    """A mode machine, its failsafes and sensors that stay fresh unless told otherwise."""

    def __init__(self, mode: int = AUTO, **overrides: float) -> None:
        self.params = Params(overrides=overrides)
        self.machine = ModeMachine(self.params, FRAME)
        lat, lon, _ = FRAME.to_geodetic(50.0, 0.0)
        self.machine.set_mission(
            [
                MissionItem(0, NAV_WAYPOINT, 0, 0, 0, 0, 0, FRAME.lat0_deg, FRAME.lon0_deg, 0),
                MissionItem(1, NAV_WAYPOINT, 0, 0, 0, 0, 0, lat, lon, 0),
            ]
        )
        assert self.machine.set_mode(mode, nav()) is None
        self.machine.set_armed(True)
        self.fs = Failsafes(self.params)
        self.sensors = SensorWatch()
        self.silent: set[str] = set()
        self.fix = 3

    def tick(self, t: int, navstate: NavState | None = None) -> list[str]:
        if "imu" not in self.silent:
            self.sensors.note_imu(ImuSample(t, (0.0, 0.0, -9.81), (0.0, 0.0, 0.0)))
        if "mag" not in self.silent:
            self.sensors.note_mag(MagSample(t, (0.2, 0.0, 0.4)))
        if "gps" not in self.silent:
            self.sensors.note_gps(GpsFix(t, 0.0, 0.0, 0.0, 0, 0, 0, 1.0, 1.0, self.fix, 9))
        return self.fs.update(
            self.machine, nav() if navstate is None else navstate, self.sensors, t
        )


def test_gcs_loss_needs_a_gcs_seen_and_the_boat_armed() -> None:
    rig = Rig()
    assert rig.tick(100 * S) == []  # never saw a GCS
    rig.machine.set_armed(False)
    rig.fs.note_gcs_heartbeat(100 * S)
    assert rig.tick(110 * S) == []  # disarmed
    assert rig.machine.mode == AUTO


def test_gcs_loss_holds_once_and_clears_without_switching_back() -> None:
    rig = Rig()
    rig.fs.note_gcs_heartbeat(S)
    assert rig.tick(5 * S) == []  # 4 s < FS_GCS_TIMEOUT 5 s
    assert rig.tick(6 * S + 100_000) == []  # lost, for less than FS_TIMEOUT (1.5 s) yet
    msgs = rig.tick(7 * S + 600_000)
    assert msgs == ["Failsafe: GCS lost for 6.6 s, AUTO -> HOLD"]
    assert rig.machine.mode == HOLD
    assert rig.tick(8 * S) == []  # said once
    rig.fs.note_gcs_heartbeat(8 * S)
    assert rig.tick(8 * S) == ["Failsafe cleared: GCS heartbeat back"]
    assert rig.machine.mode == HOLD and not rig.fs.active["gcs"]


def lost(rig: Rig, first_s: float = 6.0) -> list[str]:
    """The ground station silent since 0: the loss seen at `first_s`, then FS_TIMEOUT later."""
    rig.fs.note_gcs_heartbeat(0)
    assert rig.tick(round(first_s * S)) == []
    return rig.tick(round((first_s + rig.params["FS_TIMEOUT"]) * S))


def test_gcs_loss_rtl_and_continue_actions() -> None:
    rig = Rig(FS_ACTION=1)
    assert lost(rig) == ["Failsafe: GCS lost for 7.5 s, AUTO -> RTL"]
    assert rig.machine.mode == RTL
    rig = Rig(FS_GCS_ENABLE=2)
    assert lost(rig) == ["Failsafe: GCS lost for 7.5 s, continuing AUTO"]
    assert rig.machine.mode == AUTO
    rig = Rig(LOITER, FS_GCS_ENABLE=2)  # outside AUTO, FS_ACTION (2 Hold) acts
    assert lost(rig) == ["Failsafe: GCS lost for 7.5 s, LOITER -> HOLD"]


def test_gcs_loss_with_action_nothing_or_the_failsafe_disabled() -> None:
    # ArduPilot Rover's numbers: FS_ACTION 0 is "Nothing", 2 is "Hold" (the default).
    rig = Rig(FS_ACTION=0)
    assert lost(rig) == ["Failsafe: GCS lost for 7.5 s, no action (FS_ACTION 0), staying in AUTO"]
    assert rig.machine.mode == AUTO
    rig = Rig(FS_GCS_ENABLE=0)
    rig.fs.note_gcs_heartbeat(0)
    assert rig.tick(60 * S) == []
    assert rig.machine.mode == AUTO and not rig.fs.active["gcs"]


def test_gcs_loss_waits_fs_timeout_and_spares_hold_and_rtl_as_rover_does() -> None:
    rig = Rig(FS_ACTION=1, FS_TIMEOUT=4.0)
    rig.fs.note_gcs_heartbeat(0)
    assert rig.tick(6 * S) == [] and rig.tick(9 * S + 900_000) == []  # 3.9 s < FS_TIMEOUT
    assert rig.tick(10 * S) == ["Failsafe: GCS lost for 10.0 s, AUTO -> RTL"]
    rig = Rig(HOLD, FS_ACTION=1)  # FS_OPTIONS 0: no failsafe in HOLD (Rover's default)
    assert lost(rig) == [] and rig.tick(60 * S) == []
    assert rig.machine.mode == HOLD and not rig.fs.active["gcs"]
    rig = Rig(HOLD, FS_ACTION=1, FS_OPTIONS=1)  # "Failsafe enabled in Hold mode"
    assert lost(rig) == ["Failsafe: GCS lost for 7.5 s, HOLD -> RTL"]
    rig = Rig(RTL, FS_ACTION=2)  # already going home: RTL is not interrupted
    assert lost(rig) == [] and rig.machine.mode == RTL


def test_gps_loss_is_reported_and_the_mission_dead_reckons() -> None:
    rig = Rig()
    rig.tick(S)
    rig.silent.add("gps")
    assert rig.tick(2 * S) == []
    assert rig.tick(3 * S + 500_000) == ["Failsafe: GPS silent for 2.5 s, dead reckoning"]
    assert rig.machine.mode == AUTO  # a short outage must not stop the mission
    assert rig.tick(4 * S) == []
    rig.silent.discard("gps")
    assert rig.tick(6 * S) == ["Failsafe cleared: GPS fix back"]
    assert rig.machine.mode == AUTO

    manual = Rig(MANUAL)
    manual.fix = 1
    assert manual.tick(S) == ["Failsafe: GPS lost its fix (type 1), dead reckoning"]
    assert manual.machine.mode == MANUAL


def test_unhealthy_position_estimate_holds_in_position_modes_only() -> None:
    rig = Rig(LOITER)
    assert rig.tick(S, nav(healthy=False)) == [
        "Failsafe: position estimate unhealthy (0.5 m), LOITER -> HOLD"
    ]
    assert rig.tick(2 * S, nav(healthy=False)) == []
    # Entering a position mode again while the estimate is bad falls back to HOLD, said each time.
    rig.machine.mode = LOITER
    assert rig.tick(3 * S, nav(healthy=False)) == [
        "Failsafe: position estimate unhealthy (0.5 m), LOITER -> HOLD"
    ]
    assert rig.tick(4 * S, nav()) == ["Failsafe cleared: position estimate back"]
    assert rig.machine.mode == HOLD

    manual = Rig(MANUAL)
    assert manual.tick(S, nav(healthy=False)) == [
        "Failsafe: position estimate unhealthy (0.5 m), no action in MANUAL"
    ]
    assert manual.machine.mode == MANUAL


def test_imu_silence_holds_and_mag_silence_reports() -> None:
    rig = Rig(LOITER)
    rig.tick(S)
    rig.silent.update({"imu", "mag"})
    assert rig.tick(S + 600_000) == ["Failsafe: IMU silent for 0.60 s, LOITER -> HOLD"]
    assert rig.tick(3 * S + 100_000) == ["Failsafe: compass silent for 2.1 s, heading from gyro"]
    assert rig.tick(4 * S) == []
    rig.silent.clear()
    assert rig.tick(5 * S) == [
        "Failsafe cleared: IMU data back",
        "Failsafe cleared: compass data back",
    ]


def test_overrun_failsafe_gives_safe_outputs_until_on_time() -> None:
    rig = Rig(FS_OVERRUN_N=3)
    busy = ActuatorCommand(0, 0.8, 0.5, 1.0)
    for _ in range(2):
        rig.fs.note_tick(True)
    assert rig.tick(S) == [] and rig.fs.apply(busy) == busy
    rig.fs.note_tick(True)
    assert rig.tick(S) == ["Failsafe: 3 control ticks overran, safe outputs, AUTO -> HOLD"]
    assert rig.fs.apply(busy) == ActuatorCommand(0, 0.0, 0.0, 0.0)
    rig.fs.note_tick(True)
    assert rig.tick(S) == []
    rig.fs.note_tick(False)
    assert rig.tick(S) == ["Failsafe cleared: control loop on time"]
    assert rig.fs.apply(busy) == busy and rig.machine.mode == HOLD


@pytest.mark.parametrize("overran", [True, False])
def test_overrun_count_is_consecutive(overran: bool) -> None:
    rig = Rig(FS_OVERRUN_N=2)
    rig.fs.note_tick(True)
    rig.fs.note_tick(overran)
    msgs = rig.fs.update(rig.machine, nav(), rig.sensors, 0)
    assert rig.fs.safe_outputs is overran
    assert bool(msgs) is overran
