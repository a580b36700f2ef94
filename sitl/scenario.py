"""`python -m sitl.scenario FILE.toml --json`: one scenario, end to end, measured.

Starts the real simulator and the real autopilot as two processes talking over
UDP in lockstep, as fast as they go, and acts as their ground station over
MAVLink 2: uploads the mission, arms and engages AUTO (or GUIDED heading
holds), and follows the run until the mission is complete or the scenario's
time is up. Then both processes are stopped and the run is scored against the
simulator's ground truth (docs/outputs.md lists the JSON keys; more are added).

Deterministic: whatever the ground station changes (the mission upload at
0.3 s, arming and the mode at `auto_start_s`, guided steps), it changes while
the simulator holds still (`--pause-at`, resumed by SIGUSR1), and each change
is confirmed before the world moves on. The run therefore does not depend on the
speed of the machine: the same scenario and seed give the same truth, byte for
byte. Ground-station heartbeats go out once per second of the vehicle's time
and stop during a `gcs_link_loss` fault, whose start and end the world holds
still for: a heartbeat then, confirmed, fixes when the vehicle last (and again)
heard its ground station to the frame. Without such a fault the GCS
failsafe is set to carry on in AUTO (FS_GCS_ENABLE=2, ArduPilot Rover's
"Enabled Continue with Mission in Auto"), because a wall-clock process
cannot promise heartbeats in simulated time at 100x.

Speed: `wall_time_s` runs from the vehicle's first frame (the first telemetry
on simulated time) to the scored end, so `realtime_factor` is the rate the
simulation ran at; starting the two Python processes before it is a fixed cost,
about a second whatever the scenario's length, reported as `startup_wall_s`.
"""

from __future__ import annotations

import asyncio
import itertools
import json
import math
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mav

from drivers.cli import ArgumentParser, fail
from drivers.defaults import default_config
from drivers.geo import LocalFrame
from drivers.links import LinkError, UdpLink
from drivers.mavlink import MAVLinkMessage
from drivers.tomlconfig import ConfigError
from sitl.cli import Scenario, load_scenario
from sitl.config import BoatConfig, load_boat_config
from sitl.ground_station import GCS_HEARTBEAT, GroundStation, command_long, heading_target
from sitl.launch import Process, free_udp_port
from sitl.scenario_metrics import (
    LegSpan,
    Truth,
    corner_response,
    cross_track_stats,
    electrical_energy_wh,
    heading_rms_deg,
    heading_step_response,
    position_errors,
    position_rms,
    read_truth,
    samples_cross_track_stats,
    split_at_corners,
    station_activity,
    station_keeping,
)
from sitl.scenario_plan import (
    UPLOAD_AT_S,
    GuidedStep,
    Plan,
    Waypoint,
    load_plan,
    mission_items,
)

PROG = "python -m sitl.scenario"
LOITER_RADIUS_M = 2.0  # LOIT_RADIUS's default, drawn in the station-keeping plot
AUTO, GUIDED = 10, 15
REQUEST_RETRY_S = 1.0  # wall time between repeats of an unanswered request
STEP_TIMEOUT_S = 30.0  # wall time one ground-station step may take before the run fails
PAUSE_SILENCE_S = 0.002  # telemetry silence after which the simulator's log is read for a pause
DEFAULT_DURATION_S = 300.0  # a scenario without duration_s runs this long at most
DRAIN_WAIT_S = 0.1  # bound on reading one datagram already in the socket, after the run
CONFIRM = mav.MAV_CMD_REQUEST_MESSAGE  # answered in order, so its ACK confirms what came before


class RunFailed(Exception):
    """The run could not go on; the message says why in one line."""


@dataclass
class Observed:
    """What the ground station saw, on the vehicle's clock (microseconds)."""

    positions: list[tuple[int, float, float]] = field(default_factory=list)  # t, north, east
    attitudes: list[tuple[int, float]] = field(default_factory=list)  # t, yaw
    gps: list[tuple[int, float, float]] = field(default_factory=list)
    reached: dict[int, int] = field(default_factory=dict)  # seq -> t
    statustext: list[str] = field(default_factory=list)
    acks: dict[int, int] = field(default_factory=dict)  # command -> last result
    mission_ack: int | None = None
    engaged_usec: int | None = None
    complete_usec: int | None = None
    armable_usec: int | None = None  # when SYS_STATUS first said the pre-arm checks pass
    # Packets of the vehicle's that never arrived (gaps in the MAVLink sequence numbers):
    # over UDP a ground station held back by a loaded machine loses datagrams, and the
    # figures scored from telemetry (estimator_*, gps_position_rms_m) lose samples.
    lost_packets: int = 0
    last_seq: dict[tuple[int, int], int] = field(default_factory=dict)  # (sys, comp) -> seq


