"""One contract, every link: the specification in `drivers/links/base.py`, checked on each kind.

Each case of `PAIRS` opens the link under test and a peer that talks to it; every
test below runs on every case (python-can's back-to-back suite is the model), so a
new kind of link is one more entry here.
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import time
from collections.abc import AsyncIterator, Callable
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav

from drivers.links import (
    Backoff,
    Faults,
    Link,
    LinkError,
    LoopbackHub,
    LoopbackLink,
    UdpLink,
    open_link,
    parse_url,
)
from drivers.links.pty import PtyLink
from drivers.links.serial import SerialLink
from drivers.links.tcp import TcpClientLink, TcpServerLink
from drivers.mavlink import Encoder, Parser

TIMEOUT_S = 10.0


def run(coro_fn: Callable[[], object]) -> None:
    asyncio.run(asyncio.wait_for(coro_fn(), TIMEOUT_S))  # type: ignore[arg-type]


async def until(condition: Callable[[], bool], timeout_s: float = 5.0) -> None:
    """Let the loop turn until `condition` holds; a bounded wait, never a sleep-and-hope."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError("condition not met in time")
        await asyncio.sleep(0.001)


async def _udp_pair(tmp: Path, under_test: str) -> tuple[Link, Link]:
    server = await UdpLink.open("udpin:127.0.0.1:0")
    client = await UdpLink.open(f"udpout:127.0.0.1:{server.local_address[1]}")
    client.send(b"hello")  # a listening link serves the peers it has heard
    assert await server.recv(2.0) == b"hello"
    return (server, client) if under_test == "udpin" else (client, server)


async def _tcp_pair(tmp: Path, under_test: str) -> tuple[Link, Link]:
    server = await TcpServerLink.open("tcpin:127.0.0.1:0")
    client = await TcpClientLink.open(f"tcp:127.0.0.1:{server.local_address[1]}")
    await until(lambda: client.up and bool(server.peers))
    return (server, client) if under_test == "tcpin" else (client, server)


async def _serial_pair(tmp: Path, under_test: str) -> tuple[Link, Link]:
    path = tmp / "ttyFC"
    far = await PtyLink.open(f"pty:{path}")
    near = await SerialLink.open(f"{path}:115200")
    return (near, far) if under_test == "serial" else (far, near)


async def _loopback_pair(tmp: Path, under_test: str) -> tuple[Link, Link]:
    faults = Faults(fragment=under_test == "loopback-stream")
    return LoopbackLink.pair(faults=faults, seed=3)


PAIRS = {
    "udpin": _udp_pair,
    "udpout": _udp_pair,
    "tcp": _tcp_pair,
    "tcpin": _tcp_pair,
    "serial": _serial_pair,
    "pty": _serial_pair,
    "loopback": _loopback_pair,
    "loopback-stream": _loopback_pair,
}


@pytest.fixture(params=sorted(PAIRS))
def kind(request: pytest.FixtureRequest) -> str:
    return str(request.param)


@contextlib.asynccontextmanager
async def pair(kind: str, tmp: Path) -> AsyncIterator[tuple[Link, Link]]:
    under_test, peer = await PAIRS[kind](tmp, kind)
    try:
        yield under_test, peer
    finally:
        under_test.close()
        peer.close()


def packets(count: int, sysid: int = 1) -> list[bytes]:
    encoder = Encoder(sysid, 1)
    return [
        encoder.encode(mav.MAVLink_statustext_message(6, f"message {i:04d}".encode(), 0, 0))
        for i in range(count)
    ]


async def receive_messages(link: Link, count: int) -> list[str]:
    """Parse what arrives on `link` into STATUSTEXT texts, a parser per peer for streams."""
    parsers: dict[object, Parser] = {}
    texts: list[str] = []
    deadline = time.monotonic() + 5.0
    while len(texts) < count and time.monotonic() < deadline:
        got = await link.recv_from(0.5)
        if got is None:
            continue
        data, peer = got
        parser = parsers.setdefault(peer, Parser(stream=link.stream))
        texts += [m.text for m in parser.feed(data)]
    return texts


# --- the contract ------------------------------------------------------------------------------


