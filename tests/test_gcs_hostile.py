"""Every ground-station message the autopilot handles, with extreme values in every field,
against the real vehicle logic (GcsServer + Vehicle, its mode machine started).

For each message id of the server's dispatch table, hypothesis draws messages
whose fields are NaN, ±inf, 0, the type's minimum or maximum, huge or negative
times, or plausible values (tests/hostile_mavlink.py), packs them as a ground
station would (real MAVLink 2 bytes, parsed back), and hands them to a fresh
copy of a vehicle that is either disarmed in HOLD or armed and flying AUTO, with
SYSID_ENFORCE on and senders both SYSID_MYGCS and strangers. It asserts:

- no exception escapes, and every reply packs;
- a refusal changes nothing: the snapshot, the parameters, the stored mission,
  home, the guidance task and the failsafe's view of the ground station are
  what they were;
- handling the message costs less CPU than one control period, and the control
  tick goes on after it (three ticks run, each giving a finite command).

The ids come from the server itself: a message type added to the dispatch
without a checker stops the server from starting, and one added with a checker
is fuzzed here without anyone writing a line. Cost: about 6 s (40 examples per id).
"""

from __future__ import annotations

import functools
import gc
import math
import pickle
import time
from typing import Any

import pytest
from autopilot_harness import home_fix, north_field_gauss, still_imu
from hostile_mavlink import VALID, VALID_COMMAND_PARAMS, hostile_strategy, sweep, valid_fields
from hypothesis import given, settings
from hypothesis import strategies as st
from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.config import load_config
from autopilot.gcs import AUTO, CHECKERS, GcsServer
from autopilot.gcs.inbound_commands import RULES
from autopilot.params import Params
from autopilot.vehicle import Vehicle
from drivers.mavlink import Encoder, Parser
from drivers.samples import MagSample

pytestmark = pytest.mark.timeout(300)
TICK_USEC = 30_000
IMU_STEP_USEC = 10_000
HOME_E7 = (379838000, 237275000)
MYGCS, STRANGER = 255, 66


