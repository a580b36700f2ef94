"""What the ground station is shown, from a real vehicle flying the simulated boat in-process.

The simulator's world makes each frame; the frame goes as bytes through the HIL
source (drivers/hil_link.py) to the control runner and the vehicle; the ground-station
server builds its telemetry from the vehicle's snapshot and a wire packs and parses
every message (tests/test_gcs_support.py). No socket, no process, no clock but the
simulated one: each test is a few simulated minutes in a second or two.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import replace
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav
from test_gcs_support import GcsWire, of_type

from autopilot.config import load_config
from autopilot.gcs import GcsServer
from autopilot.mission_items import NAV_WAYPOINT, MissionItem
from autopilot.mode_numbers import AUTO, GUIDED, HOLD, MANUAL, RTL
from autopilot.params import Params
from autopilot.runner import ControlRunner
from autopilot.vehicle import Vehicle
from drivers.geo import LocalFrame
from drivers.hil_link import HilSink, HilSource
from drivers.links import LoopbackLink
from drivers.mavlink import Encoder
from drivers.samples import ActuatorCommand, EscTelemetry
from drivers.sources import SampleBatch
from sitl.config import BoatConfig, load_boat_config
from sitl.link import FrameEncoder
from sitl.world import Home, World

pytestmark = pytest.mark.timeout(60)
HOME = Home(37.9838, 23.7275, 0.0)
FRAME = LocalFrame(HOME.lat_deg, HOME.lon_deg)
FRAME_USEC = 30_000


class Boat:
    """The simulated world, the HIL source, the runner, the vehicle and one ground station."""

    def __init__(self, boat: BoatConfig | None = None, seed: int = 3, **params: float) -> None:
        config = load_config()
        overrides = {**dict(config.params), "FS_GCS_ENABLE": 0, **params}
        self.params = Params(overrides=overrides)
        self.vehicle = Vehicle(self.params, config.estimator)
        self.runner = ControlRunner(self.vehicle, self.params, lockstep=True)
        link, self._peer = LoopbackLink.pair()
        self.sink = HilSink(link, Encoder(1, 1), lockstep=True)
        self.runner.sinks.append(self.sink)
        self.source = HilSource(link, self.sink)  # type: ignore[arg-type]
        self.world = World(boat if boat is not None else load_boat_config(), HOME, seed=seed)
        self.frames = FrameEncoder(1, 51)
        self.server = GcsServer(self.vehicle, self.params, sysid=1, telemetry_period_s=0.03)
        self.gcs = GcsWire(self.server)
        self.texts: list[str] = []
        self.received: list[tuple[float, Any]] = []  # (vehicle seconds, message)

    @property
    def now(self) -> float:
        return self.world.time_usec * 1e-6

    def fly(self, seconds: float, until: Any = None) -> None:
        """Frames for `seconds` (or until `until()`), answered with the vehicle's command."""
        for _ in range(round(seconds * 1e6 / FRAME_USEC)):
            command = self.sink.current
            frame = self.world.advance(ActuatorCommand(0, command.throttle, command.nozzle,
                                                       command.bucket), FRAME_USEC)
            self.source.on_datagram(self.frames.encode(frame), self.runner)
            self.texts += [m.text for m in self.vehicle.drain_messages()]
            self.received += [(self.now, m) for m in self.gcs.tick(self.now)]
            if until is not None and until():
                return

    def messages(self, name: str, since: float = 0.0) -> list[Any]:
        return [m for t, m in self.received if t >= since and m.get_type() == name]

    def ready(self, mission: Iterable[tuple[float, float]] = ()) -> None:
        """Fly until armable, load a mission (metres from home), arm."""
        self.fly(30.0, until=lambda: self.vehicle.snapshot().prearm_ok)
        assert self.vehicle.snapshot().prearm_ok, self.texts
        points = list(mission)
        if points:
            self.vehicle.set_mission(mission_of(points))
        assert self.vehicle.arm(True, False) is None