def test_bytes_arrive_whole_and_in_order_both_ways(kind: str, tmp_path: Path) -> None:
    async def scenario() -> None:
        async with pair(kind, tmp_path) as (link, peer):
            sent = packets(40)
            before = (link.stats.sent, link.stats.sent_bytes)
            for packet in sent:
                assert link.send(packet)
            expected = [f"message {i:04d}" for i in range(40)]
            assert await receive_messages(peer, 40) == expected
            for packet in sent:
                assert peer.send(packet)
            assert await receive_messages(link, 40) == expected
            after = (link.stats.sent, link.stats.sent_bytes)
            assert (after[0] - before[0], after[1] - before[1]) == (40, sum(map(len, sent)))

    run(scenario)


def test_a_bounded_receive_times_out_with_none(kind: str, tmp_path: Path) -> None:
    async def scenario() -> None:
        async with pair(kind, tmp_path) as (link, _peer):
            started = time.monotonic()
            assert await link.recv(0.05) is None
            assert time.monotonic() - started < 2.0

    run(scenario)


def test_close_is_idempotent_wakes_a_receiver_and_refuses_sends(kind: str, tmp_path: Path) -> None:
    async def scenario() -> None:
        async with pair(kind, tmp_path) as (link, _peer):
            waiting = asyncio.create_task(link.recv())
            await asyncio.sleep(0)
            link.close()
            link.close()
            assert await waiting is None
            assert link.closed and not link.up
            assert await link.recv(0.01) is None
            with pytest.raises(LinkError, match="closed link"):
                link.send(b"late")

    run(scenario)


def test_any_byte_passes_unchanged(kind: str, tmp_path: Path) -> None:
    """Links carry bytes, not packets: junk, NULs and stray magic bytes arrive as sent."""

    async def scenario() -> None:
        async with pair(kind, tmp_path) as (link, peer):
            junk = bytes(range(256)) + b"\xfd\x09\x00" + bytes(100)
            assert link.send(junk)
            got = b""
            deadline = time.monotonic() + 5.0
            while len(got) < len(junk) and time.monotonic() < deadline:
                got += await peer.recv(0.5) or b""
            assert got == junk

    run(scenario)


def test_a_flood_never_grows_the_receive_queue_past_its_bound(kind: str, tmp_path: Path) -> None:
    async def scenario() -> None:
        async with pair(kind, tmp_path) as (link, peer):
            # The bounds under test, small enough to reach: a stream merges chunks.
            peer._queue_chunks, peer._queue_bytes = 8, 2000
            for _ in range(100):
                link.send(b"x" * 100)
                await asyncio.sleep(0)
            await until(lambda: peer.stats.dropped_rx > 0)
            assert len(peer._queue) <= 8 and peer._queued_bytes <= 2000
            first = await peer.recv(0.5)
            assert first is not None and set(first) == {ord("x")}  # the oldest are the kept

    run(scenario)


def test_send_never_blocks_on_a_peer_that_does_not_read(kind: str, tmp_path: Path) -> None:
    async def scenario() -> None:
        async with pair(kind, tmp_path) as (link, _peer):
            chunk = b"y" * 1024
            before = link.stats.sent + link.stats.dropped_tx
            started = time.perf_counter()
            results = [link.send(chunk) for _ in range(4000)]  # 4 MB, never read
            assert time.perf_counter() - started < 2.0
            if link.stream and not isinstance(link, LoopbackLink):
                assert not all(results) and link.stats.dropped_tx > 0  # back-pressure said
            assert link.stats.sent + link.stats.dropped_tx - before == 4000

    run(scenario)


# --- what only some links do -------------------------------------------------------------------


