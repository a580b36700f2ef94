"""What a sweep may vary, and how a value is checked and put into a scenario.

Three kinds of name, told apart by their spelling:

- an autopilot parameter, upper case (`HDG_KP`): checked against its row of the
  parameter table (range, whole numbers), set in the scenario's `[params]`;
- a key of a scenario's `[environment]` (`current_speed_mps`, `wind_towards_deg`,
  `wave_height_m`...): checked as the simulator checks that table;
- a key of the simulated boat's config as `section.key` (`gps.noise_m`,
  `gps.bias_sigma_m`, `imu.gyro_noise_radps`): checked as `configs/boat.toml` is,
  written into a copy of the boat's config that the scenario names.

Parameters are what a user chooses (a parameter set); the environment and the
boat's sensors are the conditions it is judged over (sea states, seeds).
"""

from __future__ import annotations

import dataclasses
import typing
from dataclasses import dataclass
from typing import Any

from autopilot.params import PARAMETERS
from drivers.tomlconfig import ConfigError, from_dict
from sitl.config import BoatConfig, EnvironmentConfig

PARAM, ENVIRONMENT, BOAT = "param", "environment", "boat"
_PARAMS = {spec.name: spec for spec in PARAMETERS}
_ENVIRONMENT = {f.name for f in dataclasses.fields(EnvironmentConfig)}
_SECTIONS: dict[str, type] = {
    name: hint
    for name, hint in typing.get_type_hints(BoatConfig).items()
    if isinstance(hint, type) and dataclasses.is_dataclass(hint) and name != "environment"
}


@dataclass(frozen=True)
class Knob:
    name: str
    kind: str  # PARAM, ENVIRONMENT or BOAT
    integral: bool = False

    @property
    def is_parameter(self) -> bool:
        return self.kind == PARAM

    def check(self, value: object) -> str | None:
        """Why `value` cannot be used, or None when it can."""
        if isinstance(value, bool) or not isinstance(value, int | float):
            return f"must be a number, got {value!r}"
        if self.kind == PARAM:
            return _PARAMS[self.name].check(float(value))
        if self.integral and value != round(value):
            return f"must be a whole number, got {value!r}"
        section, _, key = self.name.rpartition(".")
        cls = EnvironmentConfig if self.kind == ENVIRONMENT else _SECTIONS[section]
        try:
            from_dict(cls, {key: int(value) if self.integral else value}, section)
        except ConfigError as exc:
            return str(exc).split(": ", 1)[-1]
        return None

    def value(self, raw: float) -> float | int:
        """A sampled or listed value as the scenario holds it (whole numbers as int)."""
        return round(raw) if self.integral else float(raw)


def knob(name: str) -> Knob | None:
    """The knob `name` names, or None when it names nothing a sweep can vary."""
    if name in _PARAMS:
        return Knob(name, PARAM, _PARAMS[name].integral)
    if name in _ENVIRONMENT:
        return Knob(name, ENVIRONMENT)
    section, _, key = name.partition(".")
    cls = _SECTIONS.get(section)
    if cls is None:
        return None
    hint = typing.get_type_hints(cls).get(key)
    if hint not in (float, int):
        return None  # not a field, or not a single number (an array, a string)
    return Knob(name, BOAT, hint is int)


def known_names() -> str:
    """A short reminder of what can be swept, for an error about a name that cannot."""
    return (
        "an autopilot parameter (HDG_KP...), an [environment] key ("
        + ", ".join(sorted(_ENVIRONMENT))
        + ") or a boat config key as section.key (gps.noise_m...)"
    )


def apply(
    knobs: dict[str, Knob], values: dict[str, Any], scenario: dict[str, Any],
    environment: dict[str, Any], boat: dict[str, Any],
) -> None:  # fmt: skip
    """Put `values` into a scenario's table, its environment table and a boat config's
    tables (all parsed TOML, changed in place)."""
    for name, value in values.items():
        k = knobs[name]
        if k.kind == PARAM:
            scenario.setdefault("params", {})[name] = value
        elif k.kind == ENVIRONMENT:
            environment[name] = value
        else:
            section, _, key = name.partition(".")
            boat.setdefault(section, {})[key] = value
