"""`python -m autopilot.tune --connect URL`: fly the manoeuvre live, tune, write on acceptance.

The session, as a ground station (autopilot.tune_live.station) on the vehicle's link:
1. hear the vehicle, take its SYSID_MYGCS as this station's system id (unless
   given), read the gains and what the design needs with PARAM_REQUEST_READ;
2. say what it will do, where and for how long, and how to stop it, and wait
   for a yes (`--yes` skips the question);
3. if the boat is disarmed: HOLD, wait for the pre-arm checks, arm (see below);
   then GUIDED, the message rates the identification needs (ATTITUDE and
   SERVO_OUTPUT_RAW at CTRL_TS, GLOBAL_POSITION_INT at 10 Hz), and the plan
   (autopilot.tune_live.plan) flown as heading-and-speed targets
   (SET_POSITION_TARGET_GLOBAL_INT with a velocity only) on the vehicle's own
   clock, the headings relative to its course when the manoeuvre starts;
4. back to rest: the mode it was in when that was HOLD or LOITER, else HOLD;
   the message rates back to their defaults;
5. the session's tlog (every packet in and out) goes through exactly the
   offline path (`python -m autopilot.tune LOG` on the same file gives the same
   answer): identification, design, the predicted figures;
6. the proposed gains are written with PARAM_SET, each verified by its
   PARAM_VALUE echo, only when the user accepts (`--accept` for scripts); if one
   is refused or the write is stopped, those already written get their old
   values back.
The abort rules are autopilot.tune_live.abort's: the manoeuvre stops at once,
the boat goes to HOLD if it is still in the tune's GUIDED (a mode someone else
chose is left alone: they took the boat), and the old gains are restored if any
were changed. When the link is lost the HOLD is sent blind and the heartbeats
stop, so that the vehicle's own ground-station failsafe acts too.

Arming: the tune arms a disarmed boat itself (in HOLD, where arming starts
nothing) once the user has said yes to a prompt that says so. Asking the user
to arm first with another station would leave the boat armed and idle while
they switch programs, and the tune is the ground station that flies it anyway.
It leaves the boat armed in HOLD at the end: far out on the water, the next
thing the user does is drive it back.

Exit codes: 0 the gains were proposed and written, or declined; 1 a loop's model
or design was refused (what could be proposed was still offered); 2 bad
arguments or a link that cannot be opened; 3 the session stopped early (an
abort, the vehicle silent or refusing).
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import signal
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.clock import MonotonicClock
from autopilot.mode_numbers import GUIDED, HOLD, LOITER, MODE_NAMES
from autopilot.tlog import TlogWriter
from autopilot.tune_live.abort import Abort, manoeuvre_refusal, text_refusal
from autopilot.tune_live.console import ask
from autopilot.tune_live.plan import Plan
from autopilot.tune_live.station import GCS_COMPID, Station, StationError, VehicleState
from autopilot.tuning.design import Gains
from autopilot.tuning.logdata import LogData
from autopilot.tuning.proposal import Proposal
from autopilot.tuning.report import PARAM_ORDER
from autopilot.tuning.step_check import FlownStep, StepComparison, compare_steps
from drivers.errors import JetpilotError
from drivers.links import Link, LinkError, open_link
from drivers.mavlink import Signing
from drivers.mavlink.signing import unix_to_timestamp

EXIT_DONE, EXIT_REFUSED, EXIT_USAGE, EXIT_STOPPED = 0, 1, 2, 3
# What the design reads besides the gains (autopilot.tuning.proposal.TuneSettings).
SETTINGS = ("CTRL_TS", "WP_SPEED", "CRUISE_SPEED", "NOZZLE_MAX", "NOZZLE_SLEW", "HDG_SP_SLEW")
DEFAULT_GCS_SYSID = 255
RESEND_S = 1.0  # the current target again, in case a datagram was lost (wall seconds)
FAILSAFE_TEXT_WAIT_S = 0.3  # after a mode change, for the failsafe line that explains it
MODE_WAIT_S = 3.0  # for the heartbeat that shows a mode or arming change (wall seconds)
POSITION_RATE_US = 100_000
ROOM_MARGIN_M = 20.0  # asked for on top of the ideal track's box
RATES = (
    mav.MAVLINK_MSG_ID_ATTITUDE,
    mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
)


class Stopped(JetpilotError):
    """The session ended before its end: why, in one line."""


@dataclass(frozen=True)
class LiveOptions:
    url: str
    plan: Plan
    log_path: Path
    yes: bool = False
    accept: bool = False
    json: bool = False
    source_system: int | None = None
    connect_timeout_s: float = 10.0
    link_timeout_s: float = 3.0
    arm_timeout_s: float = 60.0
    signing_key: bytes | None = None  # the boat's MAVLink signing key: sign every packet


Analyse = Callable[[Path], tuple[LogData, Proposal]]
Show = Callable[[Proposal, LogData, Path, "dict[str, Any] | None"], None]


def say(line: str, options: LiveOptions) -> None:
    """Progress: on stdout, or on stderr when stdout carries the JSON."""
    print(line, file=sys.stderr if options.json else sys.stdout, flush=True)


def heading_hold(target: int, heading_rad: float, speed_mps: float) -> mav.MAVLink_message:
    """SET_POSITION_TARGET_GLOBAL_INT with only a velocity: hold this course at this speed."""
    ignore_all_but_velocity = 0b110111000111  # position, acceleration, yaw and yaw rate ignored
    return mav.MAVLink_set_position_target_global_int_message(
        0, target, 1, mav.MAV_FRAME_GLOBAL_INT, ignore_all_but_velocity, 0, 0, 0.0,
        speed_mps * math.cos(heading_rad), speed_mps * math.sin(heading_rad), 0.0,
        0.0, 0.0, 0.0, 0.0, 0.0,
    )  # fmt: skip


class LiveTune:
    def __init__(self, station: Station, options: LiveOptions, abort: Abort) -> None:
        self.station = station
        self.options = options
        self.abort = abort
        self.old: dict[str, float] = {}  # the vehicle's values before the tune
        self.start_mode: int | None = None
        self.said: str | None = None  # a failsafe's STATUSTEXT after the abort
        self.rates_changed = False
        self.touched = False  # a mode or arming command was sent
        self.manoeuvre_wall_s = 0.0
        self.t0_usec = 0  # the vehicle's clock when the manoeuvre started
        self.course_rad = 0.0

    @property
    def vehicle(self) -> VehicleState:
        return self.station.vehicle

    def say(self, line: str) -> None:
        say(line, self.options)

    # --- 1. connect and read --------------------------------------------------------------

    async def connect(self) -> None:
        station, v = self.station, self.vehicle
        if not await self._until(lambda: v.sysid is not None, self.options.connect_timeout_s):
            raise Stopped(
                f"no vehicle heartbeat on {self.options.url} in "
                f"{self.options.connect_timeout_s:g} s"
            )
        mygcs = await station.read_param("SYSID_MYGCS")
        if self.options.source_system is None and int(mygcs) != station.encoder.sysid:
            station.encoder.set_sysid(int(mygcs))
            self.say(f"the vehicle's SYSID_MYGCS is {int(mygcs)}: this station is that system")
        for name in (*PARAM_ORDER, *SETTINGS):
            self.old[name] = await station.read_param(name)
        self.start_mode = v.mode
        ready = await self._until(lambda: v.yaw_rad is not None and v.position, 5.0)
        if not ready:
            raise Stopped(
                "the vehicle sends no heading or no position (ATTITUDE, GLOBAL_POSITION_INT)"
            )
        gains = ", ".join(f"{n}={self.old[n]:g}" for n in PARAM_ORDER)
        self.say(f"connected to system {v.sysid} ({self._state()}); gains now: {gains}")

    def _state(self) -> str:
        v = self.vehicle
        mode = "no mode yet" if v.mode is None else MODE_NAMES.get(v.mode, f"mode {v.mode}")
        heading = math.degrees(v.yaw_rad or 0.0) % 360.0
        return f"{'armed' if v.armed else 'disarmed'}, {mode}, heading {heading:03.0f} deg"

    # --- 2. the question ----------------------------------------------------------------------

    def prompt(self) -> str:
        plan, v = self.options.plan, self.vehicle
        room = plan.room()
        heading = math.degrees(v.yaw_rad or 0.0) % 360.0
        side = max(room.port_m, room.starboard_m) + ROOM_MARGIN_M
        arm = "arm it (in HOLD), " if not v.armed else ""
        return "\n".join(
            [
                f"The tune will take the boat (system {v.sysid}, {self._state()}): {arm}switch to "
                f"GUIDED and fly it on its own for {plan.duration_s:.0f} s of its time:",
                f"  {plan.describe()}, on its present course ({heading:03.0f} deg).",
                f"It needs open water: {room.ahead_m + ROOM_MARGIN_M:.0f} m ahead along "
                f"{heading:03.0f} deg and {side:.0f} m to either side, clear of boats, swimmers "
                "and the shore.",
                "It stops at once and holds if you press Ctrl-C here, change the mode from any "
                "ground station or RC, or on a failsafe or a lost link. Afterwards it goes to "
                "HOLD and proposes gains; nothing is written unless you accept them.",
            ]
        )

    # --- 3. fly -------------------------------------------------------------------------------

    async def fly(self) -> None:
        station, v, plan = self.station, self.vehicle, self.options.plan
        if not v.armed:
            if v.mode != HOLD:
                await self._mode(HOLD)
            self.say("waiting for the pre-arm checks")
            if not await self._until(lambda: v.prearm_ok, self.options.arm_timeout_s):
                raise Stopped(
                    f"the pre-arm checks did not pass in {self.options.arm_timeout_s:g} s"
                )
            self.touched = True
            await station.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, what="arming")
            if not await self._until(lambda: v.armed, MODE_WAIT_S):
                raise Stopped("arming was accepted but the vehicle does not say it is armed")
            self.say("armed")
        ts_us = round(self.old["CTRL_TS"] * 1e6)
        station.set_interval(mav.MAVLINK_MSG_ID_ATTITUDE, ts_us)
        station.set_interval(mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, ts_us)
        station.set_interval(mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, POSITION_RATE_US)
        self.rates_changed = True
        await self._mode(GUIDED)
        stop_watch = station.listen(self._watch)
        try:
            await self._steps(plan)
        except Stopped:
            if self.said is None and self.abort.set and not self._lost():
                # A failsafe changes the mode and says why in the same tick: the line
                # for the user names it, though the heartbeat came first.
                await station.wait_for(lambda m: self.said is not None, FAILSAFE_TEXT_WAIT_S)
            if self.said is not None and self.said != self.abort.reason:
                raise Stopped(f"{self.abort.reason}; {self.said}") from None
            raise
        finally:
            stop_watch()

    async def _steps(self, plan: Plan) -> None:
        station, v = self.station, self.vehicle
        course = v.yaw_rad or 0.0
        t0 = self.t0_usec = v.time_usec
        self.course_rad = course
        wall0 = time.monotonic()
        self.say(
            f"manoeuvre: {plan.duration_s:.0f} s on course {math.degrees(course) % 360:03.0f} deg"
        )
        ends = [s.at_s for s in plan.steps[1:]] + [plan.duration_s]
        for step, end_s in zip(plan.steps, ends, strict=True):
            target = heading_hold(
                station.target, course + math.radians(step.heading_offset_deg), step.speed_mps
            )
            station.send(target)
            self.say(f"  {step.at_s:5.0f} s  {step.label}")
            end_usec = t0 + round(end_s * 1e6)

            def reached(end: int = end_usec) -> bool:
                return bool(v.time_usec >= end)

            while not reached():
                await self._until(reached, RESEND_S)
                station.send(target)
        self.manoeuvre_wall_s = time.monotonic() - wall0

    def _watch(self, msg: Any) -> None:
        """The abort rules of the manoeuvre, on every message of the vehicle."""
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            reason = manoeuvre_refusal(self.vehicle.mode, self.vehicle.armed)
        elif kind == "STATUSTEXT":
            reason = text_refusal(self.station.last_text)
            if reason is not None and self.abort.set and self.said is None:
                self.said = reason  # why the mode changed, when a failsafe changed it
        else:
            return
        if reason is not None:
            self.abort.trigger(reason)

    # --- 4. back to rest ----------------------------------------------------------------------

    async def rest(self) -> str:
        """HOLD (or the start's HOLD/LOITER) if the boat is still the tune's; what was done."""
        station, v = self.station, self.vehicle
        if not self.touched:
            return "nothing was changed"
        if self._lost():
            station.beating = False  # the vehicle's own ground-station failsafe acts
            for _ in range(3):
                station.send(self._mode_command(HOLD))
            return "HOLD sent blind and the heartbeats stopped (the vehicle's failsafe acts)"
        done = []
        if v.mode == GUIDED:
            mode = self.start_mode if self.start_mode in (HOLD, LOITER) else HOLD
            try:
                await self._mode(mode)
                done.append(f"the boat is in {MODE_NAMES[mode]}")
            except (StationError, Stopped) as exc:
                done.append(f"could not leave GUIDED: {exc}")
        elif v.mode is not None:
            done.append(f"the boat is left in {MODE_NAMES.get(v.mode, v.mode)}")
        if self.rates_changed:
            for msg_id in RATES:
                station.set_interval(msg_id, 0)
            self.rates_changed = False
        return "; ".join(done)

    def _lost(self) -> bool:
        heard = self.vehicle.heard_wall_s
        return heard is None or time.monotonic() - heard > self.options.link_timeout_s

    # --- 6. write ------------------------------------------------------------------------------

    async def write(self, params: dict[str, float]) -> dict[str, float]:
        """Each value by PARAM_SET, verified; on a refusal or an abort the old values back."""
        written: dict[str, float] = {}
        try:
            for name in PARAM_ORDER:
                if name not in params:
                    continue
                if self.abort.set:
                    raise Stopped(self.abort.reason or "stopped")
                await self.station.set_param(name, params[name])
                written[name] = params[name]
                self.say(f"  {name} {self.old[name]:g} -> {params[name]:g} (verified)")
        except (StationError, Stopped) as exc:
            raise Stopped(
                f"writing the gains stopped: {exc}; {await self.restore(written)}"
            ) from None
        return written

    async def restore(self, written: dict[str, float]) -> str:
        if not written:
            return "no gain was changed"
        if self._lost():
            return "the link is lost: " + ", ".join(written) + " may keep the new values"
        failed = []
        for name in reversed(list(written)):
            try:
                await self.station.set_param(name, self.old[name])
            except StationError:
                failed.append(name)
        if failed:
            return "could not restore " + ", ".join(failed)
        return "the old gains are back: " + ", ".join(f"{n}={self.old[n]:g}" for n in written)

    # --- helpers --------------------------------------------------------------------------------

    async def _until(self, condition: Callable[[], bool], timeout_s: float) -> bool:
        """Until `condition()` holds or the abort; Stopped on the abort."""
        ok = await self.station.wait_until(lambda: self.abort.set or condition(), timeout_s)
        if self.abort.set:
            raise Stopped(self.abort.reason or "stopped")
        return ok

    def _mode_command(self, mode: int) -> mav.MAVLink_message:
        return mav.MAVLink_command_long_message(
            self.station.target, 1, mav.MAV_CMD_DO_SET_MODE, 0,
            mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode, 0, 0, 0, 0, 0,
        )  # fmt: skip

    async def _mode(self, mode: int) -> None:
        name = MODE_NAMES[mode]
        self.touched = True
        await self.station.command(
            mav.MAV_CMD_DO_SET_MODE,
            mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
            mode,
            what=f"mode {name}",
        )
        if not await self.station.wait_until(lambda: self.vehicle.mode == mode, MODE_WAIT_S):
            raise Stopped(f"mode {name} was accepted but the vehicle does not show it")
        self.say(f"mode {name}")


async def _link_watchdog(tune: LiveTune) -> None:
    """The lost-link rule: no HEARTBEAT of the vehicle for the link timeout."""
    while True:
        await asyncio.sleep(0.1)
        heard = tune.vehicle.heard_wall_s
        if heard is not None and time.monotonic() - heard > tune.options.link_timeout_s:
            tune.abort.trigger(f"lost link: no heartbeat for {tune.options.link_timeout_s:g} s")
            return


async def _session(
    link: Link, options: LiveOptions, analyse: Analyse, show: Show
) -> tuple[int, str]:
    """The whole session on an open link: (exit code, the last line to say)."""
    try:
        writer = TlogWriter(options.log_path, MonotonicClock())
    except OSError as exc:
        return EXIT_USAGE, f"--tlog {options.log_path}: {exc.strerror or exc}"
    station = Station(
        link,
        options.source_system or DEFAULT_GCS_SYSID,
        writer.link("gcs", options.url, lambda: (station.encoder.sysid, GCS_COMPID)),
        note=lambda line: say(line, options),
        signing=(
            Signing(options.signing_key, unix_to_timestamp(time.time()))
            if options.signing_key is not None
            else None
        ),
    )
    abort = Abort(wake=station.wake)
    tune = LiveTune(station, options, abort)
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, abort.trigger, "interrupted (Ctrl-C)" if sig == signal.SIGINT
                                else "terminated (SIGTERM)")  # fmt: skip
    tasks = [
        asyncio.create_task(station.read_forever()),
        asyncio.create_task(station.heartbeat_forever()),
        asyncio.create_task(_link_watchdog(tune)),
    ]
    try:
        return await _steps(tune, writer, analyse, show)
    finally:
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.remove_signal_handler(sig)
        for task in tasks:
            task.cancel()
        for task in tasks:
            with contextlib.suppress(asyncio.CancelledError):
                await task
        writer.close()


async def _steps(
    tune: LiveTune, writer: TlogWriter, analyse: Analyse, show: Show
) -> tuple[int, str]:
    options, abort = tune.options, tune.abort
    try:
        await tune.connect()
        if not options.yes:
            print(tune.prompt(), flush=True, file=sys.stderr if options.json else sys.stdout)
            if not await ask("Start the manoeuvre? [y/N]", abort):
                raise Stopped(abort.reason or "not started: the user said no")
        await tune.fly()
    except (Stopped, StationError) as exc:
        return EXIT_STOPPED, f"{_why(abort, exc)}; {await tune.rest()}; gains unchanged"
    rest = await tune.rest()
    tune.say(f"manoeuvre done in {tune.manoeuvre_wall_s:.1f} s of wall time; {rest}")
    if tune.station.damaged or tune.station.dropped:
        dropped = sum(tune.station.dropped.values())
        tune.say(f"the link: {tune.station.damaged} damaged packets, {dropped} bad values dropped")
    # The manoeuvre on disk, from the connection to the rest: the offline path reads it.
    tune.station.log = None
    writer.close()
    log = options.log_path
    try:
        data, proposal = await asyncio.to_thread(analyse, log)
    except JetpilotError as exc:  # the session's log holds no usable manoeuvre
        return EXIT_STOPPED, f"stopped: {exc}; gains unchanged"
    checks = await asyncio.to_thread(_step_checks, tune, data, proposal)
    live: dict[str, Any] = {
        "tlog": str(log),
        "old": dict(tune.old),
        "steps_flown": [_finite(asdict(c)) for c in checks],
        "written": None,
    }
    if not options.json:
        show(proposal, data, log, None)
        for line in _check_lines(tune, checks):
            print(line)
        _compare(tune, proposal)
    code = EXIT_DONE if proposal.complete else EXIT_REFUSED
    if not proposal.params:
        if options.json:
            show(proposal, data, log, live)
        return code, f"nothing to write (see the reasons above); tlog {log}"
    try:
        accepted = options.accept or await ask("Write these gains to the vehicle? [y/N]", abort)
        if abort.set:
            raise Stopped(abort.reason or "stopped")
        if accepted:
            tune.say("writing:")
            live["written"] = await tune.write(proposal.params)
    except (Stopped, StationError) as exc:
        if options.json:
            show(proposal, data, log, live)
        return EXIT_STOPPED, _why(abort, exc)
    if options.json:
        show(proposal, data, log, live)
    if live["written"] is None:
        return code, f"gains not written (declined); tlog {log}"
    return code, f"gains written and verified; tlog {log}"


def _why(abort: Abort, exc: Exception) -> str:
    return f"aborted: {exc}" if abort.set else f"stopped: {exc}"


def flown_steps(plan: Plan, t0_usec: int, course_rad: float) -> list[FlownStep]:
    """The plan's heading steps (not its speed steps) on the vehicle's clock."""
    ends = [s.at_s for s in plan.steps[1:]] + [plan.duration_s]
    out = []
    for before, step, end in zip(plan.steps, plan.steps[1:], ends[1:], strict=False):
        if step.heading_offset_deg != before.heading_offset_deg:
            out.append(
                FlownStep(
                    t0_usec * 1e-6 + step.at_s,
                    course_rad + math.radians(before.heading_offset_deg),
                    course_rad + math.radians(step.heading_offset_deg),
                    step.speed_mps,
                    end - step.at_s,
                )
            )
    return out


def _step_checks(tune: LiveTune, data: LogData, proposal: Proposal) -> list[StepComparison]:
    """The zig-zag's steps as flown with the vehicle's gains, against the model's prediction."""
    old = tune.old
    return compare_steps(
        data.series,
        proposal.heading_model,
        flown_steps(tune.options.plan, tune.t0_usec, tune.course_rad),
        Gains(old["HDG_KP"], old["HDG_KI"], old["HDG_KD"]),
        int(old["HDG_FORM"]),
        proposal.settings,
    )


def _finite(values: dict[str, Any]) -> dict[str, Any]:
    """Numbers for JSON, which has no inf or NaN: those become null."""
    return {
        k: (round(v, 4) if math.isfinite(v) else None) if isinstance(v, float) else v
        for k, v in values.items()
    }


def _check_lines(tune: LiveTune, checks: list[StepComparison]) -> list[str]:
    old = tune.old
    gains = f"HDG_KP {old['HDG_KP']:g}, HDG_KI {old['HDG_KI']:g}, HDG_KD {old['HDG_KD']:g}"
    lines = [f"the zig-zag as flown with the gains it had ({gains}), measured and predicted:"]
    for c in checks:
        lines.append(
            f"  {c.step_deg:g} deg steps at {c.speed_mps:.2f} m/s ({c.steps}): overshoot "
            f"{c.measured_overshoot_pct:.1f} % measured, {c.predicted_overshoot_pct:.1f} % "
            f"predicted; 90 % rise {c.measured_rise_s:.2f} s measured, "
            f"{c.predicted_rise_s:.2f} s predicted"
        )
    return lines if checks else []


def _compare(tune: LiveTune, proposal: Proposal) -> None:
    for name in PARAM_ORDER:
        if name in proposal.params:
            tune.say(f"  {name}: {tune.old[name]:g} now, {proposal.params[name]:g} proposed")


async def _main(options: LiveOptions, analyse: Analyse, show: Show) -> tuple[int, str]:
    try:
        link = await open_link(options.url)
    except LinkError as exc:
        return EXIT_USAGE, f"--connect {options.url}: {exc}"
    try:
        return await _session(link, options, analyse, show)
    finally:
        link.close()


def run_live(options: LiveOptions, analyse: Analyse, show: Show, prog: str) -> int:
    """The live tune from start to end; the last line on stderr unless all went well."""
    code, line = asyncio.run(_main(options, analyse, show))
    if code in (EXIT_DONE, EXIT_REFUSED):
        say(line, options)
    elif code == EXIT_USAGE:
        print(f"{prog}: error: {line}", file=sys.stderr)
    else:
        print(f"{prog}: {line}", file=sys.stderr)
    return code