def test_urls_parse_or_give_one_line_reasons() -> None:
    assert str(parse_url("udp:0.0.0.0:14550")) == "udpin:0.0.0.0:14550"  # as pymavlink reads it
    assert str(parse_url("tcp:192.168.2.2:5760")) == "tcp:192.168.2.2:5760"
    serial = parse_url("/dev/serial/by-id/usb-ArduPilot_fmuv3-if00:115200")
    assert (serial.scheme, serial.baud) == ("serial", 115200)
    assert parse_url("pty:/tmp/fc").device == "/tmp/fc"
    for text, fragment in [
        ("udpout:127.0.0.1:0", "port must be 1..65535"),
        ("udpin:127.0.0.1:70000", "port must be 0..65535"),
        ("udpout:127.0.0.1", "expected udpin:HOST:PORT"),
        ("ftp:127.0.0.1:21", "expected udpin:HOST:PORT"),
        ("/dev/ttyUSB0", "DEVICE:BAUD"),
        ("/dev/ttyUSB0:fast", "DEVICE:BAUD"),
    ]:
        with pytest.raises(LinkError) as info:
            parse_url(text)
        assert fragment in str(info.value) and "\n" not in str(info.value)
    with pytest.raises(LinkError, match="not usable here"):
        parse_url("tcp:127.0.0.1:5760", supported=("udpin", "udpout"))


def test_opening_what_cannot_be_opened_is_one_line(tmp_path: Path) -> None:
    async def scenario() -> None:
        async with await UdpLink.open("udpin:127.0.0.1:0") as taken:
            port = taken.local_address[1]
            with pytest.raises(LinkError, match="cannot bind"):
                await open_link(f"udpin:127.0.0.1:{port}")
        with pytest.raises(LinkError, match="cannot open"):
            await open_link(f"{tmp_path / 'no-such-tty'}:57600")
        with pytest.raises(LinkError, match="inside one process"):
            await open_link("loopback:x")

    run(scenario)


def test_a_listening_udp_link_serves_every_recent_peer_up_to_its_bound() -> None:
    async def scenario() -> None:
        async with await UdpLink.open("udpin:127.0.0.1:0", max_peers=2) as server:
            port = server.local_address[1]
            clients = [await UdpLink.open(f"udpout:127.0.0.1:{port}") for _ in range(3)]
            try:
                for client in clients:
                    client.send(b"heartbeat")
                await until(lambda: server.stats.received + server.stats.peers_refused >= 3)
                assert server.stats.peers_refused == 1
                assert any("refused" in line for line in server.take_events())
                server.send(b"telemetry")
                assert await clients[0].recv(2.0) == b"telemetry"
                assert await clients[1].recv(2.0) == b"telemetry"  # not only the last heard
                assert await clients[2].recv(0.1) is None  # past the bound: not served
            finally:
                for client in clients:
                    client.close()

    run(scenario)


def test_a_silent_udp_peer_is_forgotten_and_its_slot_freed() -> None:
    async def scenario() -> None:
        async with await UdpLink.open(
            "udpin:127.0.0.1:0", max_peers=1, peer_timeout_s=0.05
        ) as server:
            port = server.local_address[1]
            async with await UdpLink.open(f"udpout:127.0.0.1:{port}") as first:
                first.send(b"a")
                assert await server.recv(2.0) == b"a"
                await asyncio.sleep(0.1)  # the peer's silence is the behaviour under test
                async with await UdpLink.open(f"udpout:127.0.0.1:{port}") as second:
                    second.send(b"b")
                    assert await server.recv(2.0) == b"b"
                    assert server.peers == [second.local_address]

    run(scenario)


def test_a_tcp_client_reconnects_when_its_server_comes_back() -> None:
    async def scenario() -> None:
        server = await TcpServerLink.open("tcpin:127.0.0.1:0")
        port = server.local_address[1]
        client = await TcpClientLink.open(f"tcp:127.0.0.1:{port}", backoff=Backoff(0.02, 0.1))
        try:
            await until(lambda: client.up)
            server.close()
            await until(lambda: not client.up)
            assert not client.send(b"while down")
            server = await TcpServerLink.open(f"tcpin:127.0.0.1:{port}")
            await until(lambda: client.up)
            assert client.stats.reconnects == 1
            events = client.take_events()
            assert any("lost" in e for e in events) and any("connected" in e for e in events)
            client.send(b"back")
            assert await server.recv(2.0) == b"back"
        finally:
            client.close()
            server.close()

    run(scenario)


