"""MAVSDK-Python 4.x against the real autopilot and simulator (issue 12, item 10).

MAVSDK 4 is the native binding (libcmavsdk, in process; no mavsdk_server).
The simulator runs at 10x real time outside lockstep, MAVSDK is the only ground
station (system id 245, so SYSID_MYGCS = 245 makes its heartbeats the ones the
GCS failsafe counts, as the README advises). Asserted: telemetry (health,
position, home), a parameter read, set and read back, a MissionRaw upload and
download identical, the mission flown and seen progressing item by item to the
end, then hold, RTL and goto, each seen as the flight mode MAVSDK reports.
Cost: about 15 s.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import AsyncIterator, Callable
from pathlib import Path
from typing import Any, TypeVar

import pytest
from autopilot_harness import free_udp_port
from gcs_clients import Boat

pytestmark = pytest.mark.timeout(180)
mavsdk = pytest.importorskip("mavsdk.asyncio", reason="MAVSDK-Python 4.x is a test dependency")
from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission_raw import MissionItem, MissionRawAsync  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync  # noqa: E402

SPEEDUP = 10.0
T = TypeVar("T")


async def first(stream: AsyncIterator[T], done: Callable[[T], bool], timeout_s: float) -> T:
    """The first value of a MAVSDK subscription that satisfies `done`, within a deadline."""

    async def look() -> T:
        async for value in stream:
            if done(value):
                return value
        raise AssertionError("the subscription ended")

    return await asyncio.wait_for(look(), timeout_s)


def fields(item: Any) -> tuple[Any, ...]:
    """What a mission item says, without `current` (the vehicle's state, not the mission's)."""
    return (item.seq, item.frame, item.command, item.autocontinue, item.param1, item.param2,
            item.param3, item.param4, item.x, item.y, item.z, item.mission_type)  # fmt: skip


async def session(port: int) -> dict[str, Any]:
    seen: dict[str, Any] = {}
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as sdk:
        await sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        system = await sdk.first_autopilot(20.0)
        assert system is not None, "MAVSDK found no autopilot"
        telemetry = TelemetryAsync(system)
        health = await first(
            telemetry.subscribe_health(),
            # Armable too: arming waits for ARMING_INNOV_S of settled innovations, as QGC's
            # "Ready to arm" does.
            lambda h: h.is_global_position_ok and h.is_home_position_ok and h.is_armable,
            20.0,
        )
        seen["health"] = health
        seen["position"] = await telemetry.position()
        home = await telemetry.home()
        seen["home"] = home

        params = ParamAsync(system)
        seen["WP_SPEED before"] = await params.get_param_float("WP_SPEED")
        await params.set_param_float("WP_SPEED", 2.0)
        seen["WP_SPEED after"] = await params.get_param_float("WP_SPEED")

        lat, lon = round(home.latitude_deg * 1e7), round(home.longitude_deg * 1e7)
        items = [
            MissionItem(0, 0, 16, 1, 1, 0.0, 0.0, 0.0, 0.0, lat, lon, 0.0, 0),
            MissionItem(1, 6, 16, 0, 1, 0.0, 0.0, 0.0, 0.0, lat + 1800, lon, 0.0, 0),
            MissionItem(2, 6, 16, 0, 1, 0.0, 0.0, 0.0, 0.0, lat + 1800, lon + 2300, 0.0, 0),
        ]
        mission = MissionRawAsync(system)
        await mission.upload_mission(items)
        downloaded = await mission.download_mission()
        seen["uploaded"] = [fields(i) for i in items]
        seen["downloaded"] = [fields(i) for i in downloaded]

        action = ActionAsync(system)
        await action.arm()
        progress: list[int] = []
        started = time.monotonic()
        await mission.start_mission()

        def record(p: Any) -> bool:
            if not progress or p.current != progress[-1]:
                progress.append(p.current)
            return p.current == p.total

        await first(mission.subscribe_mission_progress(), record, 30.0)
        seen["progress"] = progress
        seen["mission wall s"] = time.monotonic() - started

        modes = []
        for command, expected in (
            (action.hold, FlightMode.HOLD),
            (action.return_to_launch, FlightMode.RETURN_TO_LAUNCH),
            (lambda: action.goto_location(home.latitude_deg + 1e-4, home.longitude_deg, 0, 0),
             FlightMode.OFFBOARD),  # GUIDED, as MAVSDK names ArduPilot's
        ):  # fmt: skip
            await command()
            mode = await first(telemetry.subscribe_flight_mode(), lambda m, e=expected: m == e, 5.0)
            modes.append(mode)
        seen["modes"] = modes
        await action.disarm()
    return seen


def test_mavsdk_telemetry_parameters_mission_and_actions(tmp_path: Path) -> None:
    port = free_udp_port()
    with Boat(
        tmp_path / "boat", [f"udpout:127.0.0.1:{port}"], speedup=SPEEDUP,
        autopilot_args=["--param", "SYSID_MYGCS=245"],
    ) as boat:  # fmt: skip
        seen = asyncio.run(session(port))
        codes = boat.stop()
    assert codes == (0, 0), boat.output()
    home = seen["home"]
    assert math.isclose(home.latitude_deg, 37.9838, abs_tol=1e-3)
    assert (
        math.dist(
            (seen["position"].latitude_deg, seen["position"].longitude_deg),
            (home.latitude_deg, home.longitude_deg),
        )
        < 1e-4
    )  # within about 10 m of home at rest
    assert seen["WP_SPEED before"] == 1.5 and seen["WP_SPEED after"] == 2.0
    assert seen["downloaded"] == seen["uploaded"]
    assert seen["progress"][-1] == 3 and len(seen["progress"]) >= 2, seen["progress"]
    assert seen["modes"] == [FlightMode.HOLD, FlightMode.RETURN_TO_LAUNCH, FlightMode.OFFBOARD]
    assert "GCS lost" not in boat.output()
    print(f"\nMAVSDK: mission progress {seen['progress']} in {seen['mission wall s']:.1f} s wall")
