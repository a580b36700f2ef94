"""`python -m sitl.run` (what `make run` starts): the simulator and the autopilot, live.

Two processes, as a user would start them by hand: `python -m sitl` in real
time (or `--speedup X`) sending HIL frames to `python -m autopilot`, whose
ground-station link is `udpout:127.0.0.1:14550` by default, where
QGroundControl and MAVProxy listen. Runs until Ctrl-C (or SIGTERM), then stops
both and says how they ended.
"""

from __future__ import annotations

import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path

from drivers.cli import ArgumentParser, fail, positive_float
from sitl.launch import Process

PROG = "python -m sitl.run"
DEFAULT_SIM_PORT = 14560
POLL_S = 0.5


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(
        prog=PROG,
        description="Start the simulator and the autopilot in real time; connect a ground "
        "station (QGroundControl, Mission Planner, MAVProxy, MAVSDK) to UDP 14550. Ctrl-C stops.",
    )
    parser.add_argument(
        "--speedup", type=positive_float, default=1.0, help="simulated seconds per second"
    )
    parser.add_argument(
        "--scenario",
        metavar="FILE.toml",
        help="take home, environment, faults and seed from a scenario file",
    )
    parser.add_argument("--seed", type=int, metavar="N", help="the simulator's seed")
    parser.add_argument(
        "--gcs",
        metavar="URL",
        action="append",
        help="ground-station link(s) of the autopilot (default udpout:127.0.0.1:14550)",
    )
    parser.add_argument(
        "--sim-port", type=int, default=DEFAULT_SIM_PORT, help="UDP port of the HIL link"
    )
    parser.add_argument("--log-dir", metavar="DIR", default="logs", help="where the tlog goes")
    parser.add_argument(
        "--state-dir",
        metavar="DIR",
        default="state",
        help="the autopilot's state folder: parameters a ground station set, the mission, the "
        "signing key (default state/)",
    )
    parser.add_argument(
        "--truth", metavar="FILE.csv", help="write the simulator's true state to this CSV"
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if not 0 < args.sim_port < 65536:
        fail(PROG, f"--sim-port: {args.sim_port} is not a port")
    if args.scenario and not Path(args.scenario).is_file():
        fail(PROG, f"--scenario {args.scenario}: no such file")
    autopilot_args = [
        "-m",
        "autopilot",
        "--sim",
        f"udpin:127.0.0.1:{args.sim_port}",
        "--log-dir",
        args.log_dir,
        "--state-dir",
        args.state_dir,
    ]
    for url in args.gcs or []:
        autopilot_args += ["--gcs", url]
    sim_args = [
        "-m",
        "sitl",
        "--connect",
        f"udpout:127.0.0.1:{args.sim_port}",
        "--speedup",
        repr(args.speedup),
    ]
    if args.scenario:
        sim_args += ["--scenario", args.scenario]
    if args.seed is not None:
        sim_args += ["--seed", str(args.seed)]
    if args.truth:
        sim_args += ["--truth", args.truth]

    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    autopilot = Process("autopilot", autopilot_args)
    sim = Process("sitl", sim_args)
    gcs = ", ".join(args.gcs or ["udpout:127.0.0.1:14550"])
    print(
        f"{PROG}: simulator and autopilot running; ground station on {gcs}. Ctrl-C stops.",
        file=sys.stderr,
        flush=True,
    )
    ended = ""
    while not stop.wait(POLL_S):
        for process in (autopilot, sim):
            if process.returncode is not None:
                ended = f"{process.name} exited {process.returncode}"
        if ended:
            break
    sim_code, autopilot_code = sim.stop(), autopilot.stop()
    if ended:
        print(f"{PROG}: {ended}; stopped the other", file=sys.stderr)
        return 1
    print(f"{PROG}: stopped (simulator {sim_code}, autopilot {autopilot_code})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
