"""`python -m sitl.fc_run`: the whole flight-controller chain, in real time.

The simulator plays the flight controller on a pseudo-terminal (`python -m sitl
--as-fc --connect pty:WORK/ttyFC`), the autopilot reads it as a serial port
(`python -m autopilot --sensors fc --fc WORK/ttyFC:115200 --actuators servo`) and
talks to a ground station on UDP 14550, as on a real boat with the FC on USB.

Without `--fly` it runs until Ctrl-C. With `--fly SCENARIO.toml` it also acts as a
ground station on a port of its own: it uploads the scenario's mission, arms,
engages AUTO, waits for every waypoint (or the scenario's `duration_s`), stops
both processes and prints one JSON object (`--json`) or a summary line:

```
{"waypoints_total": 2, "waypoints_reached": 2, "mission_complete": true,
 "cross_track_rms_m": 0.0, "cross_track_max_m": 0.0, "wall_time_s": 0.0, "work_dir": "..."}
```

Cross-track error comes from the simulator's truth alone (`track_metrics`), so
the same function scores a lockstep HIL run's truth for comparison: the legs
start where the motor first turns (arming in AUTO) and each ends at the true
track's closest approach to its waypoint on its first pass within WP_RADIUS (read
from the autopilot) plus `REACH_MARGIN_M`.
"""

from __future__ import annotations

import asyncio
import json
import signal
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from drivers.cli import ArgumentParser, fail
from drivers.links import LinkError, UdpLink
from drivers.mavlink import MAVLinkMessage
from drivers.tomlconfig import ConfigError
from sitl.cli import load_scenario
from sitl.ground_station import GCS_HEARTBEAT, GroundStation, command_long
from sitl.launch import Process, free_udp_port
from sitl.scenario_metrics import LegSpan, cross_track_stats, read_truth
from sitl.scenario_plan import Plan, load_plan, mission_items

PROG = "python -m sitl.fc_run"
AUTO = 10
STEP_TIMEOUT_S = 30.0
PTY_WAIT_S = 30.0
RPM_MOVING = 100.0
# The autopilot reaches a waypoint by its estimate; the truth may still be a little off.
REACH_MARGIN_M = 2.0


class FlightFailed(Exception):
    """The flight could not go on; one line."""


def track_metrics(
    truth_csv: Path, waypoints: Sequence[tuple[float, float]], radius_m: float
) -> dict[str, Any]:
    """Cross-track RMS and maximum over the legs, from the simulator's truth only."""
    rows = np.genfromtxt(truth_csv, delimiter=",", names=True)
    moving = np.flatnonzero(rows["rpm"] > RPM_MOVING)
    out: dict[str, Any] = {"waypoints_reached": 0, "cross_track_rms_m": None,
                           "cross_track_max_m": None}  # fmt: skip
    if moving.size == 0:
        return out
    i = int(moving[0])
    t = rows["time_usec"]
    previous = (float(rows["north_m"][i]), float(rows["east_m"][i]))
    t0 = float(t[i])
    legs = []
    for north, east in waypoints:
        distance = np.hypot(rows["north_m"] - north, rows["east_m"] - east)
        near = (distance <= radius_m + REACH_MARGIN_M) & (t >= t0)
        first = np.flatnonzero(near)
        if first.size == 0:
            break
        # The first pass by the waypoint: from entering its circle to leaving it again.
        leaving = np.flatnonzero(~near[first[0]:])
        end = first[0] + (leaving[0] if leaving.size else near.size - first[0])
        t1 = float(t[first[0] + int(np.argmin(distance[first[0]:end]))])
        legs.append(LegSpan(previous, (north, east), round(t0), round(t1)))
        previous, t0 = (north, east), t1
    out["waypoints_reached"] = len(legs)
    if legs:
        rms, worst, _ = cross_track_stats(read_truth(truth_csv), legs)
        out["cross_track_rms_m"], out["cross_track_max_m"] = round(rms, 3), round(worst, 3)
    return out


