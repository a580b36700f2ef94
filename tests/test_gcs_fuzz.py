"""A fuzz of the ground-station link of the real `python -m autopilot` process (issues 8, 12).

100,000 hostile chunks from a seeded generator, packed 1 to 7 to a datagram (about
25,000 datagrams: the receiver pays per datagram, the chunks are what is parsed and
judged), while a ground station (SYSID_MYGCS 255,
SYSID_ENFORCE 1) is connected and the vehicle is armed with a mission, and a real
client, MAVProxy, is connected on a second link and stays connected: random
bytes, valid frames mutated, truncated frames, oversized datagrams, MAVLink 1,
and valid frames with hostile values in every field (tests/hostile_mavlink.py),
from strangers (any message) and from the ground station itself (reads, and
writes its checker refuses). Between bursts the test steps the lockstep
simulator, so the vehicle's clock moves and every frame must be answered.

Asserted: the process lives and answers every frame (no tick skipped, the wall
latency of the worst frame printed), heartbeats keep coming every second of
vehicle time, a PARAM_REQUEST_READ is answered at the end, and nothing wrong
was accepted: every parameter, the mode, arming, home and the mission are as
before; then a valid write of the ground station is still obeyed, and MAVProxy,
which never lost its link, shows it. The counts are printed (`pytest -s`). Cost:
about 16 s (MAVProxy's start and parameter download included).
"""

from __future__ import annotations

import contextlib
import itertools
import math
import random
import re
import struct
import time
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
from autopilot_harness import Autopilot, free_udp_port, is_type
from gcs_clients import MavProxy
from hostile_mavlink import VALID, random_message, sweep, valid_fields
from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.gcs import CHECKERS, Refusal
from autopilot.gcs.inbound import check
from autopilot.gcs.inbound_commands import RULES
from autopilot.params import Params
from drivers.mavlink import Encoder, Parser

pytestmark = pytest.mark.timeout(240)
CHUNKS = 100_000  # hostile chunks, in about 25,000 datagrams
BURST = 12  # datagrams between two simulator frames, then a ping
SEED = 8
MYGCS = 255
STRANGERS = (66, 245, 254, 1, 200)
HOME_E7 = (379838000, 237275000)
PING_BASE = 0x5EED_0000_0000
_TS1 = struct.Struct("<q")


def read_until_pong(ap: Autopilot, parser: Parser, token: int | None) -> tuple[bool, int]:
    """Read the vehicle's packets without building messages (tens of thousands of replies)
    until the TIMESYNC answering `token`, or (None) whatever is there: (answered, heartbeats).

    The vehicle answers a ground station's datagrams in order, so the answer to the ping
    sent after a burst means the burst was read, not dropped by a full receive buffer."""
    deadline = time.monotonic() + (5.0 if token is not None else 0.0)
    heartbeats = 0
    try:
        while True:
            ap.gcs.settimeout(max(0.0, deadline - time.monotonic()))  # 0: do not block
            try:
                data = ap.gcs.recv(65535)
            except (BlockingIOError, TimeoutError):
                return False, heartbeats
            for raw in parser.feed_raw(data):
                msgid = raw.spec.msgid
                if msgid == mav.MAVLINK_MSG_ID_HEARTBEAT and raw.sysid == 1:
                    heartbeats += 1
                elif (
                    msgid == mav.MAVLINK_MSG_ID_TIMESYNC
                    and _TS1.unpack_from(raw.payload, 8)[0] == token
                ):
                    return True, heartbeats
    finally:
        ap.gcs.settimeout(None)


def ping(token: int) -> mav.MAVLink_timesync_message:
    """A request whose answer carries `token` back; the fuzz draws no such ts1."""
    return mav.MAVLink_timesync_message(0, PING_BASE + token)


