"""Test support for the GCS layer: a fake vehicle and a wire that really packs both ways.

`GcsWire.send` packs a pymavlink message as a ground station would (sysid 255,
compid 190, MAVLink 2), parses it back and hands the parsed message to the
server; every reply is packed as the vehicle (sysid 1, compid 1) and parsed
back, which proves each produced message encodes. The tests at the bottom
cover the STATUSTEXT and char-field helpers.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.gcs import (
    AUTO,
    GUIDED,
    HOLD,
    MAV_STATE_ACTIVE,
    MAV_STATE_STANDBY,
    RTL,
    GcsServer,
    VehicleSnapshot,
    statustext,
)
from autopilot.gcs.wire import char_field
from autopilot.mission_items import MissionItem
from autopilot.params import Params

HOME = (37.9838, 23.7275)


@dataclass
class FakeVehicle:
    """A vehicle that records requests and keeps just enough state to answer them."""

    snap: VehicleSnapshot = field(
        default_factory=lambda: VehicleSnapshot(
            time_boot_ms=0,
            lat_deg=HOME[0],
            lon_deg=HOME[1],
            home_lat_deg=HOME[0],
            home_lon_deg=HOME[1],
            prearm_ok=True,
        )
    )
    arm_refusal: str | None = None
    calls: list[tuple[Any, ...]] = field(default_factory=list)
    missions: list[list[MissionItem]] = field(default_factory=list)
    gcs_heard: list[float] = field(default_factory=list)

    def update(self, **changes: Any) -> None:
        self.snap = replace(self.snap, **changes)

    def arm(self, arm: bool, force: bool) -> str | None:
        self.calls.append(("arm", arm, force))
        if arm and self.arm_refusal is not None and not force:
            return self.arm_refusal
        status = MAV_STATE_ACTIVE if arm else MAV_STATE_STANDBY
        self.update(armed=arm, system_status=status)
        return None

    def set_mode(self, custom_mode: int) -> str | None:
        self.calls.append(("set_mode", custom_mode))
        self.update(custom_mode=custom_mode)
        return None

    def start_mission(self) -> str | None:
        self.calls.append(("start_mission",))
        if self.snap.mission_count < 2:
            return "no mission loaded"
        self.update(custom_mode=AUTO)
        return None

    def reposition(self, lat_deg: float, lon_deg: float, speed_mps: float | None) -> str | None:
        self.calls.append(("reposition", lat_deg, lon_deg, speed_mps))
        self.update(custom_mode=GUIDED)
        return None

    def set_guided_heading(self, yaw_rad: float, speed_mps: float) -> str | None:
        self.calls.append(("set_guided_heading", yaw_rad, speed_mps))
        return None

    def change_speed(self, speed_mps: float) -> str | None:
        self.calls.append(("change_speed", speed_mps))
        return None

    def set_home(self, lat_deg: float | None, lon_deg: float | None) -> str | None:
        self.calls.append(("set_home", lat_deg, lon_deg))
        if lat_deg is None or lon_deg is None:
            lat_deg, lon_deg = self.snap.lat_deg, self.snap.lon_deg
        self.update(home_lat_deg=lat_deg, home_lon_deg=lon_deg)
        return None

    def set_mission_current(self, seq: int) -> str | None:
        self.calls.append(("set_mission_current", seq))
        count = len(self.missions[-1]) if self.missions else 0
        if not 1 <= seq < count:
            return f"mission item {seq} does not exist"
        self.update(mission_current=seq)
        return None

    def set_mission(self, items: list[MissionItem]) -> None:
        self.missions.append(items)
        self.update(mission_count=len(items))

    def manual_control(self, x: float, y: float, z: float, r: float, buttons: int) -> None:
        self.calls.append(("manual_control", x, y, z, r, buttons))

    def rc_override(self, channels: tuple[int | None, ...]) -> None:
        self.calls.append(("rc_override", channels))

    def reboot(self) -> str | None:
        self.calls.append(("reboot",))
        return None

    def note_gcs_heartbeat(self, now: float) -> None:
        self.gcs_heard.append(now)

    def snapshot(self) -> VehicleSnapshot:
        return self.snap


class GcsWire:
    """One ground station on one link of a server, talking through real packing."""

    def __init__(
        self,
        server: GcsServer,
        link: int = 0,
        sysid: int = 255,
        compid: int = 190,
        connect: bool = True,
    ) -> None:
        self.server = server
        self.link = link
        self.gcs = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.vehicle_side = mav.MAVLink(None, srcSystem=server.sysid, srcComponent=1)
        self.gcs_parser = mav.MAVLink(None)
        self.vehicle_parser = mav.MAVLink(None)
        # A GCS heartbeat first, as every ground station sends; the server greets a new peer.
        self.greeting = self.send(gcs_heartbeat(), 0.0) if connect else []

    def deliver(self, msg: mav.MAVLink_message) -> mav.MAVLink_message:
        """`msg` as the server receives it: packed by this GCS, parsed from bytes."""
        parsed = self.gcs_parser.parse_char(msg.pack(self.gcs))
        assert parsed is not None
        return parsed

    def send(self, msg: mav.MAVLink_message, now: float) -> list[mav.MAVLink_message]:
        replies = self.server.on_message(self.link, self.deliver(msg), now)
        return [roundtrip(self.vehicle_side, self.vehicle_parser, r) for r in replies]

    def tick(self, now: float) -> list[mav.MAVLink_message]:
        """Tick the server; return what this wire's link got, each message packed and parsed."""
        out = self.server.tick(now)
        return [roundtrip(self.vehicle_side, self.vehicle_parser, m) for m in out[self.link]]


