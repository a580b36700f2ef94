"""`python -m autopilot.tune LOG`: identify the boat from a recorded manoeuvre, design both PIDs.

Reads our tlog (autopilot.tuning.logdata), fits the heading's Nomoto model per
speed and the speed model, designs the heading and speed gains on the
discrete closed loop (autopilot.tuning.design), prints the predicted figures
and the proposed gains as parameter assignments (SPD_KP=...). It writes
nothing to a vehicle: set the values with a ground station, or pass them to
`python -m autopilot --param` or `python -m sitl.scenario --param`.

Exit codes: 0 gains proposed for both loops; 1 a loop's model or design was
refused (the reason is printed, what could be proposed still is); 2 bad
arguments or a log without a manoeuvre.

`--connect URL` (fly the manoeuvre live as a ground station, PARAM_SET on
acceptance) is a later step; it will run the same `propose` on what it records.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence

from autopilot.tuning.logdata import read_tlog
from autopilot.tuning.proposal import FORMS, TuneSettings, propose
from autopilot.tuning.report import text_lines, to_json_dict
from drivers.cli import ArgumentParser, fail, positive_float
from drivers.errors import JetpilotError

PROG = "python -m autopilot.tune"


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(
        prog=PROG,
        description="Identify the boat's heading (Nomoto model with dead time, per speed) and "
        "speed dynamics from a recorded manoeuvre, design the heading and speed PIDs on the "
        "discrete closed loop, and print the proposed gains. Writes nothing to a vehicle.",
    )
    parser.add_argument(
        "log",
        metavar="LOG",
        nargs="?",
        help="the autopilot's .tlog of the "
        "manoeuvre (configs/scenarios/tune_zigzag.toml flies one in SITL)",
    )
    parser.add_argument(
        "--connect",
        metavar="URL",
        help="fly the manoeuvre live as a ground station (not yet available)",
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
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.connect:
        fail(
            PROG,
            "--connect: the live manoeuvre is not available yet; fly "
            "configs/scenarios/tune_zigzag.toml (or by hand) and pass its tlog",
        )
    if not args.log:
        fail(PROG, "give the LOG of a manoeuvre (or --connect URL)")
    try:
        data = read_tlog(args.log)
    except JetpilotError as exc:  # unreadable, or no manoeuvre in it
        fail(PROG, str(exc))
    settings = TuneSettings.from_params(data.params, FORMS.get(args.form))
    if args.ts is not None or args.speed is not None:
        from dataclasses import replace

        settings = replace(
            settings,
            ctrl_ts=args.ts if args.ts is not None else settings.ctrl_ts,
            design_speed_mps=args.speed if args.speed is not None else settings.design_speed_mps,
        )
    proposal = propose(data.series, settings)
    if args.plot:
        from autopilot.tuning.plot import plot

        try:
            plot(proposal, data.series, args.plot)
        except OSError as exc:
            fail(PROG, f"--plot {args.plot}: {exc.strerror}")
    if args.json:
        summary = to_json_dict(proposal, args.log)
        summary["log_notes"] = list(data.series.notes)
        json.dump(summary, sys.stdout)
        sys.stdout.write("\n")
    else:
        for note in data.series.notes:
            print(f"log: {note}")
        for line in text_lines(proposal):
            print(line)
    return 0 if proposal.complete else 1


if __name__ == "__main__":
    sys.exit(main())
