"""`python -m sitl.scenario FILE.toml --json`: one scenario, end to end, measured.

Starts the real simulator and the real autopilot as two processes talking over
UDP in lockstep, as fast as they go; then acts as a ground station over
MAVLink 2: uploads the scenario's mission, waits until the vehicle is
armable, arms, switches to AUTO, and follows the run until the mission is
complete or the scenario's time is up. Ground-station heartbeats go out once a
second of the vehicle's time (as a GCS would at 1x), and stop during any
`gcs_link_loss` fault. Then both processes are stopped and the run is scored
against the simulator's ground truth (CONTRACT.md lists the JSON keys).
"""

from __future__ import annotations

import asyncio
import json
import math
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from drivers.cli import ArgumentParser, fail
from drivers.geo import LocalFrame
from drivers.mavlink import Encoder, MAVLinkMessage, Parser
from drivers.tomlconfig import ConfigError, read_toml
from drivers.udp import LinkError, UdpEndpoint
from sitl.cli import Scenario, load_scenario
from sitl.launch import Process, free_udp_port
from sitl.scenario_metrics import (
    LegSpan,
    cross_track_stats,
    heading_rms_deg,
    position_rms,
    read_truth,
)

PROG = "python -m sitl.scenario"
GCS_SYSID, GCS_COMPID = 255, 190
VEHICLE_SYSID = 1
AUTO = 10
PREARM_CHECK_BIT = mav.MAV_SYS_STATUS_PREARM_CHECK
REQUEST_RETRY_S = 2.0
GCS_HEARTBEAT = mav.MAVLink_heartbeat_message(
    mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, mav.MAV_STATE_ACTIVE, 3
)  # wall time between repeats of an unanswered request


@dataclass(frozen=True)
class Waypoint:
    north_m: float
    east_m: float
    speed_mps: float | None


def load_mission(path: str | Path) -> tuple[Waypoint, ...]:
    data = read_toml(path)
    entries = data.get("mission", [])
    if not isinstance(entries, list) or not entries:
        raise ConfigError(f"{path}: mission: at least one [[mission]] waypoint is needed")
    waypoints = []
    for i, entry in enumerate(entries):
        where = f"{path}: mission[{i}]"
        if not isinstance(entry, dict):
            raise ConfigError(f"{where}: must be a table")
        unknown = sorted(set(entry) - {"north_m", "east_m", "speed_mps"})
        if unknown:
            raise ConfigError(f"{where}.{unknown[0]}: unknown key")
        values = {}
        for key in ("north_m", "east_m", "speed_mps"):
            value = entry.get(key)
            if value is None:
                if key != "speed_mps":
                    raise ConfigError(f"{where}.{key}: missing")
                continue
            if (
                isinstance(value, bool)
                or not isinstance(value, int | float)
                or not math.isfinite(value)
            ):
                raise ConfigError(f"{where}.{key}: must be a number, got {value!r}")
            values[key] = float(value)
        speed = values.get("speed_mps")
        if speed is not None and not 0.0 < speed <= 10.0:
            raise ConfigError(f"{where}.speed_mps: must be in (0, 10], got {speed}")
        waypoints.append(Waypoint(values["north_m"], values["east_m"], speed))
    return tuple(waypoints)


def mission_items(scenario: Scenario, waypoints: Sequence[Waypoint]) -> list[MAVLinkMessage]:
    """MISSION_ITEM_INTs: home at 0 (ArduPilot's rule), a DO_CHANGE_SPEED before a leg's speed."""
    frame = LocalFrame(scenario.home.lat_deg, scenario.home.lon_deg)
    items: list[MAVLinkMessage] = []

    def add(
        command: int, mav_frame: int, params: tuple[float, ...], lat: float, lon: float
    ) -> None:
        items.append(
            mav.MAVLink_mission_item_int_message(
                VEHICLE_SYSID,
                1,
                len(items),
                mav_frame,
                command,
                0,
                1,
                *params,
                round(lat * 1e7),
                round(lon * 1e7),
                0.0,
                mav.MAV_MISSION_TYPE_MISSION,
            )
        )

    add(mav.MAV_CMD_NAV_WAYPOINT, 0, (0, 0, 0, 0), scenario.home.lat_deg, scenario.home.lon_deg)
    for wp in waypoints:
        if wp.speed_mps is not None:
            add(mav.MAV_CMD_DO_CHANGE_SPEED, 2, (1, wp.speed_mps, -1, 0), 0.0, 0.0)
        lat, lon, _ = frame.to_geodetic(wp.north_m, wp.east_m)
        add(mav.MAV_CMD_NAV_WAYPOINT, 3, (0, 0, 0, 0), lat, lon)
    return items