def roundtrip(
    packer: mav.MAVLink, parser: mav.MAVLink, msg: mav.MAVLink_message
) -> mav.MAVLink_message:
    data = msg.pack(packer)
    assert data[0] == mav.PROTOCOL_MARKER_V2
    parsed = parser.parse_char(data)
    assert parsed is not None and parsed.get_type() == msg.get_type()
    assert (parsed.get_srcSystem(), parsed.get_srcComponent()) == (packer.srcSystem, 1)
    return parsed


def gcs_heartbeat() -> mav.MAVLink_heartbeat_message:
    return mav.MAVLink_heartbeat_message(
        mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE, 3
    )


def make_server(
    vehicle: FakeVehicle | None = None, params: Params | None = None, **kwargs: Any
) -> tuple[GcsServer, FakeVehicle]:
    vehicle = FakeVehicle() if vehicle is None else vehicle
    return GcsServer(vehicle, Params() if params is None else params, **kwargs), vehicle


def of_type(messages: list[mav.MAVLink_message], name: str) -> list[Any]:
    return [m for m in messages if m.get_type() == name]


def texts(messages: list[mav.MAVLink_message]) -> list[str]:
    """The STATUSTEXT texts, chunks (same nonzero id) joined back together."""
    out: list[str] = []
    last_id = 0
    for m in of_type(messages, "STATUSTEXT"):
        if m.id != 0 and m.id == last_id:
            out[-1] += m.text
        else:
            out.append(m.text)
        last_id = m.id
    return out


def command_long(command: int, *params: float, target: tuple[int, int] = (1, 1)) -> Any:
    p = [*params, *[0.0] * (7 - len(params))]
    return mav.MAVLink_command_long_message(target[0], target[1], command, 0, *p)


# Tests of the helpers the protocols share.


def test_short_statustext_is_one_message_with_id_zero() -> None:
    (msg,) = statustext(mav.MAV_SEVERITY_INFO, "hello", chunk_id=7)
    assert (msg.text, msg.id, msg.chunk_seq) == ("hello", 0, 0)


def test_long_statustext_is_chunked_and_reassembles() -> None:
    text = "x" * 49 + "y" * 60 + "z"
    chunks = statustext(mav.MAV_SEVERITY_WARNING, text, chunk_id=3)
    assert [c.chunk_seq for c in chunks] == [0, 1, 2]
    assert {c.id for c in chunks} == {3}
    assert "".join(c.text for c in chunks) == text
    assert all(len(c._text_raw) <= 50 for c in chunks)


def test_statustext_of_exactly_100_chars_ends_with_an_empty_chunk() -> None:
    chunks = statustext(mav.MAV_SEVERITY_WARNING, "a" * 100, chunk_id=1)
    assert [len(c.text) for c in chunks] == [50, 50, 0]


def test_say_broadcasts_to_every_link_and_packs() -> None:
    server, _ = make_server()
    wires = [GcsWire(server, link) for link in (0, 1)]
    for wire in wires:
        server.add_link(wire.link, 0.0)
    server.say(mav.MAV_SEVERITY_NOTICE, "mission " * 10)
    out = server.tick(0.0)
    for wire in wires:
        got = [roundtrip(wire.vehicle_side, wire.vehicle_parser, m) for m in out[wire.link]]
        assert "".join(texts(got)) == "mission " * 10
    assert texts(server.tick(0.5)[0]) == []


def test_char_field_handles_full_length_and_padded_names() -> None:
    assert char_field(b"SPD_KP\x00\x00\x00") == "SPD_KP"
    assert char_field("FS_GCS_TIMEOUT") == "FS_GCS_TIMEOUT"
    assert char_field(b"ABCDEFGHIJKLMNOP") == "ABCDEFGHIJKLMNOP"


def test_modes_used_by_the_fake_are_rover_numbers() -> None:
    assert (HOLD, AUTO, RTL, GUIDED) == (4, 10, 11, 15)
