"""`python -m autopilot`: the autopilot process (see CONTRACT.md for the flags)."""

from __future__ import annotations

import asyncio
import dataclasses
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from autopilot.app import Autopilot
from autopilot.config import ACTUATOR_BACKENDS, AutopilotConfig, load_config
from autopilot.estimation import EstimatorConfig
from autopilot.params import (
    COMPASS_OFS_NAMES,
    PARAMETERS,
    Params,
    compass_offset_gauss,
    compass_ofs_params,
)
from autopilot.signing import BoatSigning, read_key_file
from autopilot.state import BoatState, ParamLayers, ParamStore, StateDir
from drivers.cli import ArgumentParser, fail
from drivers.errors import JetpilotError
from drivers.links import LinkError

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
    parser.add_argument(
        "--log-dir", metavar="DIR", help="where the .tlog and its summary go (default logs/)"
    )
    parser.add_argument(
        "--state-dir",
        metavar="DIR",
        help="what the boat keeps between runs: the parameters a ground station set, the "
        "mission, the signing key (default state/, beside logs/)",
    )
    parser.add_argument(
        "--signing-key",
        metavar="FILE",
        help="MAVLink 2 signing key: a file of 64 hex digits (the SHA-256 of the passphrase "
        "MAVProxy's `signing setup` takes); links in [links] signed then require it",
    )
    parser.add_argument(
        "--sensors",
        metavar="SPEC",
        help="sensor sources, comma-separated: hil (the simulator's HIL frames, the default), "
        "fc (a flight controller at --fc), nmea:DEVICE:BAUD or nmea:URL (an NMEA GPS)",
    )
    parser.add_argument(
        "--fc", metavar="URL", help="the flight controller's link, e.g. /dev/ttyACM0:115200"
    )
    parser.add_argument(
        "--actuators",
        metavar="|".join(ACTUATOR_BACKENDS),
        help="where the commands go: hil (HIL_ACTUATOR_CONTROLS to the simulator, the "
        "default), servo (a flight controller's PWM outputs), dronecan (ESCs and servos on CAN)",
    )
    can = parser.add_argument_group("CAN bus (--actuators dronecan; defaults from [dronecan])")
    can.add_argument(
        "--can-interface",
        metavar="NAME",
        help="python-can interface: socketcan, slcan, pcan, gs_usb, udp_multicast, virtual, ...",
    )
    can.add_argument(
        "--can-channel",
        metavar="CH",
        help="the interface's channel: can0, /dev/ttyACM0, PCAN_USBBUS1, or a multicast "
        "group with an optional :PORT for udp_multicast",
    )
    can.add_argument("--can-bitrate", metavar="BPS", type=int, help="bus bitrate in bit/s")
    can.add_argument("--can-node-id", metavar="N", type=int, help="our DroneCAN node id (1..127)")
    parser.add_argument(
        "--lockstep",
        action="store_true",
        default=None,
        help="the simulator steps only when answered (the scenario runner's mode): it may hold "
        "still on purpose, so the vehicle waits sim_timeout_s before running on without it, "
        "and control overruns are counted but do not trip the failsafe",
    )
    parser.add_argument(
        "--sysid", type=int, metavar="N", help="MAVLink system id, SYSID_THISMAV (1..255)"
    )
    parser.add_argument(
        "--param",
        metavar="NAME=VALUE",
        action="append",
        default=[],
        help="set a parameter at start, e.g. --param WP_SPEED=2 (repeatable); precedence: "
        "--param > JETPILOT_PARAM_NAME > stored > the config's [params] > defaults",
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


async def _serve(autopilot: Autopilot) -> None:
    try:
        await autopilot.open()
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
                "state_dir": args.state_dir,
                "signing_key": args.signing_key,
                "sensors": args.sensors,
                "fc": args.fc,
                "actuators": args.actuators,
                "sysid": args.sysid,
                "lockstep": args.lockstep,
                "can_interface": args.can_interface,
                "can_channel": args.can_channel,
                "can_bitrate": args.can_bitrate,
                "can_node_id": args.can_node_id,
            },
        )
        command_line: dict[str, float] = {}
        if args.sysid is not None:
            command_line["SYSID_THISMAV"] = float(args.sysid)
        for text in args.param:
            name, value = _parse_param(text)
            command_line[name] = value
        key = read_key_file(config.links.signing_key) if config.links.signing_key else None
        signed, trusted = _link_indices(config, "signed"), _link_indices(config, "trusted")
    except (JetpilotError, ValueError) as exc:
        fail(PROG, str(exc))
    state_dir = StateDir(config.links.state_dir)
    try:
        layers = ParamLayers(
            config.params, state_dir.load_params(PARAMETERS), config.env_params, command_line
        )
        params = Params(overrides=layers.startup_values())
    except ValueError as exc:
        state_dir.close()
        fail(PROG, str(exc))
    mission = state_dir.load_mission()
    for note in state_dir.take_notes():
        print(f"{PROG}: {note}", file=sys.stderr, flush=True)
    config = dataclasses.replace(config, estimator=_estimator_for(config, params))
    state = BoatState(state_dir, ParamStore(state_dir, params, layers))
    signing = BoatSigning(
        state_dir, command_line_key=key, required=signed, trusted=trusted, unix_now=time.time
    )
    log_dir = Path(config.links.log_dir)
    try:
        log_dir.mkdir(parents=True, exist_ok=True)
        autopilot = Autopilot(config, params, log_dir, state=state, signing=signing)
    except OSError as exc:
        state.close()
        fail(PROG, f"cannot write logs to {log_dir}: {exc.strerror}")
    if mission:
        autopilot.gcs.restore_mission(mission)
        print(f"{PROG}: mission of {len(mission) - 1} item(s) restored from "
              f"{state_dir.path}", file=sys.stderr, flush=True)  # fmt: skip
    try:
        asyncio.run(_serve(autopilot))
        autopilot.status.exit_reason = "stopped by a signal"
    except LinkError as exc:
        autopilot.close()
        fail(PROG, str(exc))
    except KeyboardInterrupt:
        autopilot.status.exit_reason = "stopped by Ctrl-C"
        autopilot.close()
    except BaseException as exc:
        # A bug: the outputs are already safe (close ran on the way out); keep what the run
        # did and why it ended, then let the traceback through.
        cause = _root_cause(exc)
        autopilot.status.exit_reason = f"crashed: {type(cause).__name__}: {cause}"
        autopilot.close()
        _write_summary(autopilot)
        raise
    _write_summary(autopilot)
    return 0


