"""`python -m autopilot.tune (--connect URL | LOG)`: identify the boat, design both PIDs.

Offline, `LOG` is a tlog (autopilot.tuning.logdata): the autopilot's own, or the
one the live tune writes as a ground station. It fits the heading's Nomoto
model per speed and the speed model, designs the heading and speed gains on
the discrete closed loop (autopilot.tuning.design), prints the predicted
figures and the proposed gains as parameter assignments (SPD_KP=...), and
writes nothing to a vehicle: set the values with a ground station, or pass
them to `python -m autopilot --param` or `python -m sitl.scenario --param`.

Live, `--connect URL` flies the manoeuvre as a ground station, records it to a
tlog, runs exactly the offline path on that file, and writes the gains with
PARAM_SET when the user accepts them (autopilot.tune_live.session, which says
what it does, the abort rules and the exit codes).

Exit codes: 0 gains proposed for both loops (live: and written, or declined);
1 a loop's model or design was refused (the reason is printed, what could be
proposed still is); 2 bad arguments or a log without a manoeuvre; 3 (live) the
session stopped early: an abort, or the vehicle silent or refusing.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from autopilot.signing import read_key_file
from autopilot.tune_live.plan import (
    HOLD_S,
    HOLDS,
    SPEED_STEP_S,
    SPEED_STEPS_MPS,
    STEP_DEG,
    STRAIGHT_S,
    ZIGZAG_SPEEDS_MPS,
    PlanError,
    build_plan,
)
from autopilot.tuning.logdata import LogData, read_tlog
from autopilot.tuning.proposal import FORMS, Proposal, TuneSettings, propose
from autopilot.tuning.report import text_lines, to_json_dict
from drivers.cli import ArgumentParser, fail, positive_float
from drivers.errors import JetpilotError

PROG = "python -m autopilot.tune"
# Flags of the live tune only: given with a LOG they are a mistake, said as such.
LIVE_ONLY = (
    "yes", "accept", "source_system", "tlog", "speed_steps", "zigzag_speeds", "holds",
    "hold_s", "step_deg", "speed_step_s", "straight_s", "connect_timeout", "link_timeout",
    "arm_timeout", "signing_key",
)  # fmt: skip


def speeds(text: str) -> tuple[float, ...]:
    """An argparse type: speeds in m/s separated by commas, each > 0."""
    try:
        return tuple(positive_float(part) for part in text.split(","))
    except argparse.ArgumentTypeError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: {exc}") from None


def sysid(text: str) -> int:
    if not text.isdigit() or not 1 <= int(text) <= 255:
        raise argparse.ArgumentTypeError(f"{text!r} is not a system id (1..255)")
    return int(text)


def count(text: str) -> int:
    if not text.isdigit():
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number")
    return int(text)


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(
        prog=PROG,
        description="Identify the boat's heading (Nomoto model with dead time, per speed) and "
        "speed dynamics from a manoeuvre, design the heading and speed PIDs on the discrete "
        "closed loop, and propose the gains: from a recorded LOG (writes nothing), or live with "
        "--connect (flies the manoeuvre as a ground station, writes the gains if you accept).",
    )
    parser.add_argument(
        "log",
        metavar="LOG",
        nargs="?",
        help="a .tlog of the manoeuvre: the autopilot's (configs/scenarios/tune_zigzag.toml "
        "flies one in SITL) or one the live tune wrote",
    )
    parser.add_argument(
        "--connect",
        metavar="URL",
        help="fly the manoeuvre live as a ground station on this link (udpin:HOST:PORT, "
        "udpout:HOST:PORT, tcp:HOST:PORT, DEVICE:BAUD)",
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    parser.add_argument(
        "--plot",
        metavar="FILE.png",
        help="draw the models against the held-out data and the predicted loops",
    )
    parser.add_argument(
        "--form",
        choices=sorted(FORMS),
        help="PID form of both loops: positional (eq. 30) or velocity (eq. 37); "
        "default: the log's HDG_FORM, else positional",
    )
    parser.add_argument(
        "--ts",
        type=positive_float,
        metavar="S",
        help="control period to design for (default: the log's CTRL_TS, else "
        "the parameter's default)",
    )
    parser.add_argument(
        "--speed",
        type=positive_float,
        metavar="MPS",
        help="speed to design for (default: the log's WP_SPEED, else its default)",
    )
    live = parser.add_argument_group("live tune (--connect)")
    live.add_argument("--yes", action="store_true", help="start without asking (scripts)")
    live.add_argument(
        "--accept", action="store_true", help="write the proposed gains without asking (scripts)"
    )
    live.add_argument(
        "--source-system",
        type=sysid,
        metavar="N",
        help="this ground station's system id (default: the vehicle's SYSID_MYGCS, read at "
        "connect; 255 until then), the one whose heartbeats keep its failsafe quiet",
    )
    live.add_argument(
        "--signing-key",
        metavar="FILE",
        help="the boat's MAVLink signing key (64 hex digits, as the autopilot's --signing-key): "
        "sign every packet, for a link that requires signing",
    )
    live.add_argument(
        "--tlog",
        metavar="FILE.tlog",
        help="where the session is recorded (default logs/tune-YYYYmmdd-HHMMSS.tlog)",
    )
    default_steps = ",".join(f"{v:g}" for v in SPEED_STEPS_MPS)
    default_zigzag = ",".join(f"{v:g}" for v in ZIGZAG_SPEEDS_MPS)
    live.add_argument(
        "--speed-steps",
        type=speeds,
        default=SPEED_STEPS_MPS,
        metavar="V,V,...",
        help=f"speed steps on the course, m/s (default {default_steps})",
    )
    live.add_argument(
        "--speed-step-s",
        type=positive_float,
        default=SPEED_STEP_S,
        metavar="S",
        help=f"time at each speed step (default {SPEED_STEP_S:g})",
    )
    live.add_argument(
        "--zigzag-speeds",
        type=speeds,
        default=ZIGZAG_SPEEDS_MPS,
        metavar="V,V,...",
        help=f"speeds of the zig-zags, m/s (default {default_zigzag})",
    )
    live.add_argument(
        "--straight-s",
        type=positive_float,
        default=STRAIGHT_S,
        metavar="S",
        help=f"on the course before each zig-zag (default {STRAIGHT_S:g})",
    )
    live.add_argument(
        "--holds",
        type=count,
        default=HOLDS,
        metavar="N",
        help=f"heading holds per zig-zag speed: +step, 0, -step, 0, ... (default {HOLDS})",
    )
    live.add_argument(
        "--hold-s",
        type=positive_float,
        default=HOLD_S,
        metavar="S",
        help=f"time of each heading hold (default {HOLD_S:g})",
    )
    live.add_argument(
        "--step-deg",
        type=positive_float,
        default=STEP_DEG,
        metavar="DEG",
        help=f"the zig-zag's heading step (default {STEP_DEG:g})",
    )
    live.add_argument(
        "--connect-timeout",
        type=positive_float,
        default=10.0,
        metavar="S",
        help="wait this long for the vehicle's first heartbeat (default 10)",
    )
    live.add_argument(
        "--link-timeout",
        type=positive_float,
        default=3.0,
        metavar="S",
        help="the link is lost after this long without a heartbeat (default 3)",
    )
    live.add_argument(
        "--arm-timeout",
        type=positive_float,
        default=60.0,
        metavar="S",
        help="wait this long for a disarmed boat's pre-arm checks (default 60)",
    )
    return parser


def analyse(
    log: str | Path, form: str | None, ts: float | None, speed: float | None
) -> tuple[LogData, Proposal]:
    """The offline path, whatever recorded the log: read it, identify, design.

    LogError or LogDataError (JetpilotError) when the log is unreadable or holds no
    manoeuvre."""
    data = read_tlog(log)
    settings = TuneSettings.from_params(data.params, FORMS.get(form) if form else None)
    settings = replace(
        settings,
        ctrl_ts=ts if ts is not None else settings.ctrl_ts,
        design_speed_mps=speed if speed is not None else settings.design_speed_mps,
    )
    return data, propose(data.series, settings)


def show(
    args: argparse.Namespace,
    proposal: Proposal,
    data: LogData,
    log: str | Path,
    live: dict[str, Any] | None = None,
) -> None:
    """The plot, and the report: lines for a terminal or one JSON object."""
    if args.plot:
        from autopilot.tuning.plot import plot

        try:
            plot(proposal, data.series, args.plot)
        except OSError as exc:
            print(f"{PROG}: --plot {args.plot}: {exc.strerror}", file=sys.stderr)
    if args.json:
        summary = to_json_dict(proposal, str(log))
        summary["log_notes"] = list(data.series.notes)
        if live is not None:
            summary["live"] = live
        json.dump(summary, sys.stdout)
        sys.stdout.write("\n")
        sys.stdout.flush()
    else:
        for note in data.series.notes:
            print(f"log: {note}")
        for line in text_lines(proposal):
            print(line)
        sys.stdout.flush()


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.connect and args.log:
        fail(PROG, "give either a LOG or --connect URL, not both")
    if args.connect:
        return live(args)
    if not args.log:
        fail(PROG, "give the LOG of a manoeuvre (or --connect URL)")
    defaults = build_parser().parse_args([])
    given = [n for n in LIVE_ONLY if getattr(args, n) != getattr(defaults, n)]
    if given:
        fail(PROG, f"--{given[0].replace('_', '-')} is for the live tune (--connect URL)")
    try:
        data, proposal = analyse(args.log, args.form, args.ts, args.speed)
    except JetpilotError as exc:  # unreadable, or no manoeuvre in it
        fail(PROG, str(exc))
    show(args, proposal, data, args.log)
    return 0 if proposal.complete else 1


def live(args: argparse.Namespace) -> int:
    from autopilot.tune_live.session import LiveOptions, run_live

    try:
        plan = build_plan(
            args.speed_steps,
            args.zigzag_speeds,
            speed_step_s=args.speed_step_s,
            straight_s=args.straight_s,
            holds=args.holds,
            hold_s=args.hold_s,
            step_deg=args.step_deg,
        )
    except PlanError as exc:
        fail(PROG, str(exc))
    key = None
    if args.signing_key is not None:
        try:
            key = read_key_file(args.signing_key)
        except JetpilotError as exc:
            fail(PROG, str(exc))
    tlog = Path(args.tlog or f"logs/tune-{time.strftime('%Y%m%d-%H%M%S')}.tlog")
    if tlog.exists():
        fail(PROG, f"--tlog {tlog}: exists already (a session never writes over another)")
    options = LiveOptions(
        url=args.connect,
        plan=plan,
        log_path=tlog,
        yes=args.yes,
        accept=args.accept,
        json=args.json,
        source_system=args.source_system,
        connect_timeout_s=args.connect_timeout,
        link_timeout_s=args.link_timeout,
        arm_timeout_s=args.arm_timeout,
        signing_key=key,
    )

    def analysed(log: Path) -> tuple[LogData, Proposal]:
        return analyse(log, args.form, args.ts, args.speed)

    def shown(proposal: Proposal, data: LogData, log: Path, extra: dict[str, Any] | None) -> None:
        show(args, proposal, data, log, extra)

    return run_live(options, analysed, shown, PROG)


if __name__ == "__main__":
    sys.exit(main())