def kernel_drops(ap: Autopilot) -> int:
    """Datagrams the kernel dropped at the autopilot's ground-station socket (Linux)."""
    assert ap.vehicle_addr is not None
    port = f":{ap.vehicle_addr[1]:04X}"
    for line in Path("/proc/net/udp").read_text().splitlines()[1:]:
        fields = line.split()
        if fields[1].endswith(port):
            return int(fields[-1])
    return 0


READS = {
    mav.MAVLINK_MSG_ID_HEARTBEAT,
    mav.MAVLINK_MSG_ID_PARAM_REQUEST_LIST,
    mav.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
    mav.MAVLINK_MSG_ID_MISSION_REQUEST_LIST,
    mav.MAVLINK_MSG_ID_MISSION_REQUEST_INT,
    mav.MAVLINK_MSG_ID_MISSION_REQUEST,
    mav.MAVLINK_MSG_ID_MISSION_ACK,
    mav.MAVLINK_MSG_ID_TIMESYNC,
    mav.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL,
}


def corpus(rng: random.Random) -> tuple[list[bytes], list[bytes]]:
    """Encoded hostile frames: (from strangers, from the ground station itself).

    The ground station's own frames are reads, or writes that its checker refuses:
    a valid write of the real ground station would rightly change the vehicle.
    """
    enforced = Params(overrides={"SYSID_ENFORCE": 1})
    parser = Parser()
    strangers, own = [], []
    encoders = [Encoder(s, c) for s in STRANGERS for c in (190, 1, 0)]
    mine = Encoder(MYGCS, 190)
    for msg_id in sorted(CHECKERS):
        commands = sorted(RULES) if msg_id in (76, 75) else [None]
        for command in commands:
            for msg in sweep(msg_id, valid_fields(msg_id, command)):
                strangers.append(rng.choice(encoders).encode(msg))
                packet = mine.encode(msg)
                (parsed,) = parser.feed(packet)
                if msg_id in READS or isinstance(check(parsed, enforced), Refusal):
                    own.append(packet)
        for _ in range(40):
            strangers.append(rng.choice(encoders).encode(random_message(rng, msg_id)))
    return strangers, own


class Fuzzer:
    """Hostile chunks, several to a datagram (a datagram costs the receiver a wake-up and a
    system call whatever it holds; the chunks are what is parsed and judged)."""

    def __init__(self, rng: random.Random, strangers: list[bytes], own: list[bytes]) -> None:
        self.rng = rng
        self.strangers = strangers
        self.own = own
        self.kinds: Counter[str] = Counter()
        self.frames_sent = 0
        self.chunks = 0

    def frames(self, count: int) -> bytes:
        rng = self.rng
        pool = self.own if rng.random() < 0.3 else self.strangers
        self.frames_sent += count
        return b"".join(rng.choice(pool) for _ in range(count))

    def chunk(self, last: bool) -> bytes:
        """One hostile chunk; the ones that spoil what follows them come last in a datagram."""
        rng = self.rng
        self.chunks += 1
        roll = rng.random()
        if roll < 0.30:
            self.kinds["random bytes"] += 1
            return rng.randbytes(rng.randrange(1, 200))
        if roll < 0.55:
            self.kinds["mutated frames"] += 1
            data = bytearray(self.frames(rng.randrange(1, 3)))
            for _ in range(rng.randrange(1, 6)):
                data[rng.randrange(len(data))] = rng.randrange(256)
            return bytes(data)
        if roll < 0.70:
            if not last:  # a cut frame would swallow the chunk after it
                self.kinds["hostile valid frames"] += 1
                return self.frames(1)
            self.kinds["truncated frames"] += 1
            data = self.frames(1)
            return data[: rng.randrange(1, len(data))]
        if roll < 0.71:
            self.kinds["mavlink 1"] += 1
            body = rng.randbytes(rng.randrange(0, 40))
            return bytes([0xFE, len(body), 0, MYGCS, 190, 76]) + body + rng.randbytes(2)
        self.kinds["hostile valid frames"] += 1
        return self.frames(1)

    def datagram(self) -> bytes:
        rng = self.rng
        if rng.random() < 0.002:
            self.kinds["oversized datagrams"] += 1
            self.chunks += 1
            return self.frames(10) + rng.randbytes(rng.randrange(2000, 20000)) + self.frames(10)
        count = rng.randrange(1, 8)
        return b"".join(self.chunk(last=i == count - 1) for i in range(count))