def mission_of(points: list[tuple[float, float]]) -> list[MissionItem]:
    items = [MissionItem(0, NAV_WAYPOINT, 0, 0, 0, 0, 0, HOME.lat_deg, HOME.lon_deg, 0)]
    for seq, (north, east) in enumerate(points, start=1):
        lat, lon, _ = FRAME.to_geodetic(north, east)
        items.append(MissionItem(seq, NAV_WAYPOINT, 3, 0, 0, 0, 0, lat, lon, 0))
    return items


# --- the battery -----------------------------------------------------------------------------


def test_battery_status_and_sys_status_carry_the_simulated_packs_values() -> None:
    boat = Boat()
    boat.ready([(80.0, 0.0)])
    assert boat.vehicle.set_mode(AUTO) is None
    boat.fly(40.0)
    pack = boat.world.battery
    status = boat.messages("BATTERY_STATUS")[-1]
    assert status.voltages[0] == pytest.approx(pack.terminal_v * 1000, abs=60)  # mV
    assert status.current_battery == pytest.approx(pack.current_a * 100, abs=30)  # cA
    assert 1.0 < status.current_battery / 100 < 4.0  # amperes at cruise
    drawn_mah = pack.drawn_ah * 1000
    assert status.current_consumed == pytest.approx(drawn_mah, abs=2)
    assert status.battery_remaining == round(100 * (5000 - drawn_mah) / 5000)
    assert status.charge_state == mav.MAV_BATTERY_CHARGE_STATE_OK
    sys_status = boat.messages("SYS_STATUS")[-1]
    bit = mav.MAV_SYS_STATUS_SENSOR_BATTERY
    assert sys_status.onboard_control_sensors_present & bit
    assert sys_status.onboard_control_sensors_health & bit
    assert sys_status.voltage_battery == status.voltages[0]
    assert sys_status.current_battery == status.current_battery
    assert not sys_status.onboard_control_sensors_present & mav.MAV_SYS_STATUS_GEOFENCE


def test_before_any_reading_battery_status_flows_with_every_value_unknown() -> None:
    server = GcsServer(Vehicle(Params(), load_config().estimator), Params(), sysid=1)
    wire = GcsWire(server)
    (status,) = of_type(wire.tick(0.0), "BATTERY_STATUS")
    assert (status.voltages[0], status.current_battery, status.current_consumed) == (
        65535, -1, -1
    )
    assert status.battery_remaining == -1 and status.charge_state == 0
    (sys_status,) = of_type(wire.tick(1.0), "SYS_STATUS")
    assert not sys_status.onboard_control_sensors_present & mav.MAV_SYS_STATUS_SENSOR_BATTERY


def small_pack(capacity_mah: float) -> BoatConfig:
    config = load_boat_config()
    return replace(config, battery=replace(config.battery, capacity_mah=capacity_mah))


def test_the_low_battery_failsafe_turns_home_once_and_says_why() -> None:
    boat = Boat(small_pack(40.0), BATT_CAPACITY=40, BATT_LOW_MAH=25, BATT_CRT_MAH=5,
                BATT_LOW_VOLT=0, RTL_DONE_BEHAVE=0)
    boat.ready([(300.0, 0.0)])
    assert boat.vehicle.set_mode(AUTO) is None
    boat.fly(120.0, until=lambda: boat.vehicle.snapshot().custom_mode != AUTO)
    snapshot = boat.vehicle.snapshot()
    assert snapshot.custom_mode == RTL
    failsafe = [t for t in boat.texts if t.startswith("Failsafe: battery")]
    assert len(failsafe) == 1 and "BATT_LOW_MAH 25" in failsafe[0], boat.texts
    assert failsafe[0].endswith("AUTO -> RTL")
    assert 24.0 <= 40 - snapshot.battery_consumed_mah < 25.0  # turned as it crossed 25 mAh left
    out = boat.world.state.north_m
    boat.fly(200.0, until=lambda: any(t.startswith("Reached home") for t in boat.texts))
    assert "Reached home, holding" in boat.texts
    assert math.hypot(boat.world.state.north_m, boat.world.state.east_m) < 5.0
    assert out > 20.0
    assert sum(t.startswith("Failsafe: battery") for t in boat.texts) == 1  # said once
    status = boat.messages("BATTERY_STATUS")[-1]
    assert status.charge_state == mav.MAV_BATTERY_CHARGE_STATE_LOW
    health = boat.messages("SYS_STATUS")[-1].onboard_control_sensors_health
    assert not health & mav.MAV_SYS_STATUS_SENSOR_BATTERY  # a battery failsafe is not healthy


