"""`python -m sitl.run` (what `make run` starts): the simulator and the autopilot, live.

Two processes, as a user would start them by hand: `python -m sitl` in real
time (or `--speedup X`) sending HIL frames to `python -m autopilot`, whose
ground-station link is `udpout:127.0.0.1:14550` by default, where
QGroundControl and MAVProxy listen. Runs until Ctrl-C (or SIGTERM, or the terminal
closing), then stops both and says how they ended.

The simulator starts once the autopilot listens on the HIL port: in real time the
simulator sends whether or not anyone hears, and at a speed-up the frames of the
autopilot's start-up (seconds of simulated time at 10x) would be lost.

Stopping. The two run in process groups of their own, so Ctrl-C reaches this
launcher alone, and each gets exactly one SIGTERM from it: handled, it shuts down
as Ctrl-C would; still starting (importing), it ends without a word. The terminal's
SIGINT used to reach all three and the launcher's own came second, so a child
already shutting down, or still importing, printed a KeyboardInterrupt traceback.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from collections.abc import Sequence
from pathlib import Path

from drivers.cli import ArgumentParser, fail, positive_float
from sitl.launch import Process

PROG = "python -m sitl.run"
DEFAULT_SIM_PORT = 14560
POLL_S = 0.5
LISTEN_TIMEOUT_S = 15.0  # the autopilot's start (imports, config) before its HIL port is bound
PROC_NET_UDP = Path("/proc/net/udp")


def udp_port_bound(port: int) -> bool | None:
    """Whether a UDP socket is bound to `port` (Linux's table); None where it cannot be told."""
    try:
        lines = PROC_NET_UDP.read_text().splitlines()[1:]
    except OSError:
        return None
    suffix = f":{port:04X}"
    return any(line.split()[1].endswith(suffix) for line in lines if len(line.split()) > 1)


def wait_until_listening(port: int, process: Process, timeout_s: float = LISTEN_TIMEOUT_S) -> None:
    """Until the autopilot has bound its HIL port (or exited, or the deadline passed)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and process.returncode is None:
        bound = udp_port_bound(port)
        if bound is None:
            time.sleep(2.0)  # no table to read: give the autopilot a fixed head start
            return
        if bound:
            return
        time.sleep(0.05)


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
    parser.add_argument(
        "--boat",
        metavar="FILE.toml",
        help="the simulated boat (python -m sitl --config), e.g. configs/boats/heavy.toml",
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
    stop = threading.Event()
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, lambda *_: stop.set())
    try:
        return _run(argv, stop)
    except KeyboardInterrupt:  # only before the handlers above were installed
        return 130


def _run(argv: Sequence[str] | None, stop: threading.Event) -> int:
    args = build_parser().parse_args(argv)
    if not 0 < args.sim_port < 65536:
        fail(PROG, f"--sim-port: {args.sim_port} is not a port")
    if args.scenario:
        _check_scenario(args.scenario)
    if args.boat and not Path(args.boat).is_file():
        fail(PROG, f"--boat {args.boat}: no such file")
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
    if args.boat:
        sim_args += ["--config", args.boat]
    if args.seed is not None:
        sim_args += ["--seed", str(args.seed)]
    if args.truth:
        sim_args += ["--truth", args.truth]

    autopilot = Process("autopilot", autopilot_args, own_group=True)
    wait_until_listening(args.sim_port, autopilot)
    sim = Process("sitl", sim_args, own_group=True)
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
    sim_code = sim.stop(sig=signal.SIGTERM)
    autopilot_code = autopilot.stop(sig=signal.SIGTERM)
    if ended:
        print(f"{PROG}: {ended}; stopped the other", file=sys.stderr)
        return 1
    print(f"{PROG}: stopped (simulator {sim_code}, autopilot {autopilot_code})", file=sys.stderr)
    return 0


def _check_scenario(path: str) -> None:
    """The simulator's keys of a scenario, read as the simulator will: before anything starts."""
    from drivers.tomlconfig import ConfigError
    from sitl.cli import load_scenario  # the simulator's modules, only when a scenario is given

    try:
        load_scenario(path)
    except ConfigError as exc:
        fail(PROG, f"--scenario: {exc}")


if __name__ == "__main__":
    sys.exit(main())