class Chain:
    """The two processes on a pty, and optionally a ground station flying a mission."""

    def __init__(self, work_dir: Path, gcs: Sequence[str], scenario: Path | None,
                 autopilot_args: Sequence[str] = ()) -> None:  # fmt: skip
        self.work_dir = work_dir
        work_dir.mkdir(parents=True, exist_ok=True)
        self.tty = work_dir / "ttyFC"
        self.truth = work_dir / "truth.csv"
        self.scenario = scenario
        self.gcs = list(gcs)
        self.autopilot_args = list(autopilot_args)
        self.sim: Process | None = None
        self.autopilot: Process | None = None

    def start(self, own_gcs_port: int | None = None) -> None:
        sim_args = ["-m", "sitl", "--as-fc", "--connect", f"pty:{self.tty}",
                    "--truth", str(self.truth)]  # fmt: skip
        if self.scenario is not None:
            sim_args += ["--scenario", str(self.scenario)]
        self.sim = Process("sitl", sim_args, self.work_dir / "sitl.out")
        deadline = time.monotonic() + PTY_WAIT_S
        while not self.tty.exists():
            if self.sim.returncode is not None or time.monotonic() > deadline:
                raise FlightFailed(f"the simulator made no pty: {self.sim.tail(2)}")
            time.sleep(0.02)
        gcs = [*self.gcs, *([f"udpout:127.0.0.1:{own_gcs_port}"] if own_gcs_port else [])]
        self.autopilot = Process(
            "autopilot",
            ["-m", "autopilot", "--sensors", "fc", "--fc", f"{self.tty}:115200",
             "--actuators", "servo", "--log-dir", str(self.work_dir / "logs"),
             *(arg for url in gcs for arg in ("--gcs", url)), *self.autopilot_args],
            self.work_dir / "autopilot.out",
        )  # fmt: skip

    def stop(self) -> tuple[int, int]:
        codes = (self.autopilot.stop() if self.autopilot else 0, self.sim.stop() if self.sim else 0)
        return codes


class Flight:
    """A ground station that uploads a mission, arms, engages AUTO and waits for the end."""

    def __init__(self, gs: GroundStation, plan: Plan, home: Any) -> None:
        self.gs = gs
        self.items = mission_items(home, plan.waypoints)
        self.nav = [m.seq for m in self.items[1:] if m.command == mav.MAV_CMD_NAV_WAYPOINT]
        self.reached: set[int] = set()
        self.acks: dict[int, int] = {}
        self.mission_ack: int | None = None
        self.params: dict[str, float] = {}
        self.texts: list[str] = []
        self._beat_at = 0.0

    async def pump(self, timeout_s: float) -> None:
        for msg in await self.gs.receive(timeout_s):
            self._observe(msg)
        now = time.monotonic()
        if now >= self._beat_at:
            self._beat_at = now + 1.0
            self.gs.send(GCS_HEARTBEAT)

    def _observe(self, msg: MAVLinkMessage) -> None:
        kind = msg.get_type()
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST") and msg.seq < len(self.items):
            self.gs.send(self.items[msg.seq])
        elif kind == "MISSION_ACK":
            self.mission_ack = int(msg.type)
        elif kind == "COMMAND_ACK":
            self.acks[int(msg.command)] = int(msg.result)
        elif kind == "MISSION_ITEM_REACHED":
            self.reached.add(int(msg.seq))
        elif kind == "PARAM_VALUE":
            self.params[_text(msg.param_id)] = float(msg.param_value)
        elif kind == "STATUSTEXT":
            self.texts.append(_text(msg.text))

    async def until(self, done: Any, what: str, timeout_s: float = STEP_TIMEOUT_S,
                    resend: MAVLinkMessage | None = None) -> None:  # fmt: skip
        deadline = time.monotonic() + timeout_s
        next_send = 0.0
        while not done():
            now = time.monotonic()
            if now > deadline:
                last = self.texts[-1] if self.texts else "no message"
                raise FlightFailed(f"{what}: not in {timeout_s:g} s ({last})")
            if resend is not None and now >= next_send:
                self.gs.send(resend)
                next_send = now + 1.0
            await self.pump(0.05)

    async def fly(self, timeout_s: float) -> None:
        gs = self.gs
        await self.until(lambda: gs.heartbeat is not None, "a heartbeat from the autopilot")
        await self.until(lambda: "WP_RADIUS" in self.params, "WP_RADIUS",
                         resend=mav.MAVLink_param_request_read_message(1, 1, b"WP_RADIUS", -1))
        await self.until(lambda: self.mission_ack is not None, "mission upload",
                         resend=mav.MAVLink_mission_count_message(1, 1, len(self.items), 0))
        if self.mission_ack != mav.MAV_MISSION_ACCEPTED:
            raise FlightFailed(f"mission refused (MISSION_ACK {self.mission_ack})")
        await self.until(lambda: gs.armable, "armable", 60.0)
        for command, what in ((command_long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1), "arm"),
                              (command_long(mav.MAV_CMD_DO_SET_MODE,
                                            mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, AUTO), "AUTO")):
            self.acks.pop(command.command, None)
            await self.until(lambda c=command.command: c in self.acks, what, resend=command)
            if self.acks[command.command] != mav.MAV_RESULT_ACCEPTED:
                raise FlightFailed(f"{what} refused: {self.texts[-1] if self.texts else ''}")
        await self.until(lambda: self.nav[-1] in self.reached, "the last waypoint", timeout_s)


