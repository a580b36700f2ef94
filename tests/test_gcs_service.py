"""`GcsService` over real UDP on 127.0.0.1, with the drivers' codec on the vehicle side and
plain pymavlink on the ground-station side."""

from __future__ import annotations

import asyncio
import contextlib
import time
from collections.abc import AsyncIterator
from typing import Any

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mav
from test_gcs_support import HOME, gcs_heartbeat, make_server

from autopilot.gcs.service import GcsLink, GcsService
from drivers.mavlink import Encoder, Parser
from drivers.udp import UdpEndpoint

pytestmark = pytest.mark.timeout(30)
WAIT_S = 5.0  # bound on every wait for a packet


class Gcs:
    """A ground station on a UDP socket: pymavlink packing, a bounded wait for each message."""

    def __init__(self, endpoint: UdpEndpoint) -> None:
        self.endpoint = endpoint
        self.mav = mav.MAVLink(None, srcSystem=255, srcComponent=190)
        self.parser = mav.MAVLink(None)

    def send(self, msg: mav.MAVLink_message) -> None:
        self.endpoint.send(msg.pack(self.mav))

    async def wait_for(self, name: str, count: int = 1) -> list[Any]:
        got: list[Any] = []

        async def collect() -> None:
            while len(got) < count:
                data = await self.endpoint.recv()
                assert data is not None, "link closed"
                for msg in self.parser.parse_buffer(data) or []:
                    if msg.get_type() == name:
                        got.append(msg)

        await asyncio.wait_for(collect(), WAIT_S)
        return got


def item(seq: int) -> mav.MAVLink_mission_item_int_message:
    lat = round((HOME[0] + 0.001 * seq) * 1e7)
    frame = mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    return mav.MAVLink_mission_item_int_message(
        1, 1, seq, frame, 16, 0, 1, 0, 0, 0, 0, lat, round(HOME[1] * 1e7), 0.0, 0
    )


@contextlib.asynccontextmanager
async def running(*urls: str) -> AsyncIterator[tuple[GcsService, list[UdpEndpoint], list[Any]]]:
    server, _ = make_server()
    endpoints = [await UdpEndpoint.open(url) for url in urls]
    tapped: list[Any] = []
    links = [
        GcsLink(e, Encoder(1, 1), Parser(), tap=lambda data, out: tapped.append((out, data)))
        for e in endpoints
    ]
    service = GcsService(server, links, time.monotonic, period_s=0.02)
    task = asyncio.create_task(service.run())
    try:
        yield service, endpoints, tapped
    finally:
        for endpoint in endpoints:
            endpoint.close()
        await asyncio.wait_for(task, WAIT_S)


def test_a_ground_station_connects_fetches_params_and_uploads_a_mission() -> None:
    async def scenario() -> None:
        async with running("udpin:127.0.0.1:0") as (service, (vehicle_end,), tapped):
            port = vehicle_end.local_address[1]
            async with await UdpEndpoint.open(f"udpout:127.0.0.1:{port}") as gcs_end:
                gcs = Gcs(gcs_end)
                gcs.send(gcs_heartbeat())
                (hb,) = await gcs.wait_for("HEARTBEAT")
                assert (hb.type, hb.autopilot, hb.get_srcSystem()) == (11, 3, 1)
                await gcs.wait_for("GLOBAL_POSITION_INT", 3)
                gcs.send(mav.MAVLink_param_request_list_message(1, 1))
                values = await gcs.wait_for("PARAM_VALUE", len(service.server._params._params))
                assert sorted(v.param_index for v in values) == list(range(len(values)))
                gcs.send(mav.MAVLink_mission_count_message(1, 1, 2, 0))
                for seq in range(2):
                    (request,) = await gcs.wait_for("MISSION_REQUEST_INT")
                    assert request.seq == seq
                    gcs.send(item(seq))
                (ack,) = await gcs.wait_for("MISSION_ACK")
                assert ack.type == mav.MAV_MISSION_ACCEPTED
                assert len(service.server.mission) == 2
                since = service.server.seconds_since_gcs_heartbeat(time.monotonic())
                assert since is not None and since < WAIT_S
        assert any(out for out, _ in tapped) and any(not out for out, _ in tapped)
        assert service.ticks > 0

    asyncio.run(scenario())


def test_an_outbound_link_streams_before_anyone_speaks() -> None:
    async def scenario() -> None:
        async with await UdpEndpoint.open("udpin:127.0.0.1:0") as listener:
            port = listener.local_address[1]
            async with running(f"udpout:127.0.0.1:{port}"):
                gcs = Gcs(listener)
                heartbeats = await gcs.wait_for("HEARTBEAT", 2)
                assert all(hb.custom_mode == 4 for hb in heartbeats)

    asyncio.run(scenario())
