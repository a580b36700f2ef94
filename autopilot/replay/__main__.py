"""`python -m autopilot.replay LOG`: a telemetry log summarised, streamed back, reported on.

Exit codes: 0 done, or a stream stopped by Ctrl-C/SIGTERM (it says where);
2 bad arguments, a file that is not a usable log, a link or a folder that
cannot be opened. User errors print one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import signal
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

from autopilot.replay.load import LoadedLog, load
from autopilot.replay.refly import REFLY_TYPES
from autopilot.replay.setup import parse_changes
from autopilot.replay.stream import ProgressLine, StreamResult, stream
from drivers.cli import ArgumentParser, fail, finite_float, positive_float
from drivers.errors import JetpilotError
from drivers.links import LinkError, parse_url

PROG = "python -m autopilot.replay"


class _UsageError(JetpilotError):
    """A flag that does not fit the log (--from past its end)."""


def non_negative_float(text: str) -> float:
    value = finite_float(text)
    if value < 0.0:
        raise argparse.ArgumentTypeError(f"{text!r} must be >= 0")
    return value


def _url(text: str) -> str:
    """A connection URL, checked before the log is read (the link opens later)."""
    try:
        parse_url(text)
    except LinkError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(
        prog=PROG,
        description="Read a telemetry log (.tlog: ours, MAVProxy's, QGroundControl's, Mission "
        "Planner's) and print what it holds; stream it back to a ground station as if the "
        "vehicle were live (--to); write plots, a JSON summary and an HTML page (--report).",
    )
    parser.add_argument("log", metavar="LOG", help="the .tlog file")
    parser.add_argument(
        "--to",
        metavar="URL",
        type=_url,
        help="stream the vehicle's packets to a ground station at URL, with the log's timing "
        "(udpout:127.0.0.1:14550 reaches QGroundControl, MAVProxy and Mission Planner on "
        "their default port; also udpin:, tcp:, tcpin:, DEVICE:BAUD). The recorded ground "
        "station's own packets and the simulator's link are left out; the station's requests "
        "are answered from the log (parameters, mission), changes refused. Paced by the "
        "vehicle's own clock (time_boot_ms) when the record stamps are compressed (a sped-up "
        "simulation). On a listening URL it starts when a station is there (tcpin: a client "
        "connects; udpin: a peer is heard). "
        "Ctrl-C stops",
    )
    parser.add_argument(
        "--speed",
        type=positive_float,
        default=1.0,
        metavar="X",
        help="with --to: X times faster than the log's timing (default 1)",
    )
    parser.add_argument(
        "--from",
        dest="from_s",
        type=non_negative_float,
        default=0.0,
        metavar="S",
        help="with --to: start S seconds into the log (on its timeline; default 0)",
    )
    parser.add_argument(
        "--loop", action="store_true", help="with --to: start again at the end, until Ctrl-C"
    )
    parser.add_argument(
        "--report",
        metavar="DIR",
        help="write DIR/*.png, DIR/summary.json and DIR/report.html (self-contained) of what "
        "the log holds: track, speed and heading against setpoints, loops, estimator, "
        "commands and RPM, events",
    )
    parser.add_argument(
        "--rerun",
        action="store_true",
        help="feed the log's sensor messages (our simulator's HIL frames, or a flight "
        "controller's RAW_IMU/SCALED_IMU*/GPS_RAW_INT) and its ground station's messages "
        "through our estimator and controllers again, as fast as they go, on the log's own "
        "clock; compare the outputs with the logged ones (outputs_max_abs_diff) and the "
        "estimate with the log's own and its truth",
    )
    parser.add_argument(
        "--param",
        metavar="NAME=VALUE",
        action="append",
        default=[],
        help="with --rerun: what if this parameter had been VALUE from the start (repeatable): "
        "the commands on the same inputs, open loop; with --refly: flown closed loop",
    )
    parser.add_argument(
        "--refly",
        action="store_true",
        help="turn the log's mission, home, parameters and the current its drift shows into a "
        "scenario and fly it in the simulator twice, as logged and with the --param changes; "
        "compare the two tracks (cross-track RMS, time, energy)",
    )
    parser.add_argument(
        "--refly-dir",
        metavar="DIR",
        help="with --refly: keep the scenario, both runs' logs and the track plot here",
    )
    parser.add_argument(
        "--json", action="store_true", help="print the summary as one JSON object on stdout"
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.param and not (args.rerun or args.refly):
        parser.error("--param needs --rerun or --refly")
    if args.refly_dir is not None and not args.refly:
        parser.error("--refly-dir needs --refly")
    if args.to is None:
        for flag, given in (
            ("--speed", args.speed != 1.0),
            ("--from", args.from_s != 0.0),
            ("--loop", args.loop),
        ):
            if given:
                parser.error(f"{flag} needs --to URL")
    started = time.monotonic()
    try:
        changes = parse_changes(args.param)  # before the log is read: one line if bad
        if args.report is not None:
            from autopilot.replay.report import write_report  # matplotlib: only when drawing

            report = write_report(args.log, args.report)
            summary = report.summary
            if not args.json:
                print(f"report: {report.html} ({len(report.plots)} plots)")
                for name, why in report.skipped.items():
                    print(f"  not drawn: {name}: {why}")
            log = load(args.log) if args.to is not None else None
        else:
            log = load(args.log, REFLY_TYPES if args.refly else ())
            summary = log.summary()
        if args.rerun or args.refly:
            from autopilot.replay.whatif import refly, rerun  # the vehicle: only when re-run

            if log is None or (args.refly and not log.index.of("ATTITUDE")):
                log = load(args.log, REFLY_TYPES if args.refly else ())
            # A report has re-run the log already; only a what-if needs another pass.
            if args.rerun and (args.report is None or changes):
                summary |= rerun(log, changes, quiet=args.json)
            if args.refly:
                summary["refly"] = refly(log, changes, args.refly_dir, quiet=args.json)
        if args.to is not None:
            assert log is not None
            summary["stream"] = _stream(log, args)
    except JetpilotError as exc:
        fail(parser.prog, str(exc))
    except KeyboardInterrupt:  # before the stream began: nothing to close, nothing half done
        print(f"{parser.prog}: stopped (Ctrl-C)", file=sys.stderr)
        return 0
    summary["wall_time_s"] = round(time.monotonic() - started, 3)
    if args.json:
        json.dump(summary, sys.stdout)
        sys.stdout.write("\n")
    elif args.report is None and args.to is None and not (args.rerun or args.refly):
        _print_summary(summary)
    return 0


def _stream(log: LoadedLog, args: argparse.Namespace) -> dict[str, Any]:
    duration = log.timeline.duration_s
    if args.from_s > duration:
        raise _UsageError(f"--from {args.from_s:g} is past the end of the log ({duration:.1f} s)")

    def announce() -> None:
        # On stderr, with --json too: stdout holds only the JSON.
        print(f"streaming {log.path.name} to {args.to}: {log.timeline.reason}", file=sys.stderr)
        if parse_url(args.to).listening:
            print(f"  waiting for a ground station on {args.to}", file=sys.stderr)
        if not log.origins.to_ground_station.any():
            print("  nothing in this log is the vehicle's own to send", file=sys.stderr)
        elif not log.vehicle.modes:
            print(
                "  the log has no HEARTBEAT of a vehicle: a ground station will not show it",
                file=sys.stderr,
            )

    progress = ProgressLine(duration, args.speed, args.loop)
    result = asyncio.run(_run_stream(log, args, progress, announce))
    print(_stream_line(result, duration, args.speed), file=sys.stderr)
    return {
        "url": args.to,
        "speed": args.speed,
        "from_s": args.from_s,
        "clock": log.timeline.clock,
        "sent": result.sent,
        "passes": result.passes,
        "position_s": round(result.position_s, 3),
        "stopped": result.stopped,
        "wall_time_s": round(result.wall_time_s, 3),
        "answered": result.answered,
        "ignored": result.ignored,
        "link_dropped": result.link_dropped,
    }


async def _run_stream(
    log: LoadedLog, args: argparse.Namespace, progress: ProgressLine, announce: Callable[[], None]
) -> StreamResult:
    task = asyncio.current_task()
    assert task is not None
    # Ctrl-C is asyncio.run's own cancellation; SIGTERM gets the same.
    asyncio.get_running_loop().add_signal_handler(signal.SIGTERM, task.cancel)
    return await stream(log, args.to, args.speed, args.from_s, args.loop, progress, announce)


def _stream_line(result: StreamResult, duration_s: float, speed: float) -> str:
    how = "stopped" if result.stopped else "done"
    return (
        f"{how}: {result.sent} packets sent in {result.wall_time_s:.1f} s, up to"
        f" {result.position_s:.1f} of {duration_s:.1f} s of the log at {speed:g}x"
        + (f", {result.passes} full pass(es)" if result.passes > 1 else "")
    )


def _print_summary(summary: dict[str, Any]) -> None:
    print(f"{summary['log']}: {summary['messages']:,} messages, {summary['log_duration_s']:.1f} s")
    print(f"  {summary['clock_reason']}")
    print(
        f"  vehicle {summary['vehicle']}, ground station(s) "
        f"{', '.join(summary['ground_stations']) or 'none'}"
    )
    skipped = []
    if summary["bad_data"]:
        skipped.append(
            f"{summary['bad_data']} stretch(es) of non-MAVLink bytes"
            f" ({summary['bad_data_bytes']:,} bytes)"
        )
    if summary["unknown_id"]:
        skipped.append(f"{summary['unknown_id']} record(s) of unknown messages")
    if summary["truncated_tail_bytes"]:
        skipped.append(f"a last record cut short ({summary['truncated_tail_bytes']} bytes)")
    if skipped:
        print("  skipped: " + ", ".join(skipped))
    if summary["mavlink1"]:
        print(f"  {summary['mavlink1']} MAVLink 1 packet(s)")
    top = sorted(summary["types"].items(), key=lambda kv: -kv[1])[:12]
    print("  " + ", ".join(f"{name} {count}" for name, count in top))


if __name__ == "__main__":
    sys.exit(main())