def _link_indices(config: AutopilotConfig, key: str) -> list[int]:
    """`[links] signed` / `trusted` as indices of the ground-station links ("*": all)."""
    urls = list(config.links.gcs)
    wanted = getattr(config.links, key)
    if "*" in wanted:
        return list(range(len(urls)))
    indices = []
    for url in wanted:
        if url not in urls:
            raise JetpilotError(
                f"[links] {key}: {url!r} is not one of the ground-station links ({', '.join(urls)})"
            )
        indices.append(urls.index(url))
    return indices


def _estimator_for(config: AutopilotConfig, params: Params) -> EstimatorConfig:
    """The estimator's config with the hard iron COMPASS_OFS_* hold at start (the config's
    own numbers when they agree, so a run from the config is bit for bit what it was)."""
    estimator = config.estimator
    at_start = {name: params[name] for name in COMPASS_OFS_NAMES}
    if at_start == compass_ofs_params(estimator.mag_offset_gauss):
        return estimator
    return dataclasses.replace(estimator, mag_offset_gauss=compass_offset_gauss(at_start))


def _root_cause(exc: BaseException) -> BaseException:
    """The exception itself, out of the TaskGroup's group around it."""
    while isinstance(exc, BaseExceptionGroup) and len(exc.exceptions) == 1:
        exc = exc.exceptions[0]
    return exc


def _write_summary(autopilot: Autopilot) -> None:
    try:
        summary = autopilot.write_summary()
    except OSError as exc:
        print(f"{PROG}: cannot write the summary: {exc.strerror}", file=sys.stderr)
        return
    stats = autopilot.runner.stats
    print(
        f"{PROG}: {autopilot.status.exit_reason}; {stats.ticks} control ticks, "
        f"{stats.overruns} overruns; summary {summary}",
        file=sys.stderr,
    )


if __name__ == "__main__":
    sys.exit(main())