class Runner:
    def __init__(
        self,
        path: Path,
        scenario: Scenario,
        plan: Plan,
        work_dir: Path,
        extra_params: Sequence[str] = (),
        can_channel: str | None = None,
        boat: Path | None = None,
    ) -> None:
        """`can_channel` (a udp_multicast GROUP:PORT) puts the jets on a CAN bus: both
        processes run with `--actuators dronecan` on it."""
        self.path = path
        self.can_args = ([] if can_channel is None else
                         ["--actuators", "dronecan", "--can-interface", "udp_multicast",
                          "--can-channel", can_channel])  # fmt: skip
        self.boat = boat  # --boat: the simulator's --config, over the scenario's `boat`
        self.scenario = scenario
        self.plan = plan
        self.work_dir = work_dir
        self.items = mission_items(scenario.home, plan.waypoints) if plan.waypoints else []
        self.nav_seqs = [m.seq for m in self.items[1:] if m.command == mav.MAV_CMD_NAV_WAYPOINT]
        self.observed = Observed()
        self.frame = LocalFrame(scenario.home.lat_deg, scenario.home.lon_deg)
        self.link_faults = [f for f in scenario.faults if f.kind == "gcs_link_loss"]
        # Where a link fault begins or ends (within the run, once the ground station talks):
        # the world holds still there too, for the heartbeat that fixes when the loss began.
        duration = scenario.duration_s or DEFAULT_DURATION_S
        self.link_edges_s = tuple(sorted(
            {t for f in self.link_faults for t in (f.start_s, f.start_s + f.duration_s)
             if UPLOAD_AT_S < t < duration}))  # fmt: skip
        self.pause_times_s = tuple(sorted({*plan.pause_times_s, *self.link_edges_s}))
        params = [f"{name}={value!r}" for name, value in plan.params]
        if not self.link_faults and not any(p.startswith("FS_GCS_ENABLE=") for p in params):
            params.append("FS_GCS_ENABLE=2")
        self.params = [*params, *extra_params]
        self.failure: str | None = None
        # What the simulated boat is (jets, nozzle travel), for the station-keeping figures.
        self.boat_config: BoatConfig = load_boat_config(boat or scenario.boat)
        self._gs: GroundStation | None = None
        self._sim: Process | None = None
        self._autopilot: Process | None = None
        self._sim_log_offset = 0
        self._pauses_seen = 0
        self._resumes = 0
        self._next_heartbeat_usec = 0
        self._first_frame_wall: float | None = None  # when the vehicle's clock first moved

    # --- the run -------------------------------------------------------------------------------

    async def run(self) -> dict[str, Any]:
        sim_port, gcs_port = free_udp_port(), free_udp_port()
        truth_path = self.work_dir / "truth.csv"
        log_dir = self.work_dir / "logs"
        duration = self.scenario.duration_s or DEFAULT_DURATION_S
        endpoint = await UdpLink.open(f"udpin:127.0.0.1:{gcs_port}")
        self._gs = GroundStation(endpoint)
        param_args = [arg for p in self.params for arg in ("--param", p)]
        self._autopilot = Process(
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
                "--state-dir",
                str(self.work_dir / "state"),  # a scenario never meets a user's stored state
                "--lockstep",
                *param_args,
                *self.can_args,
            ],
            self.work_dir / "autopilot.out",
        )
        pause_args = [arg for t in self.pause_times_s for arg in ("--pause-at", repr(t))]
        self._sim = Process(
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
                *pause_args,
                *self.can_args,
                *(["--config", str(self.boat)] if self.boat else []),
            ],
            self.work_dir / "sitl.out",
        )
        launched = time.monotonic()
        try:
            await self._fly()
        except RunFailed as exc:
            self.failure = str(exc)
        finally:
            ended = time.monotonic()
            sim_code = self._sim.stop()
            self._autopilot.stop()
            await self._drain()
            endpoint.close()
        if self.failure is None and sim_code not in (0, -signal.SIGINT):
            self.failure = f"simulator exited {sim_code}: {self._sim.tail(1)}"
        first_frame = self._first_frame_wall
        startup = None if first_frame is None else first_frame - launched
        return self._score(truth_path, log_dir, ended - (first_frame or launched), startup)

    async def _drain(self) -> None:
        """What the vehicle sent before it stopped and the ground station had not read yet.

        The simulator's exit ends the conversation, and it may come before the ground
        station, held back by the machine, has read the telemetry of the last frames: that
        would drop their samples from the scored figures by chance. Both processes have
        stopped here, so what they sent is all in the socket, and nothing more comes.
        """
        gs = self._gs
        assert gs is not None
        while gs.endpoint.pending():
            self._heard(await gs.receive(DRAIN_WAIT_S))

    async def _fly(self) -> None:
        plan = self.plan
        steps = list(plan.guided)
        for at_s in self.pause_times_s:  # the world holds still at each, in turn
            await self._next_pause()
            if self.items and at_s == UPLOAD_AT_S:
                await self._until(
                    lambda: self._gs is not None and self._gs.heartbeat is not None,
                    "no heartbeat from the autopilot",
                )
                await self._upload()
            if at_s == plan.auto_start_s:
                await self._engage()
            while steps and steps[0].at_s <= at_s:
                await self._guided(steps.pop(0))
            if at_s in self.link_edges_s:
                await self._link_edge()
            self._resume()
        if not self.items:
            await self._until(lambda: False, None)  # to the scenario's end
            return
        last = self.nav_seqs[-1]
        await self._until(lambda: last in self.observed.reached, None)
        self.observed.complete_usec = self.observed.reached.get(last)
        complete = self.observed.complete_usec
        if plan.hold_after_s > 0 and complete is not None:
            hold_until = complete + round(plan.hold_after_s * 1e6)
            await self._until(
                lambda: self._gs is not None and self._gs.time_usec >= hold_until, None
            )

    async def _upload(self) -> None:
        gs = self._gs
        assert gs is not None
        count = mav.MAVLink_mission_count_message(1, 1, len(self.items), 0)

        def accepted() -> bool:
            return self.observed.mission_ack is not None

        await self._request(count, accepted, "mission upload")
        if self.observed.mission_ack != mav.MAV_MISSION_ACCEPTED:
            raise RunFailed(f"mission refused (MISSION_ACK type {self.observed.mission_ack})")

    async def _engage(self) -> None:
        gs = self._gs
        assert gs is not None
        if not gs.armable:
            raise RunFailed(
                f"not armable at {self.plan.auto_start_s:g} s: "
                f"{self.observed.statustext[-1] if self.observed.statustext else 'no reason'}"
            )
        arm = command_long(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        await self._command(arm, "arm")
        mode = AUTO if self.items else GUIDED
        await self._command(
            command_long(mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode),
            f"mode {mode}",
        )
        self.observed.engaged_usec = gs.time_usec

    async def _guided(self, step: GuidedStep) -> None:
        gs = self._gs
        assert gs is not None
        if gs.mode != GUIDED:
            await self._command(
                command_long(
                    mav.MAV_CMD_DO_SET_MODE, mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED
                ),
                "mode GUIDED",
            )
        gs.send(heading_target(math.radians(step.heading_deg), step.speed_mps))
        # The autopilot handles one link in order: the ACK of this request proves the
        # heading target before it was taken, before the world moves on.
        await self._command(
            command_long(CONFIRM, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION), "heading target"
        )

    async def _link_edge(self) -> None:
        """A `gcs_link_loss` fault begins or ends here: a heartbeat goes out while the world
        holds still, confirmed before it moves on, so the vehicle last (or again) heard its
        ground station at this moment in every run. A heartbeat sent while the world runs
        reaches the vehicle over UDP a frame or two after it was due, as the machine's load
        decides, and the GCS failsafe would trip on a different frame."""
        gs = self._gs
        assert gs is not None
        gs.send(GCS_HEARTBEAT)
        await self._command(
            command_long(CONFIRM, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION), "heartbeat"
        )
        self._next_heartbeat_usec = gs.time_usec + 1_000_000

    async def _command(self, msg: MAVLinkMessage, what: str) -> None:
        self.observed.acks.pop(msg.command, None)

        def answered() -> bool:
            return msg.command in self.observed.acks

        await self._request(msg, answered, what)
        result = self.observed.acks[msg.command]
        if result != mav.MAV_RESULT_ACCEPTED:
            reason = self.observed.statustext[-1] if self.observed.statustext else ""
            raise RunFailed(f"{what} refused (result {result}): {reason}")

    async def _request(self, msg: MAVLinkMessage, done: Any, what: str) -> None:
        """Send `msg` until `done()`, repeating it after REQUEST_RETRY_S of silence."""
        gs = self._gs
        assert gs is not None
        deadline = time.monotonic() + STEP_TIMEOUT_S
        while not done():
            gs.send(msg)
            retry_at = time.monotonic() + REQUEST_RETRY_S
            while not done() and time.monotonic() < retry_at:
                await self._pump(0.05)
            if time.monotonic() > deadline:
                raise RunFailed(f"{what}: no answer in {STEP_TIMEOUT_S:g} s")

    async def _next_pause(self) -> None:
        """Until the simulator holds still at its next pause time.

        A pause shows as the telemetry falling silent, so a short silence is the cue to
        look at the simulator's log: every moment waited here counts in the run's wall time.
        """
        await self._until(
            lambda: self._pauses_seen > self._resumes,
            "the simulator did not pause",
            pausing=True,
        )

    def _resume(self) -> None:
        assert self._sim is not None
        self._resumes += 1
        self._sim.popen.send_signal(signal.SIGUSR1)

    async def _until(
        self, condition: Any, timeout_reason: str | None, pausing: bool = False
    ) -> None:
        """Receive until `condition()`; the simulator ending first ends the wait.

        With a `timeout_reason`, waiting longer than STEP_TIMEOUT_S fails the run.
        """
        deadline = time.monotonic() + STEP_TIMEOUT_S
        assert self._sim is not None and self._autopilot is not None
        while not condition():
            if self._sim.returncode is not None:
                if timeout_reason is not None:
                    raise RunFailed(f"{timeout_reason}: {self._sim.tail(1)}")
                return
            if self._autopilot.returncode is not None:
                raise RunFailed(
                    f"autopilot exited {self._autopilot.returncode}: {self._autopilot.tail(1)}"
                )
            if timeout_reason is not None and time.monotonic() > deadline:
                raise RunFailed(f"{timeout_reason} in {STEP_TIMEOUT_S:g} s")
            # Waiting for a pause, a short silence is the cue to read the simulator's log;
            # before the first frame, silence only means the processes are still starting.
            quick = pausing and self._first_frame_wall is not None
            await self._pump(PAUSE_SILENCE_S if quick else 0.1)

    async def _pump(self, timeout_s: float) -> None:
        """One receive: record what came, answer mission requests, send heartbeats."""
        gs = self._gs
        assert gs is not None
        messages = await gs.receive(timeout_s)
        self._heard(messages)
        if not messages:  # the simulator holding still silences the telemetry
            self._poll_sim_log()
        self._heartbeat_if_due()

    def _heard(self, messages: Sequence[MAVLinkMessage]) -> None:
        """What one datagram from the vehicle brought, in order (both harnesses)."""
        gs = self._gs
        assert gs is not None
        if self._first_frame_wall is None and gs.time_usec > 0:
            self._first_frame_wall = time.monotonic()
        last_seq = self.observed.last_seq
        for msg in messages:
            sender, seq = (msg.get_srcSystem(), msg.get_srcComponent()), msg.get_seq()
            before = last_seq.get(sender)
            if before is not None:
                self.observed.lost_packets += (seq - before - 1) & 0xFF
            last_seq[sender] = seq
            self._observe(msg)

    def _heartbeat_if_due(self) -> None:
        """The ground station's heartbeat, once a second of the vehicle's time, unless a
        `gcs_link_loss` fault has the link down."""
        gs = self._gs
        assert gs is not None
        now = gs.time_usec
        if now >= self._next_heartbeat_usec:
            if not self._gcs_link_down(now):
                gs.send(GCS_HEARTBEAT)
            self._next_heartbeat_usec = now + 1_000_000

    def _poll_sim_log(self) -> None:
        assert self._sim is not None and self._sim.output_path is not None
        try:
            with self._sim.output_path.open("rb") as f:
                f.seek(self._sim_log_offset)
                text = f.read()
        except FileNotFoundError:
            return
        # Whole lines only: a line caught half-written is read again, whole, next time.
        complete = text[: text.rfind(b"\n") + 1]
        self._sim_log_offset += len(complete)
        self._pauses_seen += complete.count(b"sitl: paused at")

    def _gcs_link_down(self, time_usec: int) -> bool:
        t = time_usec * 1e-6
        return any(f.start_s <= t < f.start_s + f.duration_s for f in self.link_faults)

    def _observe(self, msg: MAVLinkMessage) -> None:
        gs = self._gs
        assert gs is not None
        kind = msg.get_type()
        obs = self.observed
        if kind == "GLOBAL_POSITION_INT" and msg.lat != 0:
            n, e, _ = self.frame.to_ned(msg.lat * 1e-7, msg.lon * 1e-7)
            obs.positions.append((msg.time_boot_ms * 1000, n, e))
        elif kind == "ATTITUDE":
            obs.attitudes.append((msg.time_boot_ms * 1000, float(msg.yaw)))
        elif kind == "GPS_RAW_INT" and msg.fix_type >= 3:
            n, e, _ = self.frame.to_ned(msg.lat * 1e-7, msg.lon * 1e-7)
            obs.gps.append((int(msg.time_usec), n, e))
        elif kind == "MISSION_ITEM_REACHED":
            obs.reached.setdefault(int(msg.seq), gs.time_usec)
        elif kind == "SYS_STATUS":
            if obs.armable_usec is None and gs.armable:
                obs.armable_usec = gs.time_usec
        elif kind == "STATUSTEXT":
            obs.statustext.append(msg.text)
        elif kind == "COMMAND_ACK":
            obs.acks[int(msg.command)] = int(msg.result)
        elif kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            if 0 <= msg.seq < len(self.items):
                gs.send(self.items[msg.seq])
        elif kind == "MISSION_ACK" and msg.mission_type == mav.MAV_MISSION_TYPE_MISSION:
            obs.mission_ack = int(msg.type)

    # --- scoring -------------------------------------------------------------------------------

    def _score(
        self, truth_path: Path, log_dir: Path, wall_time: float, startup: float | None
    ) -> dict[str, Any]:
        # The autopilot names its summary like its tlog; this run's folder holds one.
        summaries = sorted(log_dir.glob("*.summary.json"))
        summary: dict[str, Any] = {}
        if summaries:
            summary = json.loads(summaries[-1].read_text(encoding="utf-8"))
        truth: Truth | None = None
        if truth_path.exists() and truth_path.stat().st_size > 0:
            truth = read_truth(truth_path)
        return self._scored(truth, summary, wall_time, startup, str(truth_path))

    def _scored(
        self,
        truth: Truth | None,
        summary: dict[str, Any],
        wall_time: float,
        startup: float | None,
        truth_csv: str | None,
    ) -> dict[str, Any]:
        """The run's JSON from the simulator's truth and the autopilot's summary (both
        harnesses: the in-process one hands them over without files)."""
        obs = self.observed
        reached = [seq for seq in self.nav_seqs if seq in obs.reached]
        result: dict[str, Any] = {
            "waypoints_total": len(self.nav_seqs),
            "waypoints_reached": len(reached),
            "mission_complete": bool(self.nav_seqs) and len(reached) == len(self.nav_seqs),
        }
        metrics: dict[str, Any] = {}
        end_usec = 0
        if truth is not None and truth.time_usec.size:
            end_usec = self._end_usec(int(truth.time_usec[-1]))
        if truth is not None and truth.time_usec.size and obs.engaged_usec is not None:
            metrics = self._metrics(truth, obs.engaged_usec, end_usec)
            metrics |= self._startup(truth, summary)
        sim_time = end_usec * 1e-6
        result |= {
            "cross_track_rms_m": metrics.get("cross_track_rms_m"),
            "cross_track_max_m": metrics.get("cross_track_max_m"),
            "sim_time_s": round(sim_time, 3),
            "wall_time_s": round(wall_time, 3),
            "realtime_factor": round(sim_time / wall_time, 1) if wall_time > 0 else None,
            "estimator_position_rms_m": metrics.get("estimator_position_rms_m"),
            "estimator_heading_rms_deg": metrics.get("estimator_heading_rms_deg"),
            "control_overruns": summary.get("control_overruns"),
            "tlog": summary.get("tlog"),
            "startup_wall_s": None if startup is None else round(startup, 3),
        }
        result |= {k: v for k, v in metrics.items() if k not in result}
        result["reached_at_s"] = {
            str(s): round(t * 1e-6, 3) for s, t in sorted(obs.reached.items())
        }
        result["truth_csv"] = truth_csv
        if self.failure is not None:
            result["failure"] = self.failure
        return result

    def _end_usec(self, truth_end_usec: int) -> int:
        """Where the run's scored span ends: at mission completion (plus the watch after it)
        when it completed, else at the simulator's last step. The processes stop a few
        frames later, at a time the machine's speed decides; nothing after this counts.
        """
        complete = self.observed.complete_usec
        if complete is None:
            return truth_end_usec
        return min(truth_end_usec, complete + round(self.plan.hold_after_s * 1e6))

    def _metrics(self, truth: Truth, start: int, end: int) -> dict[str, Any]:
        obs = self.observed
        positions = [p for p in obs.positions if start <= p[0] <= end]
        out: dict[str, Any] = {}
        if self.nav_seqs:
            legs_end = obs.complete_usec if obs.complete_usec is not None else end
            legs = self._legs(truth, start, legs_end)
            xt_rms, xt_max, _ = cross_track_stats(truth, legs)
            out["cross_track_rms_m"], out["cross_track_max_m"] = _round(xt_rms), _round(xt_max)
            est_rms, est_max, _ = samples_cross_track_stats(positions, legs)
            out["cross_track_est_rms_m"] = _round(est_rms)
            out["cross_track_est_max_m"] = _round(est_max)
            corners: list[dict[str, Any]] = []
            for before, after in itertools.pairwise(legs):
                seq = self.nav_seqs[len(corners)]
                corners.append({"seq": seq} | corner_response(truth, before, after))
            out["corners"] = corners
        pos_rms, _ = position_rms(truth, positions)
        hdg_rms, _ = heading_rms_deg(truth, [a for a in obs.attitudes if start <= a[0] <= end])
        gps_rms, _ = position_rms(truth, [g for g in obs.gps if start <= g[0] <= end])
        errors = position_errors(truth, positions)
        out |= {
            "estimator_position_rms_m": _round(pos_rms),
            "estimator_heading_rms_deg": _round(hdg_rms),
            "estimator_position_max_m": _round(max(errors)) if errors else None,
            "gps_position_rms_m": _round(gps_rms),
        }
        out["energy_wh"] = self._energy_wh(truth, start, end)
        if self.plan.guided:
            out["heading_steps"] = self._heading_steps(truth, end)
        if self.plan.hold_after_s > 0 and obs.complete_usec is not None and self.plan.waypoints:
            goal = self.plan.waypoints[-1]
            max_d, rms_d, seconds = station_keeping(
                truth,
                (goal.north_m, goal.east_m),
                obs.complete_usec,
                obs.complete_usec + round(self.plan.hold_after_s * 1e6),
            )
            out["loiter_max_distance_m"] = _round(max_d)
            out["loiter_rms_distance_m"] = _round(rms_d)
            out["loiter_observed_s"] = round(seconds, 3)
            activity = station_activity(
                truth,
                obs.complete_usec,
                obs.complete_usec + round(self.plan.hold_after_s * 1e6),
                self.boat_config.waterjet.count,
                math.radians(self.boat_config.nozzle.max_angle_deg),
            )
            out |= {f"loiter_{key}": value for key, value in activity.items()}
        return out

    def _startup(self, truth: Truth, summary: dict[str, Any]) -> dict[str, Any]:
        """The estimate before arming: when it became armable, its heading error from then
        until 15 s after engaging, and what the filter rejected or reset over the run."""
        obs = self.observed
        counters: dict[str, int] = summary.get("estimator_counters", {})
        out: dict[str, Any] = {
            "armable_at_s": None if obs.armable_usec is None else round(obs.armable_usec * 1e-6, 3),
            "gps_rejections": sum(counters.get(k, 0) for k in ("gps_pos_gated", "gps_vel_gated")),
            "gps_resets": sum(counters.get(k, 0) for k in ("gps_pos_resets", "gps_vel_resets")),
            "estimator_counters": counters,
        }
        if obs.armable_usec is not None and obs.engaged_usec is not None:
            t0, t1 = obs.armable_usec, obs.engaged_usec + 15_000_000
            window = [a for a in obs.attitudes if t0 <= a[0] <= t1]
            if window:
                t = np.array([a[0] for a in window], dtype=float)
                _, _, yaw = truth.at(t)
                error = np.remainder(np.array([a[1] for a in window]) - yaw + math.pi, math.tau)
                out["heading_error_after_armable_max_deg"] = _round(
                    float(np.degrees(np.max(np.abs(error - math.pi))))
                )
        return out

    def _energy_wh(self, truth: Truth, start: int, end: int) -> float | None:
        """What the motors drew from the battery from engaging to the end: the energy
        proxy a batch weighs tracking against (sitl/scenario_metrics.py)."""
        boat = load_boat_config(self.boat or self.scenario.boat)
        motor = boat.motor
        energy = electrical_energy_wh(
            truth, start, end, boat.waterjet.count, motor.resistance_ohm, motor.back_emf_vs_per_rad
        )
        return round(energy, 4) if math.isfinite(energy) else None  # 0.1 mWh: gains differ

    def _heading_steps(self, truth: Truth, end: int) -> list[dict[str, Any]]:
        steps = self.plan.guided
        out = []
        for i, step in enumerate(steps):
            t0 = round(step.at_s * 1e6)
            t1 = round(steps[i + 1].at_s * 1e6) if i + 1 < len(steps) else end
            response = heading_step_response(truth, math.radians(step.heading_deg), t0, t1)
            entry: dict[str, Any] = {"at_s": step.at_s, "heading_deg": step.heading_deg}
            out.append(entry | response)
        return out

    def _legs(self, truth: Truth, start_usec: int, end_usec: int) -> list[LegSpan]:
        """Each leg from the previous waypoint (or where AUTO began) to the next, in its span:
        from where the boat passed the corner before it to where it passed the one after
        (`split_at_corners`), the last to where the autopilot reached its end."""
        n0, e0, _ = truth.at(np.array([float(start_usec)]))
        previous = (float(n0[0]), float(e0[0]))
        t0 = start_usec
        legs = []
        for seq, wp in zip(self.nav_seqs, self.plan.waypoints, strict=True):
            t1 = self.observed.reached.get(seq, end_usec)
            legs.append(LegSpan(previous, (wp.north_m, wp.east_m), t0, t1))
            if seq not in self.observed.reached:
                break
            previous, t0 = (wp.north_m, wp.east_m), t1
        return split_at_corners(truth, legs)


def _round(x: float) -> float | None:
    return None if not math.isfinite(x) else round(x, 3)


def plot_loiter(
    runs: Sequence[tuple[str, dict[str, Any]]],
    goal: tuple[float, float],
    radius_m: float,
    path: Path,
) -> None:
    """Station keeping, one panel a run: the true track around the point over the watch
    after the mission (`hold_after_s`), the loiter radius and 4 m, and the figures."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(runs), figsize=(5.5 * len(runs), 5.5), squeeze=False)
    for ax, (label, result) in zip(axes[0], runs, strict=True):
        truth = read_truth(result["truth_csv"])
        done = result["reached_at_s"][max(result["reached_at_s"], key=int)] * 1e6
        watch = (truth.time_usec >= done) & (
            truth.time_usec <= done + result["loiter_observed_s"] * 1e6
        )
        ax.plot(truth.east_m[watch] - goal[1], truth.north_m[watch] - goal[0], lw=0.6)
        for r, style in ((radius_m, "k--"), (4.0, "r:")):
            angle = np.linspace(0.0, 2.0 * math.pi, 200)
            ax.plot(r * np.sin(angle), r * np.cos(angle), style, lw=1.0)
        ax.plot([0.0], [0.0], "k+", ms=12)
        ax.set_aspect("equal")
        ax.set_xlim(-8, 8)
        ax.set_ylim(-8, 8)
        ax.grid(True)
        ax.set_xlabel("east of the point [m]")
        ax.set_ylabel("north of the point [m]")
        ax.set_title(
            f"{label}\nmax {result['loiter_max_distance_m']} m, RMS "
            f"{result['loiter_rms_distance_m']} m, {result['loiter_bucket_reversals_per_min']}"
            f" reversals/min,\n{result['loiter_heading_turns']} turns, idle "
            f"{100 * result['loiter_motor_idle_share']:.0f} %, {result['loiter_charge_mah']} mAh",
            fontsize=9,
        )
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def plot_run(
    result: dict[str, Any], waypoints: Sequence[Waypoint], path: Path,
    seqs: Sequence[int] | None = None,
) -> None:
    """The true track against the mission's legs, north up.

    Waypoints are labelled with their mission sequence numbers (item 0 is home, a leg's
    DO_CHANGE_SPEED takes a number of its own), the numbers of the STATUSTEXTs
    ("Reached waypoint #2") and of the JSON's `reached_at_s`. For station keeping, see
    `plot_loiter` (the track around the point).
    """  # fmt: skip
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if "loiter_max_distance_m" in result and waypoints:
        goal = (waypoints[-1].north_m, waypoints[-1].east_m)
        plot_loiter([("station keeping", result)], goal, LOITER_RADIUS_M, path)
        return
    truth = read_truth(result["truth_csv"])
    fig, ax = plt.subplots(figsize=(7, 7))
    ax.plot(truth.east_m, truth.north_m, "-", label="true track")
    if waypoints:
        east = [0.0] + [w.east_m for w in waypoints]
        north = [0.0] + [w.north_m for w in waypoints]
        ax.plot(east, north, "k--o", label="mission")
        numbers = list(seqs) if seqs is not None else list(range(1, len(waypoints) + 1))
        for seq, w in zip(numbers, waypoints, strict=True):
            ax.annotate(f"#{seq}", (w.east_m, w.north_m), textcoords="offset points",
                        xytext=(6, 6))  # fmt: skip
        ax.annotate("home (#0)", (0.0, 0.0), textcoords="offset points", xytext=(6, -12))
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
    parser.add_argument(
        "scenario", metavar="FILE.toml",
        help="scenario file (or the name of a shipped one: square.toml); its keys are in "
        "docs/scenarios.md, the JSON printed in docs/outputs.md",
    )  # fmt: skip
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    parser.add_argument(
        "--work-dir", metavar="DIR",
        help="keep the truth CSV, the tlog and the processes' output here; without it they go "
        "to a temporary folder that is removed at the end (the JSON's tlog and truth_csv are "
        "then null)",
    )  # fmt: skip
    parser.add_argument(
        "--plot", metavar="FILE.png",
        help="draw the true track against the mission (its folder must exist)",
    )  # fmt: skip
    parser.add_argument(
        "--param",
        metavar="NAME=VALUE",
        action="append",
        default=[],
        help="autopilot parameter for this run, e.g. --param WP_SPEED=2 (repeatable)",
    )
    parser.add_argument(
        "--can-channel",
        metavar="GROUP:PORT",
        help="fly with the jets on a CAN bus: both processes --actuators dronecan on this "
        "udp_multicast group and port, e.g. 239.74.163.2:43113",
    )
    parser.add_argument(
        "--boat",
        metavar="FILE.toml",
        help="the simulated boat (default: the scenario's `boat`, else configs/boat.toml)",
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Everything a user can get wrong is checked before either process starts (exit 2)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    path = shipped_scenario(Path(args.scenario))
    try:
        scenario = load_scenario(path)
        plan = load_plan(path)
        boat = Path(args.boat).resolve() if args.boat else None
        if boat is not None:
            load_boat_config(boat)  # a bad boat file is the user's one-line error, here
    except ConfigError as exc:
        fail(PROG, str(exc))
    check_params(path, plan, args.param)
    if args.plot:
        check_plot_path(Path(args.plot))
    if args.work_dir:
        work_dir = Path(args.work_dir)
        try:
            work_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            fail(PROG, f"--work-dir {work_dir}: {exc.strerror}")
        return _fly(args, path, scenario, plan, boat, work_dir, keep=True)
    with tempfile.TemporaryDirectory(prefix="jetpilot-") as temporary:
        return _fly(args, path, scenario, plan, boat, Path(temporary), keep=False)


def _fly(args: Any, path: Path, scenario: Scenario, plan: Plan, boat: Path | None,
         work_dir: Path, keep: bool) -> int:  # fmt: skip
    runner = Runner(path, scenario, plan, work_dir, args.param, args.can_channel, boat)
    try:
        result = asyncio.run(runner.run())
    except LinkError as exc:
        fail(PROG, str(exc))
    except KeyboardInterrupt:
        return 130
    code = 0 if "failure" not in result else 1
    if args.plot and "failure" not in result:
        try:
            plot_run(result, plan.waypoints, Path(args.plot), runner.nav_seqs)
            result["plot"] = args.plot
        except OSError as exc:  # the folder was checked; it went away or filled up since
            print(f"{PROG}: error: --plot {args.plot}: {exc.strerror}", file=sys.stderr)
            code = 1
    if not keep:
        result["tlog"] = result["truth_csv"] = None  # in the temporary folder, removed now
    if args.json:
        print(json.dumps(result))
    else:
        if "failure" in result:
            print(f"{PROG}: failed: {result['failure']}", file=sys.stderr)
        for key, value in result.items():
            if value is not None and key != "failure":
                print(f"{key:26} {value}")
    return code


def shipped_scenario(path: Path) -> Path:
    """`path`, or, when there is no such file and it is a bare name (`square.toml`), the
    scenario of that name shipped in configs/scenarios (an installed copy's included)."""
    if path.exists() or path.parent != Path("."):
        return path
    shipped = default_config(f"scenarios/{path.name}")
    if shipped is None:
        return path
    print(f"{PROG}: {path}: the shipped scenario {shipped}", file=sys.stderr)
    return shipped


def check_params(path: Path, plan: Plan, extra: Sequence[str]) -> None:
    """[params] and --param, judged by the autopilot's own table before anything starts.

    The table is the autopilot's, which this runner (a launcher, in sitl/) does not
    import: `python -m autopilot.params --check` judges the values as `--param` will.
    """
    from_file = [f"{name}={value!r}" for name, value in plan.params]
    assignments = [*from_file, *extra]
    if not assignments:
        return
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "autopilot.params", "--check", *assignments],
            capture_output=True, text=True, timeout=60,
        )  # fmt: skip
    except subprocess.TimeoutExpired:
        fail(PROG, "checking the parameters took over 60 s")
    if proc.returncode == 0:
        return
    reason = proc.stderr.strip().splitlines()[-1].split(": error: ", 1)[-1]
    given = reason.split(":", 1)[0]
    where = "--param" if given in extra else f"{path}: [params]"
    fail(PROG, f"{where} {reason}")


def check_plot_path(plot: Path) -> None:
    folder = plot.parent if str(plot.parent) else Path(".")
    if not folder.is_dir():
        fail(PROG, f"--plot {plot}: folder {folder} does not exist")
    if plot.is_dir():
        fail(PROG, f"--plot {plot}: is a folder; give a file name (.png)")
    if not _writable(folder):
        fail(PROG, f"--plot {plot}: folder {folder} is not writable")


def _writable(folder: Path) -> bool:
    try:
        with tempfile.TemporaryFile(dir=folder):
            return True
    except OSError:
        return False


if __name__ == "__main__":
    sys.exit(main())