def test_the_critical_level_holds_after_the_low_one_and_neither_acts_disarmed() -> None:
    boat = Boat(small_pack(30.0), BATT_CAPACITY=30, BATT_LOW_MAH=20, BATT_CRT_MAH=12,
                BATT_LOW_VOLT=0, BATT_CRT_VOLT=0, BATT_FS_LOW_ACT=1, BATT_FS_CRT_ACT=2)
    boat.ready([(400.0, 0.0)])
    assert boat.vehicle.set_mode(AUTO) is None
    boat.fly(300.0, until=lambda: boat.vehicle.snapshot().custom_mode == HOLD)
    boat.fly(1.2)  # the next BATTERY_STATUS (1 Hz)
    battery = [t for t in boat.texts if t.startswith("Failsafe: battery")]
    assert [t.split(" (")[0] for t in battery] == [
        "Failsafe: battery low", "Failsafe: battery critical"
    ]
    assert battery[1].endswith("RTL -> HOLD")
    assert boat.messages("BATTERY_STATUS")[-1].charge_state == (
        mav.MAV_BATTERY_CHARGE_STATE_CRITICAL
    )
    # Disarmed nothing is checked; a pack past both levels is not acted on again.
    boat.vehicle.arm(False, False)
    boat.fly(5.0)
    assert sum(t.startswith("Failsafe: battery") for t in boat.texts) == 2


def test_a_low_voltage_counts_only_after_batt_low_timer() -> None:
    # A soft pack sags under full throttle; the voltage failsafe waits BATT_LOW_TIMER.
    config = load_boat_config()
    soft = replace(config, battery=replace(config.battery, internal_resistance_ohm=0.4))
    boat = Boat(soft, BATT_LOW_VOLT=12.0, BATT_LOW_TIMER=5, BATT_LOW_MAH=0, BATT_CRT_VOLT=0,
                BATT_CRT_MAH=0, BATT_FS_LOW_ACT=2, WP_SPEED=2.5)
    boat.ready([(300.0, 0.0)])
    assert boat.vehicle.set_mode(AUTO) is None
    below: list[float] = []

    def low() -> bool:
        if boat.vehicle.snapshot().battery_voltage_v < 12.0:
            below.append(boat.now)
        return boat.vehicle.snapshot().custom_mode == HOLD

    boat.fly(60.0, until=low)
    (text,) = [t for t in boat.texts if t.startswith("Failsafe: battery")]
    assert "< BATT_LOW_VOLT 12 V for 5 s" in text and text.endswith("AUTO -> HOLD")
    assert boat.now - below[0] >= 5.0 - 0.1  # not before the timer ran out


def test_bad_battery_and_esc_samples_are_refused_counted_and_said_once() -> None:
    boat = Boat()
    vehicle = boat.vehicle
    for sample in (
        SampleBatch("hil", [_battery(0, math.nan)]),
        SampleBatch("hil", [_battery(0, -3.0)]),
        SampleBatch("can", [EscTelemetry(0, 0, math.inf, 12.0, 1.0, 30.0)]),
        SampleBatch("can", [EscTelemetry(0, 9, 100.0, 12.0, 1.0, 30.0)]),
    ):
        boat.runner.deliver(sample)
    assert vehicle.rejected == {"battery": 2, "esc": 2}
    said = [m.text for m in vehicle.drain_messages()]
    assert said == [
        "Battery sample rejected: battery voltage nan V refused",
        "Esc sample rejected: ESC 0: non-finite telemetry (inf, 12.0, 1.0) refused",
    ]
    assert vehicle.snapshot().battery_present is False


def _battery(t: int, volts: float) -> Any:
    from drivers.samples import BatterySample

    return BatterySample(t, volts, 1.0, 0.0)


# --- ESC telemetry ---------------------------------------------------------------------------