def observed(ap: Autopilot) -> dict[str, Any]:
    """Everything the fuzz must not change, as the ground station reads it."""
    since = ap.mark()
    ap.send_gcs(mav.MAVLink_param_request_list_message(1, 1))
    first = ap.expect(is_type("PARAM_VALUE"), since, timeout_s=5.0)
    assert first is not None

    def all_params(_msg: object) -> bool:
        values = {m.param_index for m in ap.gcs_inbox[since:] if m.get_type() == "PARAM_VALUE"}
        return len(values) >= first.param_count

    assert ap.expect(all_params, since, timeout_s=5.0) is not None
    params = {
        m.param_id: m.param_value for m in ap.gcs_inbox[since:] if m.get_type() == "PARAM_VALUE"
    }
    count, _ = ap.request(
        mav.MAVLink_mission_request_list_message(1, 1, 0), is_type("MISSION_COUNT")
    )
    assert count is not None
    items = []
    for seq in range(count.count):
        got, _ = ap.request(
            mav.MAVLink_mission_request_int_message(1, 1, seq, 0),
            is_type("MISSION_ITEM_INT", seq=seq),
        )
        assert got is not None
        items.append((got.command, got.frame, got.x, got.y, got.param1, got.param2))
    beat = ap.expect(lambda m: m.get_type() == "HEARTBEAT" and m.type == 11, ap.mark())
    home = ap.expect(is_type("HOME_POSITION"), ap.mark(), timeout_s=3.0)
    assert beat is not None and home is not None
    return {
        "params": params,
        "mission": items,
        "mode": (beat.base_mode, beat.custom_mode),
        "home": (home.latitude, home.longitude),
    }


