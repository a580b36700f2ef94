"""The autopilot's configuration: TOML file, environment and command line.

Precedence, highest first: command line > environment (`JETPILOT_*`) > the
file (`configs/autopilot.toml` unless `--config` names another) > defaults.
The file holds the links, the estimator's tunables and overrides of the
parameter table's defaults (`[params]`), each checked once at start: a bad
value is a one-line `ConfigError` naming the key.
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from autopilot.estimation.config import EstimatorConfig
from autopilot.params import PARAMETERS, ParamSpec
from drivers.tomlconfig import ConfigError, bounded, from_dict, read_toml

DEFAULT_CONFIG = Path(__file__).resolve().parents[1] / "configs" / "autopilot.toml"
ACTUATOR_BACKENDS = ("hil", "servo", "dronecan")


@dataclass(frozen=True, slots=True)
class LinkConfig:
    sim: str = "udpin:127.0.0.1:14560"
    gcs: tuple[str, ...] = ("udpout:127.0.0.1:14550",)
    log_dir: str = "logs"
    actuators: str = "hil"
    sysid: int = bounded(1, lo=1, hi=255)
    sim_timeout_s: float = bounded(
        5.0, lo=0.1, unit="s", doc="how long the simulator may be silent before it is reported"
    )
    sim_spin_us: float = bounded(
        1000.0,
        lo=0.0,
        hi=100_000.0,
        unit="us",
        doc="how long to poll for the simulator's next frame before sleeping (0: never)",
    )


@dataclass(frozen=True, slots=True)
class AutopilotConfig:
    links: LinkConfig = field(default_factory=LinkConfig)
    estimator: EstimatorConfig = field(default_factory=EstimatorConfig)
    params: Mapping[str, float] = field(default_factory=dict)
    source: str = "defaults"


class _FlagError(ConfigError):
    """A bad command-line value: reported under the flag's name, not the file's."""


_ENVIRONMENT = {
    "JETPILOT_SIM": "sim",
    "JETPILOT_GCS": "gcs",
    "JETPILOT_LOG_DIR": "log_dir",
    "JETPILOT_ACTUATORS": "actuators",
    "JETPILOT_SYSID": "sysid",
}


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
    """The file (or the packaged default), then the environment, then `overrides` (flags)."""
    file_path = Path(path) if path is not None else DEFAULT_CONFIG
    data: dict[str, Any] = {}
    if path is not None or file_path.exists():
        data = read_toml(file_path)
    where = str(file_path)
    unknown = sorted(set(data) - {"links", "estimator", "params"})
    if unknown:
        raise ConfigError(f"{where}: {unknown[0]}: unknown section")
    for section in ("links", "estimator", "params"):
        if not isinstance(data.get(section, {}), dict):
            raise ConfigError(f"{where}: {section}: must be a table")
    try:
        links_table = dict(data.get("links", {}))
        for variable, key in _ENVIRONMENT.items():
            value = (environ if environ is not None else os.environ).get(variable)
            if value is None:
                continue
            if key == "gcs":
                links_table[key] = [v for v in value.split(",") if v]
            elif key == "sysid":
                try:
                    links_table[key] = int(value)
                except ValueError:
                    raise ConfigError(f"{variable}: must be an integer, got {value!r}") from None
            else:
                links_table[key] = value
        from_dict(LinkConfig, links_table, "links")  # the file and environment alone
        flags = {k: v for k, v in (overrides or {}).items() if v is not None}
        for key, value in flags.items():
            links_table[key] = list(value) if isinstance(value, tuple | list) else value
        try:
            links = from_dict(LinkConfig, links_table, "links")
        except ConfigError as exc:
            key = str(exc).split(":", 1)[0].removeprefix("links.").split("[")[0]
            if key in flags:  # a flag's fault, not the file's: name the flag
                flag = "--" + key.replace("_", "-")
                raise _FlagError(f"{flag}:{str(exc).split(':', 1)[1]}") from None
            raise
        estimator = from_dict(EstimatorConfig, data.get("estimator", {}), "estimator")
        params = _check_params(data.get("params", {}), "params", PARAMETERS)
    except _FlagError:
        raise
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
    if links.actuators not in ACTUATOR_BACKENDS:
        raise ConfigError(
            f"{where}: links.actuators: must be one of {', '.join(ACTUATOR_BACKENDS)}, "
            f"got {links.actuators!r}"
        )
    if not links.gcs:
        raise ConfigError(f"{where}: links.gcs: at least one ground-station link is needed")
    return dataclasses.replace(
        AutopilotConfig(links=links, estimator=estimator, params=params), source=where
    )