def test_esc_telemetry_is_shown_and_stands_in_for_a_missing_battery_monitor() -> None:
    boat = Boat()
    server, wire = boat.server, boat.gcs
    for k in range(1, 21):  # 2 s of two ESCs at 10 Hz, drawing 1.5 A and 2.5 A
        t = k * 100_000
        boat.runner.advance_to(t)  # a source that does not drive the clock: the clock moves
        boat.runner.deliver(SampleBatch("can", [
            EscTelemetry(t, 0, 9000.0, 12.2, 1.5, 41.0), EscTelemetry(t, 1, 9100.0, 12.0, 2.5,
                                                                        math.nan),
        ]))  # fmt: skip
    (esc,) = of_type(wire.tick(2.0), "ESC_TELEMETRY_1_TO_4")
    assert list(esc.rpm) == [9000, 9100, 0, 0]
    assert list(esc.voltage) == [1220, 1200, 0, 0] and list(esc.current) == [150, 250, 0, 0]
    assert list(esc.temperature) == [41, 0, 0, 0]  # an ESC that does not say: 0
    assert list(esc.count) == [20, 20, 0, 0]
    assert esc.totalcurrent[0] == round(1.5 * 1.9 / 3.6)  # mAh over the 1.9 s between reports
    (status,) = of_type(server.tick(3.0)[wire.link], "BATTERY_STATUS")
    assert status.voltages[0] == 12100 and status.current_battery == 400  # mean, sum
    # A battery monitor, once it reports, is the battery.
    boat.runner.advance_to(2_100_000)
    boat.runner.deliver(SampleBatch("hil", [_battery(2_100_000, 11.8)]))
    (status,) = of_type(server.tick(4.0)[wire.link], "BATTERY_STATUS")
    assert status.voltages[0] == 11800


def test_no_esc_telemetry_message_before_an_esc_reports() -> None:
    boat = Boat()
    boat.fly(3.0)
    assert boat.messages("ESC_TELEMETRY_1_TO_4") == []


# --- navigation, targets, tuning and the mission ---------------------------------------------


def test_nav_controller_output_follows_the_leg_and_stops_without_one() -> None:
    boat = Boat()
    boat.ready([(60.0, 20.0)])
    start = boat.now
    assert boat.messages("NAV_CONTROLLER_OUTPUT") == []  # disarmed in HOLD: nothing followed
    assert boat.vehicle.set_mode(AUTO) is None
    boat.fly(20.0)
    outs = boat.messages("NAV_CONTROLLER_OUTPUT", start)
    assert len(outs) == pytest.approx(2 * 20, abs=2)  # 2 Hz
    target = math.degrees(math.atan2(20.0, 60.0))
    last = outs[-1]
    assert abs(last.target_bearing - target) < 8
    state = boat.world.state
    assert last.wp_dist == pytest.approx(math.hypot(60 - state.north_m, 20 - state.east_m), abs=3)
    dists = [m.wp_dist for m in outs]
    assert dists[-1] < dists[5]
    leg_cross = (state.east_m * 60.0 - state.north_m * 20.0) / math.hypot(60.0, 20.0)
    assert last.xtrack_error == pytest.approx(leg_cross, abs=1.5)
    assert abs(last.nav_bearing - target) < 25
    assert boat.messages("POSITION_TARGET_GLOBAL_INT") == []  # not in GUIDED
    boat.vehicle.set_mode(MANUAL)
    after = boat.now
    boat.fly(3.0)
    assert boat.messages("NAV_CONTROLLER_OUTPUT", after + 0.1) == []


