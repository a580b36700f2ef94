"""`python -m drivers.can monitor|esc-test`: tools for people wiring a DroneCAN bus.

Exit codes: 0 done, 2 a user's mistake (a bad flag, a bus that cannot be
opened), 130 Ctrl-C; every error is one line.
"""

from __future__ import annotations

import argparse
import asyncio
import dataclasses
import sys
from collections.abc import Sequence
from typing import Any

from drivers.can.bus import BusConfig, CanError
from drivers.can.esc_test import MAX_TEST_S, MAX_TEST_THROTTLE, esc_test
from drivers.can.monitor import monitor
from drivers.can.settings import DroneCanSettings
from drivers.cli import ArgumentParser, fail, positive_float
from drivers.errors import JetpilotError
from drivers.tomlconfig import load

PROG = "python -m drivers.can"


def _bus_flags(p: argparse.ArgumentParser) -> None:
    p.add_argument("--can-interface", metavar="NAME", required=True,
                   help="python-can interface: socketcan, slcan, pcan, gs_usb, udp_multicast, "
                        "virtual, ...")  # fmt: skip
    p.add_argument("--can-channel", metavar="CH", required=True,
                   help="the interface's channel: can0, /dev/ttyACM0, PCAN_USBBUS1, or a "
                        "multicast group with an optional :PORT for udp_multicast")  # fmt: skip
    p.add_argument("--can-bitrate", metavar="BPS", type=int,
                   help="bus bitrate in bit/s (default: the interface's own, e.g. as set with "
                        "ip link for socketcan)")  # fmt: skip


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(prog=PROG, description="Tools for a DroneCAN bus (UAVCAN v0).")
    tools = parser.add_subparsers(dest="tool", required=True, metavar="monitor|esc-test")
    mon = tools.add_parser("monitor", help="list the nodes on the bus and their message rates",
                           description="List the nodes on the bus (id, name, health, mode, "
                                       "uptime) and the rates of what each sends.")  # fmt: skip
    _bus_flags(mon)
    mon.add_argument("--node-id", metavar="N", type=int, default=126,
                     help="the monitor's own node id, to ask nodes their names (default 126)")
    mon.add_argument("--interval", metavar="S", type=positive_float, default=2.0,
                     help="print the table every S seconds (default 2)")
    mon.add_argument("--duration", metavar="S", type=positive_float,
                     help="stop after S seconds (default: until Ctrl-C)")
    mon.add_argument("--json", action="store_true",
                     help="print one JSON object at the end instead of tables (needs --duration)")
    esc = tools.add_parser("esc-test", help="spin the ESCs at a low command for a few seconds",
                           description="Spin the jets' ESCs at a low command for a few seconds, "
                                       "after a warning and a countdown, for a bench test with "
                                       "the jet out of the water.")  # fmt: skip
    _bus_flags(esc)
    esc.add_argument("--throttle", metavar="X", type=positive_float, default=0.1,
                     help=f"command, 0..{MAX_TEST_THROTTLE:g} of full (default 0.1)")
    esc.add_argument("--seconds", metavar="S", type=positive_float, default=3.0,
                     help=f"how long to spin, at most {MAX_TEST_S:g} (default 3)")
    esc.add_argument("--countdown", metavar="N", type=int, default=5,
                     help="seconds of countdown before the motors turn (default 5)")
    esc.add_argument("--node-id", metavar="N", type=int,
                     help="our node id (default: the [dronecan] node_id)")
    esc.add_argument("--config", metavar="FILE.toml",
                     help="ESC slots and rate from this file's [dronecan] table (the autopilot's "
                          "config; default: the built-in defaults)")  # fmt: skip
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    bitrate = args.can_bitrate
    try:
        bus = BusConfig(args.can_interface, args.can_channel, bitrate)
        if args.tool == "monitor":
            if not 1 <= args.node_id <= 127:
                fail(PROG, f"--node-id: must be 1..127, got {args.node_id}")
            if args.json and args.duration is None:
                fail(PROG, "--json: needs --duration")
            return asyncio.run(monitor(bus, args.node_id, args.interval, args.duration,
                                       args.json, sys.stdout))  # fmt: skip
        if args.throttle > MAX_TEST_THROTTLE:
            fail(PROG, f"--throttle: at most {MAX_TEST_THROTTLE:g}, got {args.throttle}")
        if args.seconds > MAX_TEST_S:
            fail(PROG, f"--seconds: at most {MAX_TEST_S:g}, got {args.seconds}")
        if not 0 <= args.countdown <= 60:
            fail(PROG, f"--countdown: must be 0..60, got {args.countdown}")
        settings = (load(DroneCanSettings, args.config, "dronecan") if args.config
                    else DroneCanSettings())  # fmt: skip
        changes: dict[str, Any] = {"interface": bus.interface, "channel": bus.channel}
        if bitrate is not None:
            changes["bitrate"] = bitrate
        if args.node_id is not None:
            changes["node_id"] = args.node_id
        settings = dataclasses.replace(settings, **changes)
        return asyncio.run(esc_test(settings, args.throttle, args.seconds, args.countdown,
                                    sys.stdout))  # fmt: skip
    except (CanError, JetpilotError, ValueError) as exc:
        fail(PROG, str(exc))
    except KeyboardInterrupt:
        print(f"{PROG}: stopped", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
