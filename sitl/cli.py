"""`python -m sitl`: the simulated boat on a UDP link, in lockstep or in (sped-up) real time.

Exit codes: 0 done or stopped by SIGINT/SIGTERM; 1 the peer went silent in
lockstep; 2 bad arguments, an invalid config or scenario, a port that cannot be
bound. User errors print one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import asyncio
import math
import signal
import sys
from collections.abc import Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, NoReturn, TextIO

from drivers.can.settings import DroneCanSettings
from drivers.defaults import default_config
from drivers.links import LinkError, UdpLink, parse_url
from drivers.tomlconfig import ConfigError, from_dict, load, read_toml
from sitl.can_options import ESC_NODE_ID, SERVO_NODE_ID, SimCanOptions
from sitl.config import BatteryConfig, EnvironmentConfig, check_battery, load_boat_config
from sitl.link import LinkOptions, PeerSilent, SimLink
from sitl.world import Fault, Home, World, truth_csv_header, truth_csv_row

DEFAULT_CONNECT = "udpout:127.0.0.1:14560"
REPOSITORY = Path(__file__).resolve().parents[1]
DEFAULT_HOME = Home(lat_deg=37.9838, lon_deg=23.7275, heading_deg=0.0)
MAX_SPIN_US = 100_000.0  # --spin-us: a missed poll holds the event loop this long
UdpMulticastDefault = "239.74.163.2"  # python-can's IPv4 group
FAULT_KINDS = ("gps_outage", "mag_outage", "imu_outage", "gcs_link_loss")


class UsageError(Exception):
    """Bad arguments or files from the user; one line."""


@dataclass(frozen=True)
class Scenario:
    seed: int | None
    duration_s: float | None
    home: Home
    environment: EnvironmentConfig | None
    faults: tuple[Fault, ...]
    boat: Path | None = None  # the boat config the scenario names; None: configs/boat.toml
    battery: dict[str, Any] = field(default_factory=dict)  # [battery] keys given

    def battery_of(self, boat: BatteryConfig) -> BatteryConfig:
        """The boat's pack with the scenario's [battery] keys in place of its own."""
        battery = replace(boat, **self.battery)
        check_battery(battery, "battery")
        return battery


def load_scenario(path: str | Path) -> Scenario:
    """The keys of a scenario file the simulator uses ([[mission]] is the autopilot's)."""
    data = read_toml(path)

    def fail(message: str) -> NoReturn:
        raise ConfigError(f"{path}: {message}")

    seed = data.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        fail(f"seed: must be a non-negative integer, got {seed!r}")
    duration = data.get("duration_s")
    if duration is not None and not _positive_number(duration):
        fail(f"duration_s: must be a positive number, got {duration!r}")
    home = DEFAULT_HOME
    if "home" in data:
        table = data["home"]
        if not isinstance(table, dict):
            fail("home: must be a table")
        unknown = sorted(set(table) - {"lat_deg", "lon_deg", "heading_deg", "alt_m"})
        if unknown:
            fail(f"home.{unknown[0]}: unknown key")
        for key, lo, hi in (
            ("lat_deg", -89.9, 89.9),
            ("lon_deg", -180.0, 180.0),
            ("heading_deg", -360.0, 360.0),
            ("alt_m", -500.0, 9000.0),
        ):
            value = table.get(key)
            if value is None and key in ("lat_deg", "lon_deg"):
                fail(f"home.{key}: missing")
            if value is not None and not (_number(value) and lo <= value <= hi):
                fail(f"home.{key}: must be a number in [{lo}, {hi}], got {value!r}")
        home = Home(**{k: float(v) for k, v in table.items()})
    environment = None
    if "environment" in data:
        try:
            environment = from_dict(EnvironmentConfig, data["environment"], "environment")
        except ConfigError as exc:
            fail(str(exc))
    faults = []
    raw_faults = data.get("faults", [])
    if not isinstance(raw_faults, list):
        fail("faults: must be an array of tables ([[faults]])")
    for i, item in enumerate(raw_faults):
        where = f"faults[{i}]"
        if not isinstance(item, dict):
            fail(f"{where}: must be a table")
        unknown = sorted(set(item) - {"kind", "start_s", "duration_s"})
        if unknown:
            fail(f"{where}.{unknown[0]}: unknown key")
        if item.get("kind") not in FAULT_KINDS:
            fail(f"{where}.kind: must be one of {', '.join(FAULT_KINDS)}, got {item.get('kind')!r}")
        for key in ("start_s", "duration_s"):
            if not (_number(item.get(key)) and item[key] >= 0):
                fail(f"{where}.{key}: must be a number >= 0, got {item.get(key)!r}")
        faults.append(Fault(item["kind"], float(item["start_s"]), float(item["duration_s"])))
    boat = None
    if "boat" in data:
        boat = _boat_path(data["boat"], Path(path))
        if boat is None:
            fail(f"boat: {data['boat']!r} is not a file (relative to the scenario or the "
                 "repository)")  # fmt: skip
    battery: dict[str, Any] = {}
    if "battery" in data:
        try:
            given = from_dict(BatteryConfig, data["battery"], "battery")
        except ConfigError as exc:
            fail(str(exc))
        battery = {key: getattr(given, key) for key in data["battery"]}
    scenario = Scenario(seed, None if duration is None else float(duration), home, environment,
                        tuple(faults), boat, battery)  # fmt: skip
    try:
        scenario.battery_of(BatteryConfig())
    except ConfigError as exc:
        fail(str(exc))
    return scenario


def _boat_path(value: Any, scenario: Path) -> Path | None:
    """A scenario's `boat`: relative to the scenario's folder, else to the repository."""
    if not isinstance(value, str) or not value:
        return None
    for base in (scenario.parent, REPOSITORY):
        candidate = base / value
        if candidate.is_file():
            return candidate
    # "configs/boats/heavy.toml" in an installed copy: the package's copy of configs/.
    parts = Path(value).parts
    return default_config("/".join(parts[1:])) if parts[:1] == ("configs",) else None


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _positive_number(value: Any) -> bool:
    return _number(value) and value > 0


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        raise UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(
        prog="python -m sitl",
        description="Simulated twin-waterjet boat, talking HIL MAVLink over UDP to the autopilot.",
    )
    p.add_argument("--config", metavar="FILE",
                   help="boat TOML (default: the scenario's `boat`, else configs/boat.toml)")
    p.add_argument("--connect", metavar="URL", default=DEFAULT_CONNECT,
                   help=f"udpout:HOST:PORT sends to a listening autopilot, udpin:HOST:PORT "
                        f"listens for it (default {DEFAULT_CONNECT})")  # fmt: skip
    pace = p.add_mutually_exclusive_group()
    pace.add_argument("--speedup", metavar="X", type=float,
                      help="real time times X on a drift-free schedule, with the latest "
                           "command heard (default: real time, X = 1)")  # fmt: skip
    pace.add_argument(
        "--lockstep",
        action="store_true",
        help="wait for the answer to each frame before stepping on",
    )
    p.add_argument(
        "--seed",
        metavar="N",
        type=int,
        help="seed of the simulator's random numbers (default: scenario's, else 0)",
    )
    p.add_argument("--duration", metavar="S", type=float,
                   help="stop after S simulated seconds (default: scenario's, else run until "
                        "stopped)")  # fmt: skip
    p.add_argument(
        "--truth", metavar="FILE.csv", help="write the true state at every physics step to this CSV"
    )
    p.add_argument("--scenario", metavar="FILE.toml",
                   help="take seed, duration_s, boat, [home], [environment], [battery] and "
                        "[[faults]] from a scenario file (flags given here win)")  # fmt: skip
    p.add_argument(
        "--retry-ms",
        metavar="MS",
        type=float,
        default=75.0,
        help="lockstep: resend a frame unanswered for this long (default 75)",
    )
    p.add_argument(
        "--spin-us",
        metavar="US",
        type=float,
        default=2000.0,
        help="lockstep: poll this long for each answer before sleeping, which saves a "
        "process wake-up per frame; 0 never polls, at most 100000 (default 2000)",
    )
    p.add_argument("--peer-timeout", metavar="S", type=float, default=5.0,
                   help="lockstep: give up, exit 1, when the peer is silent this long "
                        "(default 5)")  # fmt: skip
    p.add_argument("--pause-at", metavar="S", type=float, action="append", default=[],
                   help="lockstep: hold still at S simulated seconds until SIGUSR1, so a "
                        "ground station can act at an exact time (the scenario runner does); "
                        "repeatable")  # fmt: skip
    p.add_argument("--startup-timeout", metavar="S", type=float, default=60.0,
                   help="lockstep: how long to resend the first frame waiting for a peer "
                        "(default 60)")  # fmt: skip
    p.add_argument(
        "--sysid",
        metavar="N",
        type=int,
        default=1,
        help="MAVLink system id of the simulator's packets (default 1)",
    )
    add_can_arguments(p)
    _add_as_fc_flags(p)
    return p


def add_can_arguments(p: argparse.ArgumentParser) -> None:
    """The jets on a CAN bus (sitl/can_nodes.py): `--actuators dronecan` and its bus."""
    can = p.add_argument_group("CAN bus (--actuators dronecan)")
    can.add_argument("--actuators", choices=("hil", "dronecan"), default="hil",
                     help="where the jets' commands come from: the answers' "
                          "HIL_ACTUATOR_CONTROLS (hil, default) or DroneCAN RawCommand and "
                          "ArrayCommand on a CAN bus, to a simulated ESC node and servo node "
                          "(dronecan); in lockstep the answers still pace the world")  # fmt: skip
    can.add_argument("--can-interface", metavar="NAME", default="udp_multicast",
                     help="python-can interface: socketcan, slcan, pcan, gs_usb, "
                          "udp_multicast, virtual, ... (default udp_multicast)")  # fmt: skip
    can.add_argument("--can-channel", metavar="CH", default=UdpMulticastDefault,
                     help="the interface's channel: can0, /dev/ttyACM0, a multicast group "
                          "with an optional :PORT for udp_multicast "
                          f"(default {UdpMulticastDefault})")  # fmt: skip
    can.add_argument("--can-bitrate", metavar="BPS", type=int, default=None,
                     help="bus bitrate in bit/s (default: the interface's own)")
    can.add_argument("--can-esc-node-id", metavar="N", type=int, default=ESC_NODE_ID,
                     help=f"node id of the simulated ESC (default {ESC_NODE_ID})")
    can.add_argument("--can-servo-node-id", metavar="N", type=int, default=SERVO_NODE_ID,
                     help=f"node id of the simulated servos (default {SERVO_NODE_ID})")
    can.add_argument("--can-config", metavar="FILE.toml",
                     help="ESC slots, actuator ids and servo units from this file's "
                          "[dronecan] table (the autopilot's config; default: the defaults "
                          "of both)")  # fmt: skip


def can_options(args: argparse.Namespace) -> SimCanOptions | None:
    """The CAN nodes' options from the flags, or None for `--actuators hil`."""
    if args.actuators != "dronecan":
        return None
    for flag, value in (("--can-esc-node-id", args.can_esc_node_id),
                        ("--can-servo-node-id", args.can_servo_node_id)):  # fmt: skip
        if not 1 <= value <= 127:
            raise UsageError(f"{flag}: must be 1..127, got {value}")
    if args.can_esc_node_id == args.can_servo_node_id:
        raise UsageError("--can-esc-node-id and --can-servo-node-id: must differ")
    from drivers.can.bus import BusConfig  # python-can: only with the jets on a bus

    settings = (load(DroneCanSettings, args.can_config, "dronecan") if args.can_config
                else DroneCanSettings())  # fmt: skip
    return SimCanOptions(
        bus=BusConfig(args.can_interface, args.can_channel, args.can_bitrate),
        settings=settings,
        esc_node_id=args.can_esc_node_id,
        servo_node_id=args.can_servo_node_id,
    )


def _add_as_fc_flags(p: argparse.ArgumentParser) -> None:
    """`--as-fc`: the simulator plays an ArduPilot Rover flight controller (sitl/fc.py)."""
    fc = p.add_argument_group("as a flight controller (real time only)")
    fc.add_argument("--as-fc", action="store_true",
                    help="behave as an ArduPilot Rover flight controller on --connect (pty:PATH "
                         "makes a pseudo-terminal and links PATH to it; or tcpin:/udpout:/udpin:) "
                         "instead of speaking HIL")  # fmt: skip
    fc.add_argument("--fc-param", metavar="NAME=VALUE", action="append", default=[],
                    help="--as-fc: set one of the flight controller's parameters at boot, e.g. "
                         "--fc-param SYSID_MYGCS=250 (repeatable)")  # fmt: skip


def main(argv: Sequence[str] | None = None, out: TextIO | None = None) -> int:
    out = out if out is not None else sys.stdout
    try:
        args = build_parser().parse_args(argv)
        return asyncio.run(_run(args, out))
    except (UsageError, ConfigError, LinkError) as exc:
        print(f"sitl: error: {exc}", file=sys.stderr)
        return 2
    except PeerSilent as exc:
        print(str(exc), file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        # A SIGINT the loop's handler did not take: before it was installed, or after the
        # run, while the loop closed. Either way the user asked to stop: no traceback.
        return 0


async def _run(args: argparse.Namespace, out: TextIO) -> int:
    for name, value, lo in (("--speedup", args.speedup, 0.0), ("--duration", args.duration, 0.0),
                            ("--retry-ms", args.retry_ms, 0.0),
                            ("--peer-timeout", args.peer_timeout, 0.0),
                            ("--startup-timeout", args.startup_timeout, 0.0),
                            *(("--pause-at", t, 0.0) for t in args.pause_at)):  # fmt: skip
        if value is not None and not (math.isfinite(value) and value > lo):
            raise UsageError(f"{name}: must be a positive number, got {value}")
    # A poll holds the event loop (signals, resends) for its whole budget when it misses.
    if not (math.isfinite(args.spin_us) and 0.0 <= args.spin_us <= MAX_SPIN_US):
        raise UsageError(f"--spin-us: must be 0..{MAX_SPIN_US:g}, got {args.spin_us}")
    if args.pause_at and not args.lockstep:
        raise UsageError("--pause-at: needs --lockstep")
    if args.seed is not None and args.seed < 0:
        raise UsageError(f"--seed: must be >= 0, got {args.seed}")
    if not 0 < args.sysid < 256:
        raise UsageError(f"--sysid: must be 1..255, got {args.sysid}")
    if args.as_fc:
        if args.lockstep or (args.speedup is not None and args.speedup != 1.0) or args.pause_at:
            raise UsageError("--as-fc: a flight controller runs in real time only "
                             "(no --lockstep, --speedup or --pause-at)")  # fmt: skip
        if args.actuators != "hil":
            raise UsageError("--as-fc: the jets are on the flight controller's outputs, "
                             "not --actuators dronecan")  # fmt: skip
    elif args.fc_param:
        raise UsageError("--fc-param: needs --as-fc")
    # HIL frames are datagrams; a flight controller's link may be any link.
    url = parse_url(args.connect) if args.as_fc else parse_url(
        args.connect, supported=("udpin", "udpout"))
    scenario = load_scenario(args.scenario) if args.scenario else None
    config = load_boat_config(args.config or (scenario.boat if scenario else None))
    bus_options = can_options(args)
    seed = args.seed if args.seed is not None else (scenario.seed if scenario and scenario.seed
                                                    is not None else 0)  # fmt: skip
    duration = args.duration if args.duration is not None else (scenario and scenario.duration_s)
    world = World(
        config,
        scenario.home if scenario else DEFAULT_HOME,
        seed,
        environment=scenario.environment if scenario else None,
        faults=scenario.faults if scenario else (),
        battery=scenario.battery_of(config.battery) if scenario else None,
    )
    options = LinkOptions(
        frame_usec=config.frame_period_usec,
        lockstep=args.lockstep,
        speedup=args.speedup if args.speedup is not None else 1.0,
        duration_s=duration or None,
        retry_s=args.retry_ms * 1e-3,
        peer_timeout_s=args.peer_timeout,
        startup_timeout_s=args.startup_timeout,
        sysid=args.sysid,
        pause_at_s=tuple(args.pause_at),
        spin_s=args.spin_us * 1e-6,
    )
    with ExitStack() as files:
        truth = None
        if args.truth:
            try:
                truth_file = files.enter_context(Path(args.truth).open("w", encoding="utf-8"))
            except OSError as exc:
                raise UsageError(f"--truth {args.truth}: {exc.strerror}") from None
            truth = files.enter_context(TruthCsv(truth_file))

        if args.as_fc:
            return await _run_as_fc(args, world, duration or None, truth, out)
        actuators = None
        if bus_options is not None:
            from sitl.can_nodes import SimCanActuators  # dronecan: only with the jets on a bus

            actuators = SimCanActuators.open(bus_options)
        if actuators is not None:
            files.callback(actuators.close)
            await actuators.start()
        async with await UdpLink.open(url) as endpoint:
            link = SimLink(
                world,
                endpoint,
                options,
                on_step=truth.record if truth else None,
                after_send=truth.write_pending if truth else None,
                actuators=actuators,
            )
            loop = asyncio.get_running_loop()
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.add_signal_handler(sig, link.stop)
            loop.add_signal_handler(signal.SIGUSR1, link.resume)
            try:
                await link.run()
            finally:
                for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGUSR1):
                    loop.remove_signal_handler(sig)
                print(link.stats.summary(), file=out, flush=True)
    return 0


async def _run_as_fc(
    args: argparse.Namespace, world: World, duration: float | None, truth: TruthCsv | None,
    out: TextIO,
) -> int:
    from drivers.links import open_link
    from sitl.fc import FlightController

    params: dict[str, float] = {}
    for text in args.fc_param:
        name, sep, value = text.partition("=")
        try:
            params[name.strip().upper()] = float(value)
        except ValueError:
            raise UsageError(f"--fc-param {text!r}: expected NAME=VALUE (a number)") from None
        if not sep or not math.isfinite(params[name.strip().upper()]):
            raise UsageError(f"--fc-param {text!r}: expected NAME=VALUE (a finite number)")
    async with await open_link(args.connect) as link:
        fc = FlightController(
            world, link, sysid=args.sysid, params=params, duration_s=duration,
            on_step=truth.record if truth else None,
            after_step=truth.write_pending if truth else None,
        )  # fmt: skip
        unknown = sorted(set(params) - set(fc.params))
        if unknown:
            raise UsageError(f"--fc-param {unknown[0]}: no such flight-controller parameter")
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, fc.stop)
        print(f"sitl --as-fc: a flight controller on {link.url}", file=sys.stderr, flush=True)
        try:
            await fc.run()
        finally:
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.remove_signal_handler(sig)
            print(fc.stats.summary(), file=out, flush=True)
    return 0


class TruthCsv:
    """`--truth`: the true state of every physics step, one CSV row each.

    Formatting the rows costs more than the physics of the frame, so the steps are
    kept as they come and written once the frame has gone to the peer, while it
    computes its answer. Closing writes what is still kept.
    """

    def __init__(self, file: TextIO) -> None:
        self._file = file
        self._pending: list[Any] = []
        file.write(truth_csv_header() + "\n")

    def record(self, state: Any) -> None:
        self._pending.append(state)

    def write_pending(self) -> None:
        if self._pending:
            self._file.write("".join([truth_csv_row(s) + "\n" for s in self._pending]))
            self._pending.clear()

    def __enter__(self) -> TruthCsv:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.write_pending()