def test_guided_shows_its_target_and_says_when_it_gets_there() -> None:
    boat = Boat()
    boat.ready()
    lat, lon, _ = FRAME.to_geodetic(30.0, -10.0)
    assert boat.vehicle.reposition(lat, lon, None) is None
    boat.fly(60.0, until=lambda: "Reached destination" in boat.texts)
    assert "Reached destination" in boat.texts
    state = boat.world.state
    assert math.hypot(state.north_m - 30.0, state.east_m + 10.0) < 3.0
    targets = boat.messages("POSITION_TARGET_GLOBAL_INT")
    assert targets and (targets[-1].lat_int, targets[-1].lon_int) == (
        round(lat * 1e7), round(lon * 1e7)
    )
    assert targets[-1].coordinate_frame == mav.MAV_FRAME_GLOBAL
    assert targets[-1].type_mask & mav.POSITION_TARGET_TYPEMASK_VX_IGNORE
    # RTL from there: "Reached home" when it arrives, then loitering (RTL_DONE_BEHAVE 1).
    assert boat.vehicle.set_mode(RTL) is None
    boat.fly(60.0, until=lambda: any(t.startswith("Reached home") for t in boat.texts))
    assert "Reached home, loitering" in boat.texts
    assert boat.texts.count("Reached destination") == 1


def test_pid_tuning_reports_the_loops_gcs_pid_mask_selects() -> None:
    boat = Boat()
    boat.ready([(80.0, 0.0)])
    assert boat.vehicle.set_mode(AUTO) is None
    boat.fly(10.0)
    assert boat.messages("PID_TUNING") == []  # GCS_PID_MASK 0
    boat.params.set("GCS_PID_MASK", 1)
    since = boat.now
    boat.fly(2.0)
    tunings = boat.messages("PID_TUNING", since)
    assert {m.axis for m in tunings} == {mav.PID_TUNING_STEER}
    assert len(tunings) == pytest.approx(20, abs=2)  # 10 Hz
    boat.params.set("GCS_PID_MASK", 3)
    since = boat.now
    boat.fly(1.0)
    last = {m.axis: m for m in boat.messages("PID_TUNING", since)}
    steer, speed = last[mav.PID_TUNING_STEER], last[mav.PID_TUNING_ACCZ]
    terms = boat.vehicle.machine.controllers  # type: ignore[union-attr]
    h, s = terms.heading_terms, terms.speed_terms
    assert steer.achieved == pytest.approx(math.degrees(h.achieved), abs=1.0)
    assert steer.desired == pytest.approx(math.degrees(h.desired), abs=1.0)
    for sent, term in ((speed.desired, s.desired), (speed.FF, s.ff), (speed.P, s.p),
                       (speed.I, s.i)):  # fmt: skip
        assert abs(sent - term) < 0.05
    assert abs(steer.P + steer.I + steer.D + steer.FF - h.output) < 0.2


def test_mission_current_says_the_missions_state() -> None:
    boat = Boat()
    boat.ready([(20.0, 0.0), (20.0, 20.0)])

    def state() -> tuple[int, int, int, int]:
        boat.fly(1.2)
        m = boat.messages("MISSION_CURRENT")[-1]
        return m.seq, m.total, m.mission_state, m.mission_mode

    assert state() == (1, 2, mav.MISSION_STATE_NOT_STARTED, 2)
    assert boat.vehicle.set_mode(AUTO) is None
    assert state() == (1, 2, mav.MISSION_STATE_ACTIVE, 1)
    boat.fly(60.0, until=lambda: boat.vehicle.snapshot().mission_current == 2)
    assert boat.vehicle.set_mode(HOLD) is None
    assert state() == (2, 2, mav.MISSION_STATE_PAUSED, 2)
    assert boat.vehicle.set_mode(AUTO) is None
    boat.fly(60.0, until=lambda: "Mission complete" in boat.texts)
    assert state()[2:] == (mav.MISSION_STATE_COMPLETE, 1)
    assert "Reached waypoint #2" in boat.texts  # the mission's sequence, item 0 home
    boat.vehicle.set_mission([])
    assert state()[1:3] == (65535, mav.MISSION_STATE_NO_MISSION)


def test_guided_target_and_loops_of_a_disarmed_boat_are_not_shown() -> None:
    boat = Boat(GCS_PID_MASK=3)
    boat.fly(30.0, until=lambda: boat.vehicle.snapshot().prearm_ok)
    assert boat.vehicle.set_mode(GUIDED) is None
    boat.fly(3.0)
    assert boat.messages("PID_TUNING") == boat.messages("POSITION_TARGET_GLOBAL_INT") == []
