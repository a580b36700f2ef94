"""The control runner and the simulator's source and sink, in one process on a stepped clock.

Frames come from the real simulated world (sitl.world) encoded as the simulator sends
them, and go through `HilSource.on_datagram` into a `ControlRunner`, as in the process,
with no sockets and no wall clock in the vehicle's path.
"""

from __future__ import annotations

import itertools
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from autopilot.config import load_config
from autopilot.params import Params
from autopilot.runner import MAX_CATCH_UP_TICKS, ControlRunner, Tick
from autopilot.vehicle import Vehicle
from drivers.hil import HIL_GPS, HIL_SENSOR, RPM, decode_actuators
from drivers.hil_link import HilSink, HilSource
from drivers.links import LoopbackLink
from drivers.mavlink import Encoder, Parser
from drivers.samples import ActuatorCommand, GpsFix, ImuSample, MagSample
from drivers.sources import SampleBatch
from sitl.config import load_boat_config
from sitl.link import FrameEncoder
from sitl.world import Home, World

HOME = Home(37.9838, 23.7275, 0.0)
FRAME_USEC = 30_000
SIM = (1, 51)


class Rig:
    """A runner fed by the simulated world through the HIL source and answered by its sink."""

    def __init__(self, *, lockstep: bool = True, seed: int = 2, **runner_args: object) -> None:
        config = load_config()
        self.params = Params(overrides=dict(config.params))
        self.vehicle = Vehicle(self.params, config.estimator)
        self.runner = ControlRunner(self.vehicle, self.params, lockstep=lockstep, **runner_args)  # type: ignore[arg-type]
        self.ticks: list[Tick] = []
        self.runner.on_tick.append(self.ticks.append)
        self.link, self.peer = LoopbackLink.pair()
        self.sink = HilSink(self.link, Encoder(1, 1), lockstep=lockstep)
        self.runner.sinks.append(self.sink)
        self.source = HilSource(self.link, self.sink)  # type: ignore[arg-type]
        self.world = World(load_boat_config(), HOME, seed=seed)
        self.frames = FrameEncoder(*SIM)
        self.command = ActuatorCommand(0, 0.0, 0.0, 0.0)
        self.parser = Parser()

    def datagram(self) -> bytes:
        return self.frames.encode(self.world.advance(self.command, FRAME_USEC))

    def send(self, datagram: bytes) -> ActuatorCommand | None:
        """One datagram to the source; the answer it sent back, if any."""
        self.source.on_datagram(datagram, self.runner)
        answer = None
        while (data := self.peer.recv_nowait()) is not None:
            for raw in self.parser.feed_raw(data):
                answer = decode_actuators(raw).command
        if answer is not None:
            self.command = answer
        return answer

    def fly(self, seconds: float) -> None:
        for _ in range(round(seconds * 1e6 / FRAME_USEC)):
            assert self.send(self.datagram()) is not None


def test_ticks_fall_every_ctrl_ts_on_the_simulators_time_without_drift() -> None:
    rig = Rig()
    rig.fly(3.0)
    times = [tick.time_usec for tick in rig.ticks]
    period = round(rig.params["CTRL_TS"] * 1e6)
    assert len(times) == 100 and all(b - a == period for a, b in itertools.pairwise(times))
    assert rig.runner.now_usec() == rig.world.time_usec  # the vehicle's time is the simulator's


def test_each_answer_carries_its_frames_last_hil_sensor_time() -> None:
    rig = Rig()
    for _ in range(5):
        datagram = rig.datagram()
        answer = rig.send(datagram)
        assert answer is not None and answer.time_usec == rig.world.time_usec


def test_a_clock_jump_runs_only_the_bounded_catch_up_and_says_so_once() -> None:
    rig = Rig()
    rig.fly(1.0)
    before = rig.runner.stats.ticks
    rig.runner.advance_to(rig.runner.now_usec() + 3600 * 1_000_000)
    assert rig.runner.stats.ticks - before == MAX_CATCH_UP_TICKS
    assert rig.runner.stats.skipped_ticks > 100_000
    rig.runner.advance_to(rig.runner.now_usec() + 7200 * 1_000_000)
    texts = [m.text for m in rig.vehicle.drain_messages() if "skipped" in m.text]
    assert len(texts) == 1


