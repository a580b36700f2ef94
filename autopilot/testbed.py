"""`python -m autopilot.testbed`: the paper's testbed, as JSON, CSV and a PNG of Figs. 21-25."""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence

from autopilot.control import testbed
from drivers.cli import ArgumentParser, fail, finite_float


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(
        prog="python -m autopilot.testbed",
        description="Step response of the paper's testbed: a digital PID (positional form, "
        "eq. 30, and velocity form, eq. 37) on an integrator behind a zero-order hold, "
        "computed block by block and by the difference equations (67) and (72), against "
        "the analog loop of eq. (76).",
    )
    parser.add_argument("--ts", type=finite_float, default=0.03, help="sampling period T_s [s]")
    parser.add_argument("--kp", type=finite_float, default=2.0, help="proportional gain K_pc")
    parser.add_argument("--ki", type=finite_float, default=1.0, help="integral gain K_ic [1/s]")
    parser.add_argument("--kd", type=finite_float, default=0.0, help="derivative gain K_dc [s]")
    parser.add_argument(
        "--duration", type=finite_float, default=10.0, help="simulated time [s] (default 10)"
    )
    parser.add_argument("--json", action="store_true", help="print one JSON object on stdout")
    parser.add_argument("--csv", metavar="FILE", help="write one row per sample to FILE")
    parser.add_argument("--plot", metavar="FILE.png", help="draw Figs. 21-25 and the poles")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        result = testbed.run(ts=args.ts, kp=args.kp, ki=args.ki, kd=args.kd, duration=args.duration)
    except ValueError as exc:
        fail(parser.prog, str(exc))
    try:
        if args.csv:
            testbed.write_csv(result, args.csv)
        if args.plot:
            testbed.plot(result, args.plot)
    except OSError as exc:
        fail(parser.prog, f"cannot write {exc.filename}: {exc.strerror}")
    summary = testbed.to_json_dict(result)
    if args.json:
        json.dump(summary, sys.stdout)
        sys.stdout.write("\n")
    else:
        analog = summary["analog"]
        print(f"analog:     peak {analog['peak']} at {analog['peak_time']} s")  # type: ignore[index]
        for form in ("positional", "velocity"):
            lr = summary[form]
            print(
                f"{form + ':':11} peak {lr['peak']} at {lr['peak_time']} s, "  # type: ignore[index]
                f"{'stable' if lr['stable'] else 'UNSTABLE'}, "  # type: ignore[index]
                f"block vs equation {lr['block_vs_equation_max_abs']:.1e}"  # type: ignore[index]
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
