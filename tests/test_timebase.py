"""`SourceClock`: a source's time onto the vehicle's, refusing what would freeze or jump it."""

from __future__ import annotations

from hypothesis import given
from hypothesis import strategies as st

from drivers.timebase import SECOND_USEC, SourceClock

FRAME = 30_000


def test_as_is_keeps_the_source_time_and_follows_it():
    clock = SourceClock("sim", as_is=True)
    now = 0
    for k in range(1, 100):
        t = k * FRAME
        assert clock.map(t, now) == t
        now = t
    assert clock.refused == 0 and clock.rebases == 0


def test_a_source_not_as_is_lands_at_the_vehicle_present():
    clock = SourceClock("fc")
    assert clock.map(5_000_000, now_usec=123) == 123
    assert clock.map(5_010_000, now_usec=10_200) == 10_123


def test_one_stamp_an_hour_ahead_is_refused_and_moves_nothing():
    clock = SourceClock("sim", as_is=True)
    assert clock.map(FRAME, 0) == FRAME
    assert clock.map(3600 * SECOND_USEC, FRAME) is None
    assert clock.map(2 * FRAME, FRAME) == 2 * FRAME  # the honest stream carries on
    assert clock.refused == 1 and clock.rebases == 0


def test_a_restarted_source_is_adopted_after_confirm_samples_and_said():
    clock = SourceClock("sim", as_is=True, confirm=3)
    now = 0
    for k in range(1, 400):  # 12 s of frames
        now = clock.map(k * FRAME, now) or now
    restarted = [clock.map(k * FRAME, now) for k in range(1, 4)]
    assert restarted[:2] == [None, None]
    assert restarted[2] == now  # adopted at the vehicle's present: time never goes back
    assert clock.map(4 * FRAME, now) == now + FRAME
    (event,) = clock.take_events()
    assert "went back" in event and "following its time again" in event


def test_a_source_silent_while_the_vehicle_ran_on_is_current_again_at_once():
    clock = SourceClock("sim", as_is=True)
    assert clock.map(FRAME, FRAME) == FRAME
    vehicle_now = FRAME + 5 * SECOND_USEC  # the vehicle free-ran for 5 s
    assert clock.map(2 * FRAME, vehicle_now) == vehicle_now
    assert clock.map(3 * FRAME, vehicle_now) == vehicle_now + FRAME
    assert "behind" in clock.take_events()[0]


@given(st.lists(st.integers(min_value=-(2**63), max_value=2**64 - 1), min_size=1, max_size=60))
def test_no_sequence_of_stamps_moves_the_mapping_past_the_bound(stamps):
    """Whatever a hostile source sends, a mapped time is within ahead_usec of the present."""
    clock = SourceClock("fuzz", as_is=True)
    now = 0
    for stamp in stamps:
        mapped = clock.map(stamp, now)
        if mapped is not None:
            assert mapped <= now + clock.ahead_usec
            now = max(now, mapped)


def test_a_simulator_heard_long_after_it_started_is_followed_from_the_present():
    """`make run` may start the simulator seconds before the autopilot listens."""
    clock = SourceClock("sim", as_is=True)
    assert clock.map(7 * SECOND_USEC, 0) == 0
    assert clock.map(7 * SECOND_USEC + FRAME, 0) == FRAME
    assert "followed from the vehicle's present" in clock.take_events()[0]