@dataclass
class Observed:
    """What the ground station saw, on the vehicle's clock (microseconds)."""

    positions: list[tuple[int, float, float]] = field(default_factory=list)  # t, lat, lon
    attitudes: list[tuple[int, float]] = field(default_factory=list)  # t, yaw
    gps: list[tuple[int, float, float]] = field(default_factory=list)
    reached: dict[int, int] = field(default_factory=dict)  # seq -> t
    statustext: list[str] = field(default_factory=list)
    auto_start_usec: int | None = None


class GroundStation:
    def __init__(self, endpoint: UdpEndpoint) -> None:
        self.endpoint = endpoint
        self.encoder = Encoder(GCS_SYSID, GCS_COMPID)
        self.parser = Parser()
        self.time_usec = 0  # the vehicle's time, from time_boot_ms
        self.heartbeat: MAVLinkMessage | None = None
        self.sys_status: MAVLinkMessage | None = None

    def send(self, msg: MAVLinkMessage) -> None:
        self.endpoint.send(self.encoder.encode(msg))

    async def receive(self, timeout_s: float) -> list[MAVLinkMessage]:
        datagram = await self.endpoint.recv(timeout_s)
        if datagram is None:
            return []
        messages = self.parser.feed(datagram)
        for msg in messages:
            boot_ms = getattr(msg, "time_boot_ms", None)
            if boot_ms is not None and msg.get_srcSystem() == VEHICLE_SYSID:
                self.time_usec = max(self.time_usec, int(boot_ms) * 1000)
            kind = msg.get_type()
            if kind == "HEARTBEAT" and msg.get_srcSystem() == VEHICLE_SYSID:
                self.heartbeat = msg
            elif kind == "SYS_STATUS":
                self.sys_status = msg
        return messages

    @property
    def armed(self) -> bool:
        hb = self.heartbeat
        return hb is not None and bool(hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> int | None:
        return None if self.heartbeat is None else int(self.heartbeat.custom_mode)

    @property
    def armable(self) -> bool:
        status = self.sys_status
        return status is not None and bool(status.onboard_control_sensors_health & PREARM_CHECK_BIT)


class Runner:
    def __init__(
        self,
        path: Path,
        scenario: Scenario,
        waypoints: Sequence[Waypoint],
        work_dir: Path,
        params: Sequence[str],
    ) -> None:
        self.path = path
        self.scenario = scenario
        self.waypoints = waypoints
        self.work_dir = work_dir
        self.params = params
        self.items = mission_items(scenario, waypoints)
        self.nav_seqs = [
            item.seq for item in self.items[1:] if item.command == mav.MAV_CMD_NAV_WAYPOINT
        ]
        self.observed = Observed()
        self.faults = [f for f in scenario.faults if f.kind == "gcs_link_loss"]
        self.failure: str | None = None

    def _gcs_link_down(self, time_usec: int) -> bool:
        t = time_usec * 1e-6
        return any(f.start_s <= t < f.start_s + f.duration_s for f in self.faults)

    async def run(self) -> dict[str, Any]:
        sim_port, gcs_port = free_udp_port(), free_udp_port()
        truth_path = self.work_dir / "truth.csv"
        log_dir = self.work_dir / "logs"
        duration = self.scenario.duration_s or 300.0
        endpoint = await UdpEndpoint.open(f"udpin:127.0.0.1:{gcs_port}")
        gs = GroundStation(endpoint)
        param_args = [arg for p in self.params for arg in ("--param", p)]
        autopilot = Process(
            "autopilot",
            [
                "-m",
                "autopilot",
                "--sim",
                f"udpin:127.0.0.1:{sim_port}",
                "--gcs",
                f"udpout:127.0.0.1:{gcs_port}",
                "--log-dir",
                str(log_dir),
                *param_args,
            ],
            self.work_dir / "autopilot.out",
        )
        sim = Process(
            "sitl",
            [
                "-m",
                "sitl",
                "--lockstep",
                "--connect",
                f"udpout:127.0.0.1:{sim_port}",
                "--scenario",
                str(self.path),
                "--truth",
                str(truth_path),
                "--duration",
                repr(duration),
            ],
            self.work_dir / "sitl.out",
        )
        wall_start = time.monotonic()
        try:
            await self._fly(gs, sim, autopilot)
        finally:
            wall_time = time.monotonic() - wall_start
            sim.stop()
            autopilot.stop()
            endpoint.close()
        if self.failure is None and sim.returncode not in (0, None):
            self.failure = f"simulator exited {sim.returncode}: {sim.tail(1)}"
        return self._score(truth_path, log_dir, wall_time, autopilot)

    async def _fly(self, gs: GroundStation, sim: Process, autopilot: Process) -> None:
        phase = "connect"
        last_request = -math.inf
        next_heartbeat_usec = 0
        wall_deadline = time.monotonic() + max(120.0, (self.scenario.duration_s or 300.0))
        last_seq = self.nav_seqs[-1]
        frame = LocalFrame(self.scenario.home.lat_deg, self.scenario.home.lon_deg)
        while sim.returncode is None:
            if autopilot.returncode is not None:
                self.failure = f"autopilot exited {autopilot.returncode}: {autopilot.tail(1)}"
                return
            if time.monotonic() > wall_deadline:
                self.failure = "the run took longer than its wall-clock limit"
                return
            for msg in await gs.receive(0.2):
                self._observe(gs, msg, frame)
                kind = msg.get_type()
                if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and phase == "upload":
                    if 0 <= msg.seq < len(self.items):
                        gs.send(self.items[msg.seq])
                elif kind == "MISSION_ACK" and phase == "upload":
                    if msg.type != mav.MAV_MISSION_ACCEPTED:
                        self.failure = f"mission refused (MISSION_ACK type {msg.type})"
                        return
                    phase, last_request = "arm", -math.inf
            now_usec = gs.time_usec
            if now_usec >= next_heartbeat_usec:
                if not self._gcs_link_down(now_usec):
                    gs.send(GCS_HEARTBEAT)
                next_heartbeat_usec = now_usec + 1_000_000
            wall = time.monotonic()
            retry = wall - last_request > REQUEST_RETRY_S
            if phase == "connect" and gs.heartbeat is not None:
                phase = "upload"
            if phase == "upload" and retry:
                gs.send(
                    mav.MAVLink_mission_count_message(
                        VEHICLE_SYSID, 1, len(self.items), mav.MAV_MISSION_TYPE_MISSION
                    )
                )
                last_request = wall
            elif phase == "arm":
                if gs.armed:
                    phase, last_request = "auto", -math.inf
                elif gs.armable and retry:
                    gs.send(_command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1))
                    last_request = wall
            elif phase == "auto":
                if gs.mode == AUTO:
                    self.observed.auto_start_usec = gs.time_usec
                    phase = "running"
                elif retry:
                    gs.send(
                        _command(
                            mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AUTO
                        )
                    )
                    last_request = wall
            elif phase == "running" and last_seq in self.observed.reached:
                return

    def _observe(self, gs: GroundStation, msg: MAVLinkMessage, frame: LocalFrame) -> None:
        kind = msg.get_type()
        obs = self.observed
        if kind == "GLOBAL_POSITION_INT" and msg.lat != 0:
            n, e, _ = frame.to_ned(msg.lat * 1e-7, msg.lon * 1e-7)
            obs.positions.append((msg.time_boot_ms * 1000, n, e))
        elif kind == "ATTITUDE":
            obs.attitudes.append((msg.time_boot_ms * 1000, float(msg.yaw)))
        elif kind == "GPS_RAW_INT" and msg.fix_type >= 3:
            n, e, _ = frame.to_ned(msg.lat * 1e-7, msg.lon * 1e-7)
            obs.gps.append((int(msg.time_usec), n, e))
        elif kind == "MISSION_ITEM_REACHED":
            obs.reached.setdefault(int(msg.seq), gs.time_usec)
        elif kind == "STATUSTEXT":
            obs.statustext.append(msg.text)

    def _score(
        self, truth_path: Path, log_dir: Path, wall_time: float, autopilot: Process
    ) -> dict[str, Any]:
        obs = self.observed
        summary_path = log_dir / "summary.json"
        summary: dict[str, Any] = {}
        if summary_path.exists():
            summary = json.loads(summary_path.read_text(encoding="utf-8"))
        reached = [seq for seq in self.nav_seqs if seq in obs.reached]
        result: dict[str, Any] = {
            "waypoints_total": len(self.nav_seqs),
            "waypoints_reached": len(reached),
            "mission_complete": len(reached) == len(self.nav_seqs),
        }
        xt_rms = xt_max = pos_rms = hdg_rms = gps_rms = math.nan
        sim_time = 0.0
        if truth_path.exists() and truth_path.stat().st_size > 0:
            truth = read_truth(truth_path)
            sim_time = float(truth.time_usec[-1]) * 1e-6 if truth.time_usec.size else 0.0
            start = obs.auto_start_usec
            if start is not None:
                end = int(truth.time_usec[-1])
                legs = self._legs(truth, start, end)
                xt_rms, xt_max, _ = cross_track_stats(truth, legs)
                pos_rms, _ = position_rms(truth, [p for p in obs.positions if p[0] >= start])
                hdg_rms, _ = heading_rms_deg(truth, [a for a in obs.attitudes if a[0] >= start])
                gps_rms, _ = position_rms(truth, [g for g in obs.gps if g[0] >= start])
        result |= {
            "cross_track_rms_m": _round(xt_rms),
            "cross_track_max_m": _round(xt_max),
            "sim_time_s": round(sim_time, 3),
            "wall_time_s": round(wall_time, 3),
            "realtime_factor": round(sim_time / wall_time, 1) if wall_time > 0 else None,
            "estimator_position_rms_m": _round(pos_rms),
            "estimator_heading_rms_deg": _round(hdg_rms),
            "gps_position_rms_m": _round(gps_rms),
            "control_overruns": summary.get("control_overruns"),
            "tlog": summary.get("tlog"),
            "truth_csv": str(truth_path),
            "reached_at_s": {str(s): round(t * 1e-6, 2) for s, t in sorted(obs.reached.items())},
        }
        if self.failure is not None:
            result["failure"] = self.failure
        return result

    def _legs(self, truth: Any, start_usec: int, end_usec: int) -> list[LegSpan]:
        """Each leg from the previous waypoint (or where AUTO began) to the next, in its span."""
        n0, e0, _ = truth.at([float(start_usec)])
        previous = (float(n0[0]), float(e0[0]))
        t0 = start_usec
        legs = []
        for seq, wp in zip(self.nav_seqs, self.waypoints, strict=True):
            t1 = self.observed.reached.get(seq, end_usec)
            legs.append(LegSpan(previous, (wp.north_m, wp.east_m), t0, t1))
            if seq not in self.observed.reached:
                break
            previous, t0 = (wp.north_m, wp.east_m), t1
        return legs


