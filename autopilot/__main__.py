"""`python -m autopilot`: the autopilot process (see CONTRACT.md for the flags)."""

from __future__ import annotations

import asyncio
import contextlib
import signal
import sys
from collections.abc import Sequence
from pathlib import Path

from autopilot.app import Autopilot
from autopilot.config import ACTUATOR_BACKENDS, load_config
from autopilot.params import Params
from drivers.cli import ArgumentParser, fail
from drivers.links import LinkError
from drivers.tomlconfig import ConfigError

PROG = "python -m autopilot"


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(
        prog=PROG,
        description="The jetpilot autopilot: estimator, speed and heading PIDs, guidance, "
        "modes and failsafes, with MAVLink 2 ground-station links. Runs until SIGINT/SIGTERM.",
    )
    parser.add_argument(
        "--config", metavar="FILE", help="autopilot TOML (default configs/autopilot.toml)"
    )
    parser.add_argument(
        "--sim",
        metavar="URL",
        help="simulator link, e.g. udpin:127.0.0.1:14560 (the default: listen for SITL)",
    )
    parser.add_argument(
        "--gcs",
        metavar="URL",
        action="append",
        help="ground-station link; repeat for several (default udpout:127.0.0.1:14550)",
    )
    parser.add_argument("--log-dir", metavar="DIR", help="where the .tlog goes (default logs/)")
    parser.add_argument(
        "--actuators",
        choices=ACTUATOR_BACKENDS[:1],
        help="actuator backend: hil, HIL_ACTUATOR_CONTROLS to the simulator (the only one so far)",
    )
    parser.add_argument("--sysid", type=int, metavar="N", help="MAVLink system id (1..255)")
    parser.add_argument(
        "--param",
        metavar="NAME=VALUE",
        action="append",
        default=[],
        help="set a parameter at start, e.g. --param WP_SPEED=2 (repeatable)",
    )
    return parser


def _parse_param(text: str) -> tuple[str, float]:
    name, sep, value = text.partition("=")
    if not sep:
        raise ValueError(f"--param {text!r}: expected NAME=VALUE")
    try:
        return name.strip().upper(), float(value)
    except ValueError:
        raise ValueError(f"--param {text!r}: {value!r} is not a number") from None


async def _serve(autopilot: Autopilot, sim: str | None, gcs: Sequence[str]) -> None:
    try:
        await autopilot.open(sim, gcs)
    except LinkError:
        autopilot.close()  # inside the loop: the transports opened so far close cleanly
        raise
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        loop.add_signal_handler(sig, stop.set)
    await autopilot.run(stop)


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        config = load_config(
            args.config,
            overrides={
                "sim": args.sim,
                "gcs": args.gcs,
                "log_dir": args.log_dir,
                "actuators": args.actuators,
                "sysid": args.sysid,
            },
        )
        overrides = dict(config.params)
        overrides["SYSID_THISMAV"] = float(config.links.sysid)
        for text in args.param:
            name, value = _parse_param(text)
            overrides[name] = value
        params = Params(overrides=overrides)
    except (ConfigError, ValueError) as exc:
        fail(PROG, str(exc))
    log_dir = Path(config.links.log_dir)
    try:
        log_dir.mkdir(parents=True, exist_ok=True)
        autopilot = Autopilot(config, params, log_dir)
    except OSError as exc:
        fail(PROG, f"cannot write logs to {log_dir}: {exc.strerror}")
    try:
        asyncio.run(_serve(autopilot, config.links.sim, config.links.gcs))
    except LinkError as exc:
        fail(PROG, str(exc))
    except KeyboardInterrupt:
        autopilot.close()
    with contextlib.suppress(OSError):
        summary = autopilot.write_summary()
        print(
            f"{PROG}: stopped; {autopilot.stats.ticks} control ticks, "
            f"{autopilot.stats.overruns} overruns; summary {summary}",
            file=sys.stderr,
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
