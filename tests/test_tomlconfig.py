"""Typed TOML configs: types, bounds and unknown keys are reported by key, in one line."""

from __future__ import annotations

import dataclasses

import pytest

from drivers.tomlconfig import ConfigError, bounded, from_dict, load


@dataclasses.dataclass(frozen=True)
class Hull:
    mass_kg: float = bounded(4.0, lo=0.0, lo_open=True, unit="kg")
    length_m: float = bounded(1.0, lo=0.1, hi=10.0, unit="m")


@dataclasses.dataclass(frozen=True)
class Boat:
    name: str = "jet"
    hull: Hull = dataclasses.field(default_factory=Hull)
    samples: int = bounded(3, lo=1)
    reverse: bool = False
    weights: tuple[float, ...] = (1.0, 2.0)


def test_defaults_and_conversion():
    boat = from_dict(Boat, {"hull": {"mass_kg": 5}, "weights": [3, 4.5]})
    assert boat.hull.mass_kg == 5.0 and isinstance(boat.hull.mass_kg, float)
    assert boat.weights == (3.0, 4.5) and boat.name == "jet"


@pytest.mark.parametrize(
    "data, message",
    [
        ({"hull": {"mass_kg": 0}}, "hull.mass_kg: must be > 0.0 kg, got 0.0"),
        ({"hull": {"length_m": 11}}, "hull.length_m: must be <= 10.0 m, got 11.0"),
        ({"hull": {"mass": 1}}, "hull.mass: unknown key"),
        ({"samples": 1.5}, "samples: must be an integer, got 1.5"),
        ({"samples": True}, "samples: must be an integer, got True"),
        ({"reverse": 1}, "reverse: must be true or false, got 1"),
        ({"name": 3}, "name: must be a string, got 3"),
        ({"hull": 3}, "hull: must be a table"),
        ({"weights": [1, "x"]}, "weights[1]: must be a number, got 'x'"),
        ({"hull": {"mass_kg": float("nan")}}, "hull.mass_kg: must be finite, got nan"),
    ],
)
def test_errors_name_the_key(data, message):
    with pytest.raises(ConfigError) as info:
        from_dict(Boat, data)
    assert str(info.value) == message


def test_load_reports_file_problems(tmp_path):
    missing = tmp_path / "missing.toml"
    with pytest.raises(ConfigError, match="no such file"):
        load(Boat, missing)
    broken = tmp_path / "broken.toml"
    broken.write_text("hull = [\n")
    with pytest.raises(ConfigError, match="invalid TOML"):
        load(Boat, broken)
    good = tmp_path / "good.toml"
    good.write_text("[hull]\nmass_kg = 3.5\n")
    assert load(Boat, good).hull.mass_kg == 3.5
    bad = tmp_path / "bad.toml"
    bad.write_text("[hull]\nmass_kg = -1\n")
    with pytest.raises(ConfigError, match=r"bad.toml: hull.mass_kg: must be > 0"):
        load(Boat, bad)