def test_one_hil_sensor_an_hour_ahead_moves_nothing_and_the_stream_carries_on() -> None:
    """Finding 2 of the hostile-input issue: a HIL_SENSOR with fields_updated = 0 stamped far
    ahead froze every tick for that long; now it is refused and the next frame is on time."""
    rig = Rig()
    rig.fly(2.0)
    now, ticks = rig.runner.now_usec(), rig.runner.stats.ticks
    hostile = Encoder(*SIM).pack(HIL_SENSOR, (now + 3600 * 10**6, *([0.0] * 13), 0, 0))
    answer = rig.send(hostile)
    assert answer is not None and answer.time_usec == now + 3600 * 10**6  # it asked, it is answered
    assert rig.runner.now_usec() == now and rig.runner.stats.ticks == ticks
    rig.fly(0.3)
    assert rig.runner.stats.ticks == ticks + 10
    assert rig.source.counters["time"] == 1
    assert any("refused" in line for line in rig.source.take_events())


def test_a_restarted_simulator_is_adopted_at_the_present_not_waited_for() -> None:
    rig = Rig()
    rig.fly(5.0)
    now = rig.runner.now_usec()
    rig.world = World(load_boat_config(), HOME, seed=3)  # a new simulator: its time from 0
    rig.fly(1.0)
    assert rig.runner.now_usec() >= now + 900_000  # time went on, it did not wait 5 s
    assert rig.runner.stats.skipped_ticks == 0
    assert any("went back" in line for line in rig.source.take_events())


def test_routes_take_each_measurement_only_from_the_source_named_for_it() -> None:
    rig = Rig(routes={"gps": "nmea"})
    rig.fly(3.0)
    assert rig.runner.stats.refused["unrouted:gps"] == 15  # HIL_GPS at 5 Hz, not routed
    assert rig.vehicle.estimator.counters["gps_ok"] == 0
    fix = GpsFix(rig.runner.now_usec(), HOME.lat_deg, HOME.lon_deg, 0.0, 0, 0, 0, 1.0, 1.5, 3, 9)
    rig.runner.deliver(SampleBatch("nmea", [fix]))
    assert rig.vehicle.estimator.counters["gps_ok"] == 1


def test_a_sample_ahead_of_a_clock_it_does_not_drive_is_refused() -> None:
    rig = Rig()
    rig.runner.advance_to(1_000_000)
    imu = ImuSample(1_000_000 + 200_000, (0.0, 0.0, -9.81), (0.0, 0.0, 0.0))
    rig.runner.deliver(SampleBatch("fc", [imu, MagSample(1_010_000, (0.2, 0.0, 0.4))]))
    assert rig.runner.stats.refused["future"] == 1
    assert rig.vehicle.estimator.counters["imu_ok"] == 0
    assert rig.vehicle.estimator.counters["mag_ok"] + rig.vehicle.estimator.counters["mag_bad"] == 1


@pytest.mark.parametrize("lockstep", [True, False])
def test_overruns_are_counted_always_and_trip_the_failsafe_only_in_real_time(
    lockstep: bool,
) -> None:
    slow = iter(x * 1.0 for x in range(10**6))  # every tick "takes" one second
    rig = Rig(lockstep=lockstep, tick_timer=lambda: next(slow))
    rig.fly(2.0)
    assert rig.runner.stats.overruns == rig.runner.stats.ticks
    assert rig.vehicle.failsafes.active["overrun"] is (not lockstep)


def test_the_sink_answers_safe_values_while_disarmed_whatever_the_vehicle_asks() -> None:
    rig = Rig()
    rig.fly(1.0)
    rig.sink.command(ActuatorCommand(rig.runner.now_usec(), 0.9, 0.5, 1.0), armed=False)
    answer = rig.send(rig.datagram())
    assert answer is not None and (answer.throttle, answer.nozzle, answer.bucket) == (0, 0, 0)


# --- hostile values in every field of every simulator message ---------------------------------