def _text(value: Any) -> str:
    text = value.decode("ascii", "replace") if isinstance(value, bytes) else str(value)
    return text.rstrip("\x00")


async def fly(chain: Chain, scenario_path: Path) -> dict[str, Any]:
    plan = load_plan(scenario_path)
    scenario = load_scenario(scenario_path)
    port = free_udp_port()
    endpoint = await UdpLink.open(f"udpin:127.0.0.1:{port}")
    started = time.monotonic()
    chain.start(own_gcs_port=port)
    flight = Flight(GroundStation(endpoint), plan, scenario.home)
    failure = None
    try:
        await flight.fly(scenario.duration_s or 120.0)
    except FlightFailed as exc:
        failure = str(exc)
    finally:
        wall = time.monotonic() - started
        codes = chain.stop()
        endpoint.close()
    waypoints = [(w.north_m, w.east_m) for w in plan.waypoints]
    radius = flight.params.get("WP_RADIUS", 2.0)
    result: dict[str, Any] = {
        "waypoints_total": len(waypoints),
        "mission_reached_reported": len(flight.reached & set(flight.nav)),
        "mission_complete": bool(flight.nav) and flight.nav[-1] in flight.reached,
        **track_metrics(chain.truth, waypoints, radius),
        "wall_time_s": round(wall, 3),
        "exit_codes": list(codes),
        "work_dir": str(chain.work_dir),
    }
    if failure is not None:
        result["failure"] = failure
    return result


def build_parser() -> ArgumentParser:
    p = ArgumentParser(prog=PROG, description="The simulator as a flight controller on a pty, "
                       "the autopilot on its serial side (--sensors fc --actuators servo) and a "
                       "ground station on UDP, in real time.")  # fmt: skip
    p.add_argument("--gcs", metavar="URL", action="append",
                   help="the autopilot's ground-station links (default udpout:127.0.0.1:14550)")
    p.add_argument("--fly", metavar="SCENARIO.toml",
                   help="fly this scenario's mission as a ground station, then stop and report")
    p.add_argument("--scenario", metavar="FILE.toml",
                   help="the simulator's home, environment and seed (default: --fly's file)")
    p.add_argument("--work-dir", metavar="DIR", help="the pty, truth, logs (default: a temp dir)")
    p.add_argument("--json", action="store_true", help="--fly: print the result as JSON")
    p.add_argument("--param", metavar="NAME=VALUE", action="append", default=[],
                   help="an autopilot parameter at start (repeatable)")
    return p  # fmt: skip


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt  # SIGTERM stops the chain as Ctrl-C does: both children too


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    signal.signal(signal.SIGTERM, _interrupt)
    work = Path(args.work_dir) if args.work_dir else Path(tempfile.mkdtemp(prefix="jetpilot-fc-"))
    work.mkdir(parents=True, exist_ok=True)
    scenario = Path(args.scenario or args.fly) if (args.scenario or args.fly) else None
    gcs = args.gcs or ["udpout:127.0.0.1:14550"]
    extra = [arg for p in args.param for arg in ("--param", p)]
    chain = Chain(work, gcs if not args.fly or args.gcs else [], scenario, extra)
    try:
        if args.fly:
            try:
                result = asyncio.run(fly(chain, Path(args.fly)))
            except KeyboardInterrupt:
                chain.stop()
                return 130
            if args.json:
                print(json.dumps(result))
            else:
                print(f"{PROG}: {result}")
            return 0 if "failure" not in result else 1
        chain.start()
        print(f"{PROG}: flight controller on {chain.tty}, autopilot on its serial side, ground "
              f"station links {', '.join(gcs)}; Ctrl-C stops", file=sys.stderr)  # fmt: skip
        try:
            while chain.sim is not None and chain.sim.returncode is None:
                time.sleep(0.2)
        except KeyboardInterrupt:
            pass
        chain.stop()
        return 0
    except (ConfigError, LinkError, FlightFailed) as exc:
        chain.stop()
        fail(PROG, str(exc))


if __name__ == "__main__":
    sys.exit(main())

