"""A parameter that shares a name with ArduPilot Rover means what ArduPilot means by it.

Ground stations show ArduPilot's description, unit and value list for every
such name; a user who picks FS_ACTION "Hold" there must get a hold. The table
these tests read (tests/ardupilot_rover_params.py) is ArduPilot Rover 4.6.3's,
with the source file of each entry. A new parameter either takes a name
ArduPilot does not use or agrees with ArduPilot's definition: these tests fail
otherwise, before a ground station can mislabel it.
"""

from __future__ import annotations

import pytest
from ardupilot_rover_params import COVERED_PREFIXES, DEFINITIONS, NAMES, OUR_PREFIXES

from autopilot.failsafe import Failsafes
from autopilot.params import PARAMETERS, Params, ParamSpec


def prefix(name: str) -> str:
    return name.split("_", 1)[0] + "_"


def shared() -> list[ParamSpec]:
    return [spec for spec in PARAMETERS if spec.name in NAMES]


def test_every_name_we_share_has_ardupilots_definition_in_the_table() -> None:
    missing = [spec.name for spec in shared() if spec.name not in DEFINITIONS]
    assert missing == [], f"add ArduPilot's definition of {missing} to ardupilot_rover_params.py"


def test_every_prefix_is_either_checked_name_by_name_or_unused_by_ardupilot() -> None:
    unknown = sorted(
        spec.name
        for spec in PARAMETERS
        if prefix(spec.name) not in COVERED_PREFIXES | OUR_PREFIXES and spec.name not in NAMES
    )
    assert unknown == [], (
        f"{unknown}: list ArduPilot Rover's names under their prefix (NAMES, COVERED_PREFIXES)"
        " or, if Rover has none there, add the prefix to OUR_PREFIXES"
    )


@pytest.mark.parametrize("spec", shared(), ids=lambda spec: spec.name)
def test_a_shared_name_has_ardupilots_unit_range_and_values(spec: ParamSpec) -> None:
    theirs = DEFINITIONS[spec.name]
    assert spec.unit == theirs.unit, (
        f"{spec.name}: unit {spec.unit!r}, ArduPilot's is {theirs.unit!r}"
    )
    if theirs.lo is not None:
        assert spec.lo >= theirs.lo, f"{spec.name}: ours goes below ArduPilot's range"
    if theirs.hi is not None:
        assert spec.hi <= theirs.hi, f"{spec.name}: ours goes above ArduPilot's range"
    if theirs.bitmask is not None:
        # A bitmask: each bit we take means what it means to ArduPilot.
        assert spec.bits is not None, f"{spec.name}: ArduPilot's is a bitmask, name our bits"
        for bit, meaning in spec.bits.items():
            assert theirs.bitmask.get(bit) == meaning, (
                f"{spec.name} bit {bit} is {meaning!r} here, {theirs.bitmask.get(bit)!r} there"
            )
        assert spec.integral and spec.values is None
        return
    assert spec.bits is None, f"{spec.name}: ArduPilot's is no bitmask"
    if theirs.values is None:
        assert spec.values is None, f"{spec.name}: ArduPilot gives it no value list"
        return
    # An enumeration: each value we accept means what it means to ArduPilot.
    assert spec.values is not None, f"{spec.name}: ArduPilot's is an enumeration, name our values"
    for value, meaning in spec.values.items():
        assert theirs.values.get(value) == meaning, (
            f"{spec.name} = {value} is {meaning!r} here, {theirs.values.get(value)!r} in ArduPilot"
        )
    assert spec.integral


def test_the_table_cites_its_source_for_every_definition() -> None:
    assert all(
        "Rover-4.6.3" in d.source or "AP_Arming" in d.source or "master (" in d.source
        for d in DEFINITIONS.values()
    )


def test_battery_failsafe_actions_are_rovers() -> None:
    """The issue's FS_BATT_* names are ArduPilot's before 3.x; Rover's now are BATT_*."""
    for name in ("BATT_FS_LOW_ACT", "BATT_FS_CRT_ACT"):
        assert Params().spec(name).values == {0: "None", 1: "RTL", 2: "Hold"}
    assert all(name not in Params() for name in ("FS_BATT_VOLTAGE", "FS_BATT_MAH"))
    assert "this boat's is BATT_LOW_MAH" in (Params().set("FS_BATT_MAH", 500) or "")
    assert Params().spec("GCS_PID_MASK").bits == {0: "Steering", 1: "Throttle"}


def test_read_only_facts_refuse_any_other_value() -> None:
    params = Params()
    assert params["FRAME_CLASS"] == 2  # a boat
    assert "read-only" in (params.set("FRAME_CLASS", 1) or "")
    assert "read-only" in (params.set("COMPASS_DEV_ID2", 5) or "")
    assert params.set("COMPASS_USE", 1) is None


def test_modes_are_rovers_numbers_and_a_mode_not_flown_here_is_refused() -> None:
    params = Params()
    assert params.set("MODE3", 10) is None  # Auto
    reason = params.set("MODE3", 6)  # Follow: a Rover mode, not flown here
    assert reason is not None and "not one of" in reason


def test_fs_action_hold_holds_and_continuing_is_fs_gcs_enable_2() -> None:
    """Finding 10 of issue 8: FS_ACTION 2 meant "continue AUTO" here, "Hold" in ArduPilot."""
    values = Params().spec("FS_ACTION").values
    assert values is not None and values[2] == "Hold"
    assert Params().spec("FS_GCS_ENABLE").values == DEFINITIONS["FS_GCS_ENABLE"].values
    assert Params()["FS_ACTION"] == 2  # ArduPilot's default: Hold
    assert Failsafes  # the behaviour is tested in test_failsafe.py


def test_cruise_throttle_is_a_percentage() -> None:
    spec = Params().spec("CRUISE_THROTTLE")
    assert (spec.unit, spec.lo, spec.hi, spec.default) == ("%", 0.0, 100.0, 50.0)