def test_a_tcp_client_started_before_its_server_connects_later() -> None:
    async def scenario() -> None:
        probe = await TcpServerLink.open("tcpin:127.0.0.1:0")
        port = probe.local_address[1]
        probe.close()
        client = await TcpClientLink.open(f"tcp:127.0.0.1:{port}", backoff=Backoff(0.02, 0.1))
        try:
            assert not client.up and any("retrying" in e for e in client.take_events())
            async with await TcpServerLink.open(f"tcpin:127.0.0.1:{port}") as server:
                await until(lambda: client.up)
                client.send(b"late")
                assert await server.recv(2.0) == b"late"
        finally:
            client.close()

    run(scenario)


def test_a_tcp_server_serves_several_clients_each_its_own_peer() -> None:
    async def scenario() -> None:
        async with await TcpServerLink.open("tcpin:127.0.0.1:0") as server:
            port = server.local_address[1]
            a = await TcpClientLink.open(f"tcp:127.0.0.1:{port}")
            b = await TcpClientLink.open(f"tcp:127.0.0.1:{port}")
            try:
                await until(lambda: len(server.peers) == 2)
                a.send(b"from a")
                first = await server.recv_from(2.0)
                b.send(b"from b")
                second = await server.recv_from(2.0)
                assert first is not None and second is not None and first[1] != second[1]
                server.send(b"to all")
                assert await a.recv(2.0) == b"to all" and await b.recv(2.0) == b"to all"
            finally:
                a.close()
                b.close()

    run(scenario)


def test_an_unplugged_serial_device_is_said_once_and_reopened_when_back(tmp_path: Path) -> None:
    async def scenario() -> None:
        path = tmp_path / "ttyUSB"
        far = await PtyLink.open(f"pty:{path}")
        near = await SerialLink.open(f"{path}:57600", backoff=Backoff(0.02, 0.05))
        try:
            far.send(b"before")
            assert await near.recv(2.0) == b"before"
            far.close()  # the cable is pulled
            await until(lambda: not near.up)
            assert not near.send(b"while unplugged")
            await asyncio.sleep(0.2)  # several reopen attempts fail while it is away
            lost = [e for e in near.take_events() if "lost" in e]
            assert len(lost) == 1
            far = await PtyLink.open(f"pty:{path}")  # plugged back in, same path
            await until(lambda: near.up)
            assert any("back" in e for e in near.take_events())
            far.send(b"after")
            assert await near.recv(2.0) == b"after"
            near.send(b"reply")
            assert await far.recv(2.0) == b"reply"
        finally:
            near.close()
            far.close()
        assert not path.exists()

    run(scenario)


def test_loopback_faults_are_seeded_and_counted() -> None:
    async def scenario() -> None:
        runs = []
        for _ in range(2):
            a, b = LoopbackLink.pair(faults=Faults(drop=0.3, duplicate=0.2), seed=11)
            for i in range(200):
                a.send(bytes([i]))
            got = []
            while (data := b.recv_nowait()) is not None:
                got.append(data[0])
            runs.append(got)
        assert runs[0] == runs[1]  # the same seed, the same faults
        assert len(set(runs[0])) < 200  # some dropped
        assert len(runs[0]) > len(set(runs[0]))  # some duplicated

    run(scenario)


def test_loopback_delay_holds_chunks_back_on_the_loop() -> None:
    async def scenario() -> None:
        a, b = LoopbackLink.pair(faults=Faults(delay_s=0.05))
        a.send(b"later")
        assert b.recv_nowait() is None
        assert await b.recv(2.0) == b"later"

    run(scenario)


def test_a_hub_pairs_links_opened_by_url() -> None:
    async def scenario() -> None:
        hub = LoopbackHub()
        a = await open_link("loopback:fc", loopback=hub)
        b = await open_link("loopback:fc", loopback=hub)
        a.send(b"over")
        assert await b.recv(1.0) == b"over"

    run(scenario)


@pytest.mark.skipif(not hasattr(os, "openpty"), reason="pseudo-terminals are POSIX")
def test_a_pty_refuses_to_replace_a_real_file(tmp_path: Path) -> None:
    async def scenario() -> None:
        path = tmp_path / "not-a-link"
        path.write_text("precious")
        with pytest.raises(LinkError, match="not a symbolic link"):
            await PtyLink.open(f"pty:{path}")
        assert path.read_text() == "precious"

    run(scenario)
