"""`python -m autopilot.mission upload FILE --to URL` and `download FILE --from URL`.

A ground-station tool: it opens the link the URL names (the same URLs as every
jetpilot command: `udpin:HOST:PORT` where the autopilot sends its telemetry,
`udpout:HOST:PORT`, `tcp:HOST:PORT`, `DEVICE:BAUD`), finds the vehicle by its
heartbeat, and moves the mission with the MAVLink mission protocol. The file is
QGC WPL 110 (`.waypoints`, `.txt`, anything else) or a QGroundControl plan
(`.plan`, read by its content, written by its name).

Exit 0 when done; 2 with one line for a bad file, an unreachable or silent
vehicle, or a mission the vehicle refused (its reason included). A download is
written only once it is complete, atomically: a failed one leaves FILE as it was.
"""

from __future__ import annotations

import argparse
import asyncio
import sys
from collections.abc import Sequence
from pathlib import Path

from autopilot.mission.files import MissionFileError, read_mission, write_mission
from autopilot.mission.transfer import MissionClient, TransferError, with_deadline
from autopilot.mission_items import MissionItem
from drivers.cli import ArgumentParser, fail, positive_float
from drivers.errors import JetpilotError
from drivers.links import LinkError, open_link

PROG = "python -m autopilot.mission"
DEFAULT_URL = "udpin:127.0.0.1:14550"
TRANSFER_BOUND_S = 120.0  # no mission transfer takes longer; a last bound on every wait


def build_parser() -> ArgumentParser:
    parser = ArgumentParser(
        prog=PROG,
        description="Upload a mission file to a vehicle, or download its mission to a file, "
        "over MAVLink: QGC WPL 110 files and QGroundControl .plan files. Item 0 is home.",
    )
    commands = parser.add_subparsers(dest="command", required=True, metavar="upload|download")
    up = commands.add_parser("upload", help="send FILE's mission to the vehicle")
    up.add_argument("file", metavar="FILE", help="QGC WPL 110 or .plan file")
    up.add_argument("--to", metavar="URL", default=DEFAULT_URL,
                    help=f"the vehicle's link (default {DEFAULT_URL}, where the autopilot "
                         "sends by default)")  # fmt: skip
    down = commands.add_parser("download", help="write the vehicle's mission to FILE")
    down.add_argument("file", metavar="FILE",
                      help="where to write it: a .plan by that name, else QGC WPL 110")
    down.add_argument("--from", dest="source", metavar="URL", default=DEFAULT_URL,
                      help=f"the vehicle's link (default {DEFAULT_URL})")
    for sub in (up, down):
        sub.add_argument("--timeout", metavar="S", type=positive_float, default=5.0,
                         help="how long to wait for the vehicle's heartbeat (default 5)")
        sub.add_argument("--sysid", metavar="N", type=int, default=255,
                         help="our system id (default 255, the SYSID_MYGCS default: with "
                              "SYSID_ENFORCE only that id may write a mission)")
        sub.add_argument("--target", metavar="N", type=int,
                         help="the vehicle's system id (default: the first vehicle heard)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    for flag, value in (("--sysid", args.sysid), ("--target", args.target)):
        if value is not None and not 1 <= value <= 255:
            fail(PROG, f"{flag}: must be 1..255, got {value}")
    try:
        if args.command == "upload":
            items = read_mission(args.file)  # the file is checked before any link is opened
            line = asyncio.run(_upload(args, items))
        else:
            if not Path(args.file).resolve().parent.is_dir():
                fail(PROG, f"{args.file}: folder {Path(args.file).parent} does not exist")
            line = asyncio.run(_download(args))
    except (MissionFileError, TransferError, LinkError, JetpilotError) as exc:
        fail(PROG, str(exc))
    except KeyboardInterrupt:
        return 130
    print(line)
    return 0


async def _upload(args: argparse.Namespace, items: list[MissionItem]) -> str:
    client = MissionClient(await open_link(args.to), sysid=args.sysid)
    async with client.link:
        target = await client.find_vehicle(args.timeout, args.target)
        await with_deadline(client.upload(items), TRANSFER_BOUND_S, "upload")
    return (f"{PROG}: uploaded {len(items)} items (home and {len(items) - 1}) from "
            f"{args.file} to vehicle {target[0]}")  # fmt: skip


async def _download(args: argparse.Namespace) -> str:
    client = MissionClient(await open_link(args.source), sysid=args.sysid)
    async with client.link:
        target = await client.find_vehicle(args.timeout, args.target)
        items = await with_deadline(client.download(), TRANSFER_BOUND_S, "download")
    kind = write_mission(args.file, items)
    return (f"{PROG}: downloaded {len(items)} items (home and {len(items) - 1}) from vehicle "
            f"{target[0]} to {args.file} ({kind})")  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
