"""Waiting for a lockstep peer by polling: `UdpLink.poll` and `AdaptiveSpin`."""

from __future__ import annotations

import asyncio
import contextlib
import os
import time
from collections.abc import AsyncIterator
from typing import cast

import pytest

from drivers.links import AdaptiveSpin, UdpLink, spinning_pays


def run(coro_fn):
    return asyncio.run(asyncio.wait_for(coro_fn(), 10.0))


@contextlib.asynccontextmanager
async def server_and_client() -> AsyncIterator[tuple[UdpLink, UdpLink]]:
    """A listening endpoint and one sending to it."""
    async with await UdpLink.open("udpin:127.0.0.1:0") as server:
        port = server.local_address[1]
        async with await UdpLink.open(f"udpout:127.0.0.1:{port}") as client:
            yield server, client


async def loop_reads(endpoint: UdpLink, count: int) -> None:
    """Let the event loop turn until its transport has read `count` datagrams in all
    (run() bounds the wait)."""
    while endpoint.stats.received < count:
        await asyncio.sleep(0)


def test_poll_returns_a_datagram_already_sent_and_learns_the_udpin_peer():
    async def scenario() -> None:
        async with server_and_client() as (server, client):
            client.send(b"frame")
            assert server.poll(1.0) == b"frame"
            assert server.stats.received == 1
            assert server.send(b"answer")  # the peer was learnt from the polled datagram
            assert client.poll(1.0) == b"answer"

    run(scenario)


def test_poll_gives_up_after_its_budget_and_the_loop_still_receives_later():
    async def scenario() -> None:
        async with await UdpLink.open("udpin:127.0.0.1:0") as server:
            port = server.local_address[1]
            started = time.perf_counter()
            assert server.poll(0.002) is None
            assert time.perf_counter() - started < 1.0  # bounded, not a blocking read
            async with await UdpLink.open(f"udpout:127.0.0.1:{port}") as client:
                client.send(b"late")
                assert await server.recv(2.0) == b"late"  # the transport reads as before

    run(scenario)


def test_poll_hands_out_queued_datagrams_first_in_order():
    async def scenario() -> None:
        async with server_and_client() as (server, client):
            client.send(b"one")
            await loop_reads(server, 1)  # the loop's reader queues it (nobody is waiting)
            client.send(b"two")
            first = server.poll(1.0)
            second = server.poll(1.0)
            assert (first, second) == (b"one", b"two")

    run(scenario)


def test_poll_on_a_closed_endpoint_returns_none():
    async def scenario() -> None:
        endpoint = await UdpLink.open("udpin:127.0.0.1:0")
        endpoint.close()
        assert endpoint.poll(0.01) is None

    run(scenario)


class _Scripted:
    """An endpoint whose polls return the given answers in turn."""

    def __init__(self, answers: list[bytes | None]) -> None:
        self.answers = answers
        self.polls = 0

    def poll(self, budget_s: float, watch: object = ()) -> bytes | None:
        self.polls += 1
        return self.answers.pop(0)


@pytest.mark.skipif(not spinning_pays(), reason="needs two cores: spinning is off on one")
def test_adaptive_spin_stops_after_a_miss_and_resumes_after_a_quick_answer():
    spin = AdaptiveSpin(0.002)
    script = _Scripted([b"a", None, b"b"])
    endpoint = cast(UdpLink, script)
    assert spin.poll(endpoint) == b"a"
    assert spin.poll(endpoint) is None  # a miss: the budget was burnt once
    assert spin.poll(endpoint) is None and script.polls == 2  # off: no poll at all
    spin.answered_after(0.010)  # a slow answer keeps it off
    assert spin.poll(endpoint) is None and script.polls == 2
    spin.answered_after(0.0005)  # a quick one turns it back on
    assert spin.poll(endpoint) == b"b" and script.polls == 3
    assert (spin.hits, spin.misses) == (2, 1)


def test_adaptive_spin_with_no_budget_never_polls():
    spin = AdaptiveSpin(0.0)
    script = _Scripted([b"a"])
    spin.answered_after(0.0)
    assert spin.poll(cast(UdpLink, script)) is None and script.polls == 0


def test_the_event_loop_gets_a_turn_once_a_millisecond_while_answers_come_by_polling(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    now = [100.0]
    monkeypatch.setattr(time, "perf_counter", lambda: now[0])
    spin = AdaptiveSpin(0.002)
    assert not spin.loop_due()  # the loop has just run
    now[0] += 0.0005
    assert not spin.loop_due()
    now[0] += 0.0006
    assert spin.loop_due()
    assert not spin.loop_due()  # its turn resets the wait


def test_a_poll_ends_as_soon_as_a_watched_endpoint_has_something_to_read():
    async def scenario() -> None:
        async with (
            await UdpLink.open("udpin:127.0.0.1:0") as sim,
            await UdpLink.open("udpin:127.0.0.1:0") as gcs,
            await UdpLink.open(f"udpout:127.0.0.1:{gcs.local_address[1]}") as station,
        ):
            assert not gcs.pending()
            station.send(b"command")
            started = time.perf_counter()
            spin = AdaptiveSpin(5.0)  # a budget far longer than the test may take
            assert spin.poll(sim, [gcs]) is None
            assert time.perf_counter() - started < 1.0
            assert (spin.interrupted and spin.misses == 0) or not spinning_pays()
            assert gcs.pending()  # still there for its own task
            assert await gcs.recv(1.0) == b"command"
            assert not gcs.pending()

    run(scenario)


def test_spinning_needs_two_usable_cores_and_works_out_cores_without_affinity(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(os, "sched_getaffinity", lambda pid: {0}, raising=False)
    assert not spinning_pays()
    assert AdaptiveSpin(0.002).budget_s == 0.0
    monkeypatch.delattr(os, "sched_getaffinity", raising=False)  # as on macOS
    monkeypatch.setattr(os, "cpu_count", lambda: 4)
    assert spinning_pays()
    assert AdaptiveSpin(0.002).budget_s == 0.002


def test_a_watched_endpoint_comes_first_even_with_a_datagram_of_its_own_waiting():
    async def scenario() -> None:
        async with (
            await UdpLink.open("udpin:127.0.0.1:0") as sim,
            await UdpLink.open("udpin:127.0.0.1:0") as gcs,
            await UdpLink.open(f"udpout:127.0.0.1:{sim.local_address[1]}") as simulator,
            await UdpLink.open(f"udpout:127.0.0.1:{gcs.local_address[1]}") as station,
        ):
            station.send(b"command")
            simulator.send(b"frame")
            assert sim.poll(1.0, [gcs]) is None  # the command first
            assert await gcs.recv(1.0) == b"command"
            assert sim.poll(1.0, [gcs]) == b"frame"  # then the frame, not lost

    run(scenario)