_I32 = st.integers(-(2**31), 2**31 - 1)
_U16 = st.integers(0, 2**16 - 1)
_U8 = st.integers(0, 255)
_FLOAT = st.one_of(
    st.floats(width=32, allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, math.nan, math.inf, -math.inf, 3.4e38, -3.4e38, 1e-45]),
)
_TIME = st.one_of(st.integers(0, 2**64 - 1), st.sampled_from([0, 1, 2**63, 2**64 - 1]))


@st.composite
def hostile_datagrams(draw: st.DrawFn, now: int) -> bytes:
    enc = Encoder(*SIM)
    parts = []
    for _ in range(draw(st.integers(1, 4))):
        kind = draw(st.sampled_from(["sensor", "sensor_near", "gps", "rpm"]))
        if kind.startswith("sensor"):
            t = draw(_TIME) if kind == "sensor" else now + draw(st.integers(-(10**6), 10**6))
            floats = [draw(_FLOAT) for _ in range(13)]
            parts.append(
                enc.pack(
                    HIL_SENSOR, (max(t, 0), *floats, draw(st.integers(0, 2**32 - 1)), draw(_U8))
                )
            )
        elif kind == "gps":
            values = (draw(_TIME), draw(_I32), draw(_I32), draw(_I32), draw(_U16), draw(_U16),
                      draw(_U16), *(draw(st.integers(-32768, 32767)) for _ in range(3)),
                      draw(_U16), draw(_U8), draw(_U8), draw(_U8), draw(_U16))  # fmt: skip
            parts.append(enc.pack(HIL_GPS, values))
        else:
            parts.append(enc.pack(RPM, (draw(_FLOAT), draw(_FLOAT))))
    return b"".join(parts)


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_no_simulator_datagram_raises_freezes_or_jumps_the_vehicle(data: st.DataObject) -> None:
    rig = Rig()
    rig.fly(3.0)
    now = rig.runner.now_usec()
    ticks = rig.runner.stats.ticks
    for _ in range(data.draw(st.integers(1, 3))):
        rig.send(data.draw(hostile_datagrams(rig.runner.now_usec())))
    # The clock moves by at most the source's bound, so at most that many ticks ran.
    assert 0 <= rig.runner.now_usec() - now <= 3 * rig.source.clock.jump_usec
    assert rig.runner.stats.ticks - ticks <= 3 * MAX_CATCH_UP_TICKS
    nav = rig.vehicle.nav()
    assert nav is not None and all(
        math.isfinite(v) for v in (nav.north_m, nav.east_m, nav.yaw_rad, nav.vel_north_mps)
    )
    command = rig.vehicle.command
    assert all(math.isfinite(v) for v in (command.throttle, command.nozzle, command.bucket))
    # The honest stream carries on: every frame answered, the ticks back within the bound.
    ticks = rig.runner.stats.ticks
    rig.fly(1.0)
    assert (
        rig.runner.stats.ticks - ticks >= (1.0 - 3 * rig.source.clock.jump_usec * 1e-6) / 0.03 - 1
    )


def test_a_tick_run_early_with_fresh_data_keeps_its_deadline_and_the_period() -> None:
    """Hardware's `[links] tick_with_imu`: a tick due within `early_usec` runs now, with the
    sample just delivered, stamped with its own deadline; the next stays one CTRL_TS on."""
    rig = Rig(lockstep=False)
    period = round(rig.params["CTRL_TS"] * 1e6)
    rig.runner.advance_to(1_000_000)  # the first tick, at once
    assert [t.time_usec for t in rig.ticks] == [1_000_000]
    rig.runner.advance_to(1_000_000 + period - 15_000)  # due in 15 ms: not early enough
    assert len(rig.ticks) == 1
    rig.runner.advance_to(1_000_000 + period - 15_000, early_usec=20_000)
    assert [t.time_usec for t in rig.ticks] == [1_000_000, 1_000_000 + period]
    assert rig.runner.now_usec() == 1_000_000 + period  # the clock at the tick's deadline
    rig.runner.advance_to(1_000_000 + 2 * period - 25_000, early_usec=20_000)
    assert len(rig.ticks) == 2  # the next deadline is 25 ms away
    rig.runner.advance_to(1_000_000 + 2 * period)
    assert [t.time_usec for t in rig.ticks][-1] == 1_000_000 + 2 * period
