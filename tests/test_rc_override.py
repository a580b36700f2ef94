"""MANUAL from RC_CHANNELS_OVERRIDE (MAVProxy's `rc`), read as ArduPilot Rover reads it.

Issue 12, item 5.

The pure part: scaling by RCn_MIN/TRIM/MAX, the six switch bands, release and
timeout. The process part drives the real autopilot with the test's lockstep
simulator: the override steers and throttles in MANUAL (astern below the
trim), falls silent to idle after RC_OVERRIDE_TIME, is refused from a system
other than SYSID_MYGCS, and the MODE_CH switch changes the mode. Cost: about 6 s.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest
from autopilot_harness import Autopilot, is_type
from pymavlink.dialects.v20 import ardupilotmega as mav

from autopilot.params import Params
from autopilot.rc_override import IGNORE, RELEASE, RcOverride, scaled, switch_position
from drivers.mavlink import Encoder
from drivers.samples import ActuatorCommand

S = 1_000_000


def test_scaling_is_around_the_trim_and_clamped() -> None:
    assert scaled(1500, 1000, 1500, 2000) == 0.0
    assert scaled(1750, 1000, 1500, 2000) == 0.5
    assert scaled(1250, 1000, 1500, 2000) == -0.5
    assert scaled(2200, 1000, 1500, 2000) == 1.0 and scaled(800, 1000, 1500, 2000) == -1.0
    assert scaled(1700, 1100, 1600, 1600) == 0.0  # a degenerate range moves nothing


def test_the_six_switch_positions_are_arduPilots_bands() -> None:
    # MAVProxy's `switch N` sends 1165, 1295, 1425, 1555, 1685, 1815.
    assert [switch_position(pwm) for pwm in (1165, 1295, 1425, 1555, 1685, 1815)] == [
        1, 2, 3, 4, 5, 6,
    ]  # fmt: skip
    assert [switch_position(pwm) for pwm in (1230, 1231, 1749, 1750, 2100)] == [1, 2, 5, 6, 6]


def channels(**values: int | None) -> tuple[int | None, ...]:
    """Channels 1..8 ignored unless named (`c3=1700`)."""
    return tuple(values.get(f"c{c}", IGNORE) for c in range(1, 9))


def test_override_values_hold_until_released_or_silent() -> None:
    rc = RcOverride(Params(overrides={"RC_OVERRIDE_TIME": 1.0}))
    assert rc.sticks(0) is None
    rc.update(channels(c3=1750, c1=1250), 0)
    sticks = rc.sticks(S // 2)
    assert sticks is not None and (sticks.throttle, sticks.steering) == (0.5, -0.5)
    rc.update(channels(c1=1500), S // 2)  # channel 3 left as it is (ignored), steering centred
    assert rc.sticks(S // 2 + 1) is not None
    assert rc.sticks(S + 1) is None  # channel 3 silent for more than RC_OVERRIDE_TIME
    rc.update(channels(c3=1600), 2 * S)
    rc.update(channels(c3=RELEASE), 2 * S)
    assert rc.sticks(2 * S) is None
    refusing = RcOverride(Params(overrides={"RC_OVERRIDE_TIME": 0.0}))
    refusing.update(channels(c3=1900), 0)
    assert refusing.sticks(0) is None


def test_the_mode_switch_acts_once_per_position_after_its_debounce() -> None:
    rc = RcOverride(Params())
    rc.update(channels(c8=1815), 0)
    assert rc.switch_change(0) is None  # just seen
    assert rc.switch_change(100_000) is None  # within 0.2 s
    assert rc.switch_change(250_000) == 6
    assert rc.switch_change(300_000) is None  # once
    rc.update(channels(c8=1165), 300_000)
    assert rc.switch_change(300_000) is None and rc.switch_change(600_000) == 1


# --- the real process ----------------------------------------------------------------------

STRANGER = Encoder(66, 190)


def override(**values: int) -> mav.MAVLink_rc_channels_override_message:
    chans = [values.get(f"c{c}", 0xFFFF) for c in range(1, 9)] + [0] * 10
    return mav.MAVLink_rc_channels_override_message(1, 1, *chans)


def until(ap: Autopilot, done: Callable[[ActuatorCommand], bool], frames: int = 60) -> bool:
    return any(done(ap.step()) for _ in range(frames))


@pytest.fixture
def manual_boat(tmp_path: Path) -> Autopilot:
    args = ["--param", "RC_OVERRIDE_TIME=1", "--param", "MODE6=4", "--param", "MODE1=0"]
    with Autopilot(tmp_path, args) as ap:
        ap.sync()
        ap.run(150)
        ap.send_gcs(mav.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        ack, _ = ap.request(
            mav.MAVLink_command_long_message(1, 1, 176, 0, 1, 0, 0, 0, 0, 0, 0),
            is_type("COMMAND_ACK", command=176),
        )
        assert ack is not None and ack.result == 0, ap.texts_since(0)
        ack, _ = ap.request(
            mav.MAVLink_command_long_message(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0),
            is_type("COMMAND_ACK", command=400),
        )
        assert ack is not None and ack.result == 0, ap.texts_since(0)
        yield ap


def test_rc_override_drives_manual_and_times_out_to_idle(manual_boat: Autopilot) -> None:
    ap = manual_boat
    ap.send_gcs(override(c3=1750, c1=1250))
    assert until(ap, lambda c: abs(c.throttle - 0.5) < 1e-6 and abs(c.nozzle + 0.5) < 1e-6)
    ap.send_gcs(override(c3=1250))  # below the trim: astern, bucket down
    assert until(ap, lambda c: abs(c.throttle - 0.5) < 1e-6 and c.bucket == 1.0)
    # A stranger's override is refused, said, and changes nothing.
    since = ap.mark()
    ap.gcs.sendto(STRANGER.encode(override(c3=2000)), ap.vehicle_addr)
    ap.run(5)
    assert abs(ap.last_command.throttle - 0.5) < 1e-6  # type: ignore[union-attr]
    assert any("SYSID_MYGCS" in t for t in ap.texts_since(since)), ap.texts_since(since)
    # Silence: idle after RC_OVERRIDE_TIME (1 s) of vehicle time, about 34 frames.
    assert until(ap, lambda c: c.throttle == 0.0 and c.bucket == 0.0, frames=45)


def test_the_mode_switch_channel_changes_the_mode(manual_boat: Autopilot) -> None:
    ap = manual_boat
    since = ap.mark()
    ap.send_gcs(override(c8=1815))  # MAVProxy's `switch 6`; MODE6 = 4 (Hold)
    beat = ap.expect(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == 4, since)
    assert beat is not None
    assert "Mode HOLD (RC switch position 6)" in ap.texts_since(since)