def _command(command: int, p1: float = 0.0, p2: float = 0.0) -> MAVLinkMessage:
    return mav.MAVLink_command_long_message(VEHICLE_SYSID, 1, command, 0, p1, p2, 0, 0, 0, 0, 0)


def _round(x: float) -> float | None:
    return None if not math.isfinite(x) else round(x, 3)


def plot_run(result: dict[str, Any], waypoints: Sequence[Waypoint], path: Path) -> None:
    """The true track against the mission's legs, north up."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    truth = read_truth(result["truth_csv"])
    fig, ax = plt.subplots(figsize=(7, 7))
    ax.plot(truth.east_m, truth.north_m, "-", label="true track")
    east = [0.0] + [w.east_m for w in waypoints]
    north = [0.0] + [w.north_m for w in waypoints]
    ax.plot(east, north, "k--o", label="mission")
    for i, w in enumerate(waypoints, start=1):
        ax.annotate(str(i), (w.east_m, w.north_m), textcoords="offset points", xytext=(6, 6))
    ax.set_xlabel("east [m]")
    ax.set_ylabel("north [m]")
    ax.set_aspect("equal")
    ax.grid(True)
    ax.legend(loc="best")
    ax.set_title(
        f"cross-track RMS {result['cross_track_rms_m']} m, max {result['cross_track_max_m']} m; "
        f"{result['waypoints_reached']}/{result['waypoints_total']} waypoints"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(
        prog=PROG,
        description="Fly one scenario: the real simulator and autopilot over UDP in lockstep, "
        "the mission uploaded over MAVLink, scored against ground truth.",
    )
    parser.add_argument("scenario", metavar="FILE.toml", help="scenario file (see CONTRACT.md)")
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    parser.add_argument(
        "--work-dir", metavar="DIR", help="keep the truth CSV, logs and outputs here"
    )
    parser.add_argument("--plot", metavar="FILE.png", help="draw the track against the mission")
    parser.add_argument(
        "--param",
        metavar="NAME=VALUE",
        action="append",
        default=[],
        help="autopilot parameter for this run, e.g. --param WP_SPEED=2 (repeatable)",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    path = Path(args.scenario)
    try:
        scenario = load_scenario(path)
        waypoints = load_mission(path)
    except ConfigError as exc:
        fail(PROG, str(exc))
    work_dir = Path(args.work_dir) if args.work_dir else Path(tempfile.mkdtemp(prefix="jetpilot-"))
    work_dir.mkdir(parents=True, exist_ok=True)
    runner = Runner(path, scenario, waypoints, work_dir, args.param)
    try:
        result = asyncio.run(runner.run())
    except LinkError as exc:
        fail(PROG, str(exc))
    except KeyboardInterrupt:
        return 130
    if args.plot:
        plot_run(result, waypoints, Path(args.plot))
        result["plot"] = args.plot
    if args.json:
        print(json.dumps(result))
    else:
        for key, value in result.items():
            print(f"{key:26} {value}")
    return 0 if "failure" not in result else 1


if __name__ == "__main__":
    sys.exit(main())
