"""The autopilot's configuration: TOML file, environment and command line.

Precedence, highest first: command line > environment (`JETPILOT_*`) > the
file (`configs/autopilot.toml` unless `--config` names another) > defaults.
The file holds the links, the estimator's tunables and overrides of the
parameter table's defaults (`[params]`), each checked once at start: a bad
value is a one-line `ConfigError` naming the key.

Parameters have one more layer, between the environment and the file: the
values a ground station stored in the state folder (`autopilot/state.py`). So
for a parameter: command line (`--param`, `--sysid`) > environment
(`JETPILOT_PARAM_<NAME>`, `JETPILOT_SYSID`) > stored > the file (`[params]`,
`[links] sysid`) > the table's defaults. `load_config` returns the file's and
the environment's layers apart (`params`, `env_params`) for that reason.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from autopilot.estimation.config import EstimatorConfig
from autopilot.params import COMPASS_OFS_NAMES, PARAMETERS, ParamSpec, compass_ofs_params
from drivers.can.settings import DroneCanSettings
from drivers.defaults import REPOSITORY_CONFIGS, builtin_defaults_warning, default_config
from drivers.fc import FcSettings, ServoSettings
from drivers.nmea import NmeaSettings
from drivers.tomlconfig import ConfigError, bounded, from_dict, read_toml

DEFAULT_CONFIG_NAME = "autopilot.toml"
# Every backend the command line and the config know, and those this build can fly.
SENSOR_BACKENDS = ("hil", "fc", "nmea")
ACTUATOR_BACKENDS = ("hil", "servo", "dronecan")
AVAILABLE_SENSORS: tuple[str, ...] = ("hil", "fc", "nmea")
AVAILABLE_ACTUATORS: tuple[str, ...] = ("hil", "servo", "dronecan")
ROUTE_SOURCES = (*SENSOR_BACKENDS, "dronecan")  # dronecan: the ESCs' status (rpm, esc)
MEASUREMENT_NAMES = ("imu", "mag", "gps", "rpm", "heading", "pressure", "battery", "esc")


@dataclass(frozen=True, slots=True)
class SensorSpec:
    """One sensor source: `hil` (the simulator), `fc` (a flight controller at --fc URL),
    `nmea:URL` (an NMEA GPS: DEVICE:BAUD, tcp:HOST:PORT or a file)."""

    kind: str
    url: str = ""

    def __str__(self) -> str:
        return f"{self.kind}:{self.url}" if self.url else self.kind


def parse_sensors(text: str, where: str = "--sensors") -> tuple[SensorSpec, ...]:
    """`hil`, `fc`, `nmea:/dev/ttyUSB1:4800`, `fc,nmea:tcp:10.0.0.5:10110`; one line if bad."""
    specs: list[SensorSpec] = []
    for item in (part.strip() for part in text.split(",")):
        kind, _, url = item.partition(":")
        if kind not in SENSOR_BACKENDS:
            raise ConfigError(
                f"{where}: {item!r}: a sensor source is one of {', '.join(SENSOR_BACKENDS)}"
            )
        if kind == "nmea" and not url:
            raise ConfigError(f"{where}: {item!r}: an NMEA source is nmea:DEVICE:BAUD or nmea:URL")
        if kind != "nmea" and url:
            raise ConfigError(f"{where}: {item!r}: {kind} takes no address here")
        if kind not in AVAILABLE_SENSORS:
            raise ConfigError(f"{where}: {kind!r} is not available in this build yet")
        if any(spec.kind == kind for spec in specs) and kind != "nmea":
            raise ConfigError(f"{where}: {kind!r} named twice")
        specs.append(SensorSpec(kind, url))
    if not specs:
        raise ConfigError(f"{where}: at least one sensor source is needed")
    return tuple(specs)


@dataclass(frozen=True, slots=True)
class LinkConfig:
    sim: str = "udpin:127.0.0.1:14560"
    gcs: tuple[str, ...] = ("udpout:127.0.0.1:14550",)
    log_dir: str = "logs"
    sensors: str = "hil"
    actuators: str = "hil"
    fc: str = ""
    sysid: int = bounded(1, lo=1, hi=255)
    lockstep: bool = False
    # Hardware: run a control tick due within half a period right after an IMU sample,
    # so each command leaves as soon after its data as it can (False: the plain grid).
    tick_with_imu: bool = True
    sim_timeout_s: float = bounded(
        5.0,
        lo=0.1,
        hi=60.0,
        unit="s",
        doc="lockstep only: how long the simulator may hold still before the vehicle runs on",
    )
    gcs_bytes_per_s: float = bounded(
        0.0,
        lo=0.0,
        hi=1e9,
        unit="B/s",
        doc="telemetry budget of every ground-station link (0: a serial link's from its baud, "
        "others unlimited)",
    )
    sim_spin_us: float = bounded(
        1000.0,
        lo=0.0,
        hi=100_000.0,
        unit="us",
        doc="how long to poll for the simulator's next frame before sleeping (0: never)",
    )
    # The state folder: parameters the ground station set, the mission, the signing key.
    state_dir: str = "state"
    # MAVLink signing (autopilot/signing.py). `signing_key`: a file holding the 32-byte key
    # as 64 hex digits. `signed`: the ground-station links (their URLs, or "*" for all)
    # that, once a key exists, take only signed packets. `trusted`: the links on which
    # SETUP_SIGNING (a new key) is accepted.
    signing_key: str = ""
    signed: tuple[str, ...] = ()
    trusted: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class AutopilotConfig:
    links: LinkConfig = field(default_factory=LinkConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    params: Mapping[str, float] = field(default_factory=dict)
    # measurement -> the one source kind that feeds it (e.g. gps = "nmea"); others: any.
    routes: Mapping[str, str] = field(default_factory=dict)
    dronecan: DroneCanSettings = field(default_factory=DroneCanSettings)  # [dronecan]
    fc: FcSettings = field(default_factory=FcSettings)  # [fc]: the flight controller's link
    servo: ServoSettings = field(default_factory=ServoSettings)  # [servo]: its PWM outputs
    nmea: NmeaSettings = field(default_factory=NmeaSettings)  # [nmea]: an NMEA receiver
    source: str = "defaults"
    # The environment's parameter layer (JETPILOT_PARAM_<NAME>, JETPILOT_SYSID); `params`
    # is the file's ([params] and [links] sysid).
    env_params: Mapping[str, float] = field(default_factory=dict)

    @property
    def sensors(self) -> tuple[SensorSpec, ...]:
        return parse_sensors(self.links.sensors)


_ENVIRONMENT = {
    "JETPILOT_SIM": "sim",
    "JETPILOT_GCS": "gcs",
    "JETPILOT_LOG_DIR": "log_dir",
    "JETPILOT_SENSORS": "sensors",
    "JETPILOT_ACTUATORS": "actuators",
    "JETPILOT_FC": "fc",
    "JETPILOT_SYSID": "sysid",
    "JETPILOT_STATE_DIR": "state_dir",
    "JETPILOT_SIGNING_KEY": "signing_key",
}
PARAM_VARIABLE_PREFIX = "JETPILOT_PARAM_"


def _check_params(table: Any, where: str, specs: tuple[ParamSpec, ...]) -> dict[str, float]:
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: must be a table of NAME = value")
    by_name = {spec.name: spec for spec in specs}
    values: dict[str, float] = {}
    for name, value in table.items():
        key = f"{where}.{name}"
        spec = by_name.get(name)
        if spec is None:
            raise ConfigError(f"{key}: no such parameter")
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{key}: must be a number, got {value!r}")
        reason = spec.check(float(value))
        if reason is not None:
            raise ConfigError(f"{key}: {reason.split(': ', 1)[1]}")
        values[name] = float(value)
    return values


def load_config(
    path: str | Path | None = None,
    *,
    environ: Mapping[str, str] | None = None,
    overrides: Mapping[str, Any] | None = None,
) -> AutopilotConfig:
    """The file (or the packaged default), then the environment, then `overrides` (flags).

    A bad value is reported against where it came from: the file's path and key, the
    environment variable, or the flag.
    """
    data: dict[str, Any] = {}
    if path is not None:
        file_path = Path(path)
        data = read_toml(file_path)
    else:
        # The repository's configs/, else the installed package's copy (drivers/defaults.py).
        found = default_config(DEFAULT_CONFIG_NAME)
        file_path = found if found is not None else REPOSITORY_CONFIGS / DEFAULT_CONFIG_NAME
        if found is None:
            builtin_defaults_warning(DEFAULT_CONFIG_NAME, "python -m autopilot")
        else:
            data = read_toml(file_path)
    where = str(file_path)
    unknown = sorted(set(data) - set(_SECTIONS))
    if unknown:
        raise ConfigError(f"{where}: {unknown[0]}: unknown section")
    for section in _SECTIONS:
        if not isinstance(data.get(section, {}), dict):
            raise ConfigError(f"{where}: {section}: must be a table")
    try:
        links_table = dict(data.get("links", {}))
        from_dict(LinkConfig, links_table, "links")  # the file's own values first
        estimator = from_dict(EstimatorConfig, data.get("estimator", {}), "estimator")
        params = _check_params(data.get("params", {}), "params", PARAMETERS)
        _seed_compass_offsets(params, estimator.mag_offset_gauss)
        routes = _check_routes(data.get("routes", {}), "routes")
        can_table = dict(data.get("dronecan", {}))
        _dronecan(can_table, "dronecan.")
        fc = from_dict(FcSettings, data.get("fc", {}), "fc")
        servo = from_dict(ServoSettings, data.get("servo", {}), "servo")
        nmea = from_dict(NmeaSettings, data.get("nmea", {}), "nmea")
        _check_backends(from_dict(LinkConfig, links_table, "links"), "links.")
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    if "sysid" in links_table:
        # [links] sysid is SYSID_THISMAV's value from the file (SYSID_THISMAV in [params]
        # would say the same twice; the [links] key wins, as it did before there were layers).
        params["SYSID_THISMAV"] = float(links_table["sysid"])
    env = environ if environ is not None else os.environ
    env_params = _environment_params(env)
    for variable, key in _ENVIRONMENT.items():
        value = env.get(variable)
        if value is None:
            continue
        links_table[key] = _environment_value(variable, key, value)
        _revalidate(links_table, variable)
        if key == "sysid":
            env_params["SYSID_THISMAV"] = float(links_table[key])
    for key, value in (overrides or {}).items():
        if value is None:
            continue
        if key in _CAN_FLAGS:
            can_table[_CAN_FLAGS[key]] = value
            _dronecan(can_table, "", "--" + key.replace("_", "-"))
            continue
        links_table[key] = list(value) if isinstance(value, tuple | list) else value
        _revalidate(links_table, "--" + key.replace("_", "-"))
    links = from_dict(LinkConfig, links_table, "links")
    if not links.gcs:
        raise ConfigError(f"{where}: links.gcs: at least one ground-station link is needed")
    kinds = {spec.kind for spec in parse_sensors(links.sensors)}
    if ("fc" in kinds or links.actuators == "servo") and not links.fc:
        raise ConfigError("--fc: the flight controller's link is needed for --sensors fc and "
                          "--actuators servo, e.g. --fc /dev/ttyACM0:115200")  # fmt: skip
    if not routes and {"fc", "nmea"} <= kinds:
        # A receiver added beside the flight controller is there for its fixes and heading.
        routes = {"imu": "fc", "mag": "fc", "gps": "nmea", "heading": "nmea"}
    return AutopilotConfig(
        links=links,
        estimator=estimator,
        params=params,
        routes=routes,
        dronecan=_dronecan(can_table, "dronecan."),
        fc=fc,
        servo=servo,
        nmea=nmea,
        source=where,
        env_params=env_params,
    )


_SECTIONS = ("links", "estimator", "params", "routes", "dronecan", "fc", "servo", "nmea")
# --can-* flags -> keys of the [dronecan] table
_CAN_FLAGS = {
    "can_interface": "interface",
    "can_channel": "channel",
    "can_bitrate": "bitrate",
    "can_node_id": "node_id",
}


def _dronecan(table: dict[str, Any], prefix: str, origin: str | None = None) -> DroneCanSettings:
    """The [dronecan] table as settings; an error names the key, or the flag `origin`."""
    try:
        return from_dict(DroneCanSettings, table, prefix.rstrip("."))
    except ConfigError as exc:
        reason = str(exc)
        if origin is not None:
            raise ConfigError(f"{origin}: {reason.split(': ', 1)[-1]}") from None
        if prefix and not reason.startswith(prefix):
            reason = prefix + reason
        raise ConfigError(reason) from None


def _seed_compass_offsets(params: dict[str, float], offset_gauss: tuple[float, ...]) -> None:
    """The config's hard iron (`[estimator] mag_offset_gauss`) is what COMPASS_OFS_* say at
    this layer, so a ground station shows the calibration the boat flies with. Both given
    and different is an error: which one holds would be a guess."""
    seeded = compass_ofs_params(offset_gauss)
    given = {name: params[name] for name in COMPASS_OFS_NAMES if name in params}
    if not given:
        if any(offset_gauss):
            params.update(seeded)
        return
    if any(offset_gauss) and any(abs(given.get(n, 0.0) - v) > 1e-9 for n, v in seeded.items()):
        raise ConfigError(
            "params.COMPASS_OFS_*: disagrees with estimator.mag_offset_gauss "
            f"({offset_gauss} gauss is COMPASS_OFS {tuple(seeded.values())} mGauss); give one"
        )


def _environment_params(env: Mapping[str, str]) -> dict[str, float]:
    """JETPILOT_PARAM_<NAME>=VALUE for every parameter; a bad one names its variable."""
    by_name = {spec.name: spec for spec in PARAMETERS}
    values: dict[str, float] = {}
    for variable in sorted(env):
        if not variable.startswith(PARAM_VARIABLE_PREFIX):
            continue
        name = variable[len(PARAM_VARIABLE_PREFIX) :]
        spec = by_name.get(name)
        if spec is None:
            raise ConfigError(f"{variable}: {name!r} is not a parameter")
        try:
            value = float(env[variable])
        except ValueError:
            raise ConfigError(f"{variable}: must be a number, got {env[variable]!r}") from None
        reason = spec.check(value)
        if reason is not None:
            raise ConfigError(f"{variable}: {reason.split(': ', 1)[1]}")
        values[name] = value
    return values


def _environment_value(variable: str, key: str, value: str) -> Any:
    if key == "gcs":
        return [v for v in value.split(",") if v]
    if key == "sysid":
        try:
            return int(value)
        except ValueError:
            raise ConfigError(f"{variable}: must be an integer, got {value!r}") from None
    return value


def _revalidate(links_table: dict[str, Any], origin: str) -> None:
    """Check the links after one more value from `origin` (a variable or a flag), naming it."""
    try:
        _check_backends(from_dict(LinkConfig, links_table, "links"), "")
    except ConfigError as exc:
        reason = str(exc).split(": ", 1)[-1]
        raise ConfigError(f"{origin}: {reason}") from None


def _check_backends(links: LinkConfig, prefix: str) -> None:
    if links.actuators not in ACTUATOR_BACKENDS:
        raise ConfigError(
            f"{prefix}actuators: must be one of {', '.join(ACTUATOR_BACKENDS)}, "
            f"got {links.actuators!r}"
        )
    if links.actuators not in AVAILABLE_ACTUATORS:
        raise ConfigError(
            f"{prefix}actuators: {links.actuators!r} is not available in this build yet"
        )
    parse_sensors(links.sensors, f"{prefix}sensors")


def _check_routes(table: Any, where: str) -> dict[str, str]:
    if not isinstance(table, dict):
        raise ConfigError(f'{where}: must be a table of MEASUREMENT = "source"')
    routes: dict[str, str] = {}
    for name, value in table.items():
        if name not in MEASUREMENT_NAMES:
            raise ConfigError(f"{where}.{name}: not a measurement ({', '.join(MEASUREMENT_NAMES)})")
        if value not in ROUTE_SOURCES:
            raise ConfigError(f"{where}.{name}: {value!r} is not a sensor source")
        routes[name] = value
    return routes