def prepare(ap: Autopilot) -> None:
    """Connected, healthy, armed in HOLD with a two-item mission."""
    ap.sync()
    ap.run(150)
    ap.send_gcs(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
    items = [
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
    answer, _ = ap.request(
        mav.MAVLink_mission_count_message(1, 1, 3, 0),
        lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK"),
    )
    while answer is not None and answer.get_type() == "MISSION_REQUEST_INT":
        answer, _ = ap.request(
            items[answer.seq], lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK")
        )
    assert answer is not None and answer.type == mav.MAV_MISSION_ACCEPTED
    arm = mav.MAVLink_command_long_message(1, 1, 400, 0, 1.0, 0, 0, 0, 0, 0, 0)
    ack, _ = ap.request(arm, is_type("COMMAND_ACK", command=400))
    assert ack is not None and ack.result == 0, ap.texts_since(0)


def stepping_until(ap: Autopilot, client: MavProxy, pattern: str, since: int) -> None:
    """Step the lockstep simulator (the vehicle's heartbeats and answers follow its time)
    until the client prints `pattern`, with a deadline."""
    deadline = time.monotonic() + 20.0
    while re.search(pattern, client.text(since)) is None:
        assert time.monotonic() < deadline, f"MAVProxy never printed /{pattern}/:\n{client.text()}"
        ap.run(5)


def test_100000_hostile_chunks_on_the_ground_station_link(tmp_path: Path) -> None:
    rng = random.Random(SEED)
    strangers, own = corpus(rng)
    fuzzer = Fuzzer(rng, strangers, own)
    client_port = free_udp_port()
    args = ["--param", "SYSID_ENFORCE=1", "--gcs", f"udpout:127.0.0.1:{client_port}"]
    config = "[links]\nsim_spin_us = 0\n"
    with (
        Autopilot(tmp_path, extra_args=args, config_text=config) as ap,
        contextlib.ExitStack() as later,
    ):
        prepare(ap)
        # MAVProxy starts once the vehicle is ready (its start would slow the autopilot's).
        url = f"udpin:127.0.0.1:{client_port}"
        client = later.enter_context(MavProxy(url, tmp_path, modules="param,link"))
        stepping_until(ap, client, r"Detected vehicle", 0)
        stepping_until(ap, client, r"Received \d+ parameters", client.send("param fetch"))
        before = observed(ap)
        assert before["mode"][0] & mav.MAV_MODE_FLAG_SAFETY_ARMED
        beats: list[int] = []  # the vehicle time at which each heartbeat was read
        raw_parser = Parser()
        worst_s = 0.0
        started = time.monotonic()
        sent = 0
        while fuzzer.chunks < CHUNKS:
            for _ in range(BURST):
                ap.send_gcs_raw(fuzzer.datagram())
            sent += BURST
            # Its answer comes after the burst (one socket, in order): the burst was read, not
            # dropped by a full receive buffer, before the next one goes.
            ap.send_gcs(ping(sent))
            answered, heartbeats = read_until_pong(ap, raw_parser, PING_BASE + sent)
            assert answered, f"no answer to a ping after {sent} datagrams"
            beats.extend([ap.time_usec] * heartbeats)
            if ap.time_usec % 1_000_000 < 30_000:  # the real ground station's own heartbeat
                ap.send_gcs(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
            frame = ap.still_frame()
            asked = time.monotonic()
            ap.send_frame(frame)
            command = ap.await_actuators(frame.last_sensor_usec, timeout_s=5.0)
            assert command is not None, f"no answer to a frame after {sent} datagrams"
            worst_s = max(worst_s, time.monotonic() - asked)
            _answered, heartbeats = read_until_pong(ap, raw_parser, None)
            beats.extend([ap.time_usec] * heartbeats)
        fuzz_s = time.monotonic() - started
        drops = kernel_drops(ap)
        assert drops == 0, f"{drops} datagrams never reached the autopilot: send slower"
        gaps_s = [(b - a) / 1e6 for a, b in itertools.pairwise(beats)]
        assert beats and max(gaps_s) <= 1.1, f"heartbeats stopped for {max(gaps_s):.2f} s"

        after = observed(ap)
        assert after == before, "the fuzz changed what only a valid, authorised message may"
        set_speed = mav.MAVLink_param_set_message(1, 1, b"WP_SPEED", 2.5, 9)
        echo, _ = ap.request(set_speed, is_type("PARAM_VALUE", param_id="WP_SPEED"))
        assert echo is not None and math.isclose(echo.param_value, 2.5)
        client.poll("param show WP_SPEED", r"WP_SPEED\s+2\.5")  # the client saw it
        session = client.text()
        assert "link 1 down" not in session and "no link" not in session, session[-2000:]
        assert ap.stop() == 0, ap.stderr
        assert "Traceback" not in ap.stderr
        summary = ap.summary()
    assert summary["skipped_ticks"] == 0
    print(
        f"\nfuzz: {fuzzer.chunks} hostile chunks in {sent} datagrams ({fuzzer.frames_sent} "
        f"frames among them) in {fuzz_s:.1f} s ({sent / fuzz_s:.0f} datagrams/s); "
        f"{dict(fuzzer.kinds)}"
        f"\n  autopilot dropped: {summary['bad_packets']}"
        f"\n  refused at the GCS edge: {summary.get('gcs_refusals', '(not in the summary yet)')}"
        f"\n  worst frame answer {worst_s * 1e3:.1f} ms; {len(beats)} heartbeats, "
        f"largest gap {max(gaps_s):.2f} s of vehicle time; {summary['control_ticks']} ticks"
    )
    assert sorted(VALID) == sorted(CHECKERS)