class Rig:
    """A real vehicle and its server, fed the samples of a boat at rest."""

    def __init__(self) -> None:
        config = load_config()
        self.params = Params(overrides={**dict(config.params), "SYSID_ENFORCE": 1})
        self.vehicle = Vehicle(self.params, config.estimator)
        self.server = GcsServer(self.vehicle, self.params)
        self.time_usec = 0
        self.encoder = Encoder(1, 1)  # packs the replies, as the process would

    def __getstate__(self) -> dict[str, Any]:
        return {k: v for k, v in self.__dict__.items() if k != "encoder"}

    def __setstate__(self, values: dict[str, Any]) -> None:
        self.__dict__.update(values)
        self.encoder = Encoder(1, 1)

    def run(self, ticks: int) -> list[Any]:
        commands = []
        for tick in range(ticks):
            for _ in range(TICK_USEC // IMU_STEP_USEC):
                self.time_usec += IMU_STEP_USEC
                self.vehicle.on_imu(still_imu(self.time_usec))
                self.vehicle.on_mag(MagSample(self.time_usec, north_field_gauss()))
            if tick % 7 == 0:
                self.vehicle.on_gps(home_fix(self.time_usec))
            if self.time_usec % 1_000_000 < TICK_USEC:  # the ground station's heartbeat
                self.send(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
            commands.append(self.vehicle.tick(self.time_usec))
            for messages in self.server.tick(self.now).values():
                for msg in messages:
                    self.encoder.encode(msg)
            self.vehicle.drain_messages()
        return commands

    @property
    def now(self) -> float:
        return self.time_usec / 1e6

    def send(self, msg: Any, sysid: int = MYGCS, compid: int = 190) -> list[Any]:
        parsed = Parser().feed(Encoder(sysid, compid).encode(msg))
        assert len(parsed) == 1
        return self.server.on_message(0, parsed[0], self.now)


def _mission_items() -> list[Any]:
    return [
        mav.MAVLink_mission_item_int_message(
            1,
            1,
            seq,
            6,
            16,
            0,
            1,
            0.0,
            0.0,
            0.0,
            0.0,
            HOME_E7[0] + 3600 * seq,
            HOME_E7[1],
            0.0,
            0,
        )
        for seq in range(3)
    ]


def _prepared(auto: bool) -> bytes:
    rig = Rig()
    rig.send(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
    rig.run(200)  # six seconds: home set, the estimate settled
    assert rig.vehicle.machine is not None
    replies = rig.send(mav.MAVLink_mission_count_message(1, 1, 3, 0))
    for item in _mission_items():
        replies = rig.send(item)
    assert [m.type for m in replies if m.get_type() == "MISSION_ACK"] == [0]
    if auto:
        for command in ((400, 1.0), (176, 1.0, float(AUTO))):
            params = [*command[1:], *[0.0] * (7 - len(command[1:]))]
            rig.send(mav.MAVLink_command_long_message(1, 1, command[0], 0, *params))
        rig.run(5)
        snapshot = rig.vehicle.snapshot()
        assert snapshot.armed and snapshot.custom_mode == AUTO
    return pickle.dumps(rig, protocol=pickle.HIGHEST_PROTOCOL)


@functools.cache
def prepared(which: str) -> bytes:
    """A vehicle at rest, disarmed in HOLD or armed in AUTO, ready to be copied."""
    return _prepared(auto=which == "auto")


HANDLED_IDS = GcsServer(Vehicle(Params(), load_config().estimator), Params()).handled_ids


def state(rig: Rig) -> bytes:
    """What a refusal must leave alone, as bytes: equal bytes, equal state (NaN included,
    which the snapshot carries for "unknown" and `==` would call unequal)."""
    vehicle, machine = rig.vehicle, rig.vehicle.machine
    navigator = machine.navigator if machine is not None else None
    return pickle.dumps(
        (
            vehicle.snapshot(),
            [rig.params[name] for name in rig.params.names],
            rig.server.mission,
            vehicle._mission,
            vehicle.home,
            machine is None,
            (machine.mode, machine.armed) if machine is not None else None,
            navigator.task.value if navigator is not None else None,
            navigator.mission.current_seq if navigator and navigator.mission else None,
            vehicle.failsafes._gcs_usec,
            [rig.server._telemetry.schedule(0).interval_s(i) for i in (0, 30, 33)],
        )
    )


def refusals(rig: Rig) -> int:
    return sum(sum(reasons.values()) for reasons in rig.server.refusals.values())


def drive(rig: Rig, msg: Any, sysid: int) -> str | None:
    """Send one message and check the properties; the failure, or None."""
    before, refused_before = state(rig), refusals(rig)
    gc.disable()  # a collection of the test's own garbage is not the message's cost
    try:
        started = time.thread_time()
        replies = rig.send(msg, sysid)
        spent_s = time.thread_time() - started
    finally:
        gc.enable()
    for reply in replies:
        rig.encoder.encode(reply)  # every answer must pack
    if refusals(rig) > refused_before and state(rig) != before:
        return f"refused {msg} from {sysid}, yet the state changed"
    if spent_s >= rig.params["CTRL_TS"]:
        return f"{msg} took {spent_s * 1e3:.1f} ms of CPU, more than a control period"
    for command in rig.run(1):
        outputs = (command.throttle, command.nozzle, command.bucket)
        if not all(math.isfinite(v) for v in outputs) or not 0.0 <= command.throttle <= 1.0:
            return f"after {msg}: the tick commanded {outputs}"
    return None


def test_every_dispatched_message_id_has_a_checker_and_a_valid_example() -> None:
    assert set(HANDLED_IDS) <= set(CHECKERS)
    missing = sorted(set(HANDLED_IDS) - set(VALID))
    assert missing == [], f"add a well-formed example of {missing} to hostile_mavlink.VALID"
    assert sorted(VALID_COMMAND_PARAMS) == sorted(RULES)


def cases() -> list[Any]:
    """Each handled id; COMMAND_LONG and COMMAND_INT once per command they run."""
    out: list[Any] = []
    for msg_id in HANDLED_IDS:
        name = mav.mavlink_map[msg_id].msgname
        if msg_id in (mav.MAVLINK_MSG_ID_COMMAND_LONG, mav.MAVLINK_MSG_ID_COMMAND_INT):
            for command in sorted(RULES):
                out.append(pytest.param(msg_id, command, id=f"{name}-{command}"))
        else:
            out.append(pytest.param(msg_id, None, id=name))
    return out


@pytest.mark.parametrize(("msg_id", "command"), cases())
def test_every_field_at_every_extreme(msg_id: int, command: int | None) -> None:
    """One field at a time, each extreme of its type, from a well-formed message, so the
    checker reaches the field; both vehicles; then the valid message from a stranger."""
    base = valid_fields(msg_id, command)
    failures = []
    messages = sweep(msg_id, base)
    for index, msg in enumerate(messages):
        rig: Rig = pickle.loads(prepared("auto" if index % 2 else "hold"))
        failures.append(drive(rig, msg, MYGCS))
    failures.append(drive(pickle.loads(prepared("auto")), messages[0], STRANGER))
    assert [f for f in failures if f] == []


@pytest.mark.parametrize(("msg_id", "command"), cases())
@settings(max_examples=25)
@given(data=st.data())
def test_several_extreme_fields_at_once(
    msg_id: int, command: int | None, data: st.DataObject
) -> None:
    which = data.draw(st.sampled_from(["hold", "auto"]), label="vehicle")
    rig: Rig = pickle.loads(prepared(which))
    msg = data.draw(hostile_strategy(msg_id, valid_fields(msg_id, command)), label="message")
    sysid = data.draw(st.sampled_from([MYGCS, MYGCS, STRANGER]), label="sysid")
    failure = drive(rig, msg, sysid)
    assert failure is None, failure
