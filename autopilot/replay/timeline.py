"""The time of every record of a log, on the clock the log's own timing is best told by.

A tlog's record stamps are the logger's clock. For a live vehicle they are the
timing to reproduce; for a sped-up simulation logged by a ground station
(ArduPilot's autotest, MAVProxy on a SITL run at 25x) they are compressed, and
the real timing is the vehicle's own clock in its messages (`time_boot_ms`, or
`time_usec` since boot where no message carries time_boot_ms). `build` compares
the two over the stretches where both advance and picks:

- the record stamps, unless they run at less than half the vehicle clock's rate;
- the vehicle clock otherwise, held to the one system that is the vehicle, kept
  from going backwards (a message sent late), carried across a reboot (the
  clock restarts near zero) without a jump.

Either way a pause longer than `MAX_GAP_S` (a link lost, a log appended to on
another day) is shortened to it and counted, so a replay never sits silent for
hours.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autopilot.replay.index import NO_TIME, LogIndex

MAX_GAP_S = 10.0
COMPRESSED_BELOW = 0.5  # records per vehicle second under which the stamps are compressed
REBOOT_BACK_S = 5.0  # a vehicle clock this far back is a restart, not a late message
MIN_VEHICLE_SPAN_S = 2.0  # less vehicle time than this cannot tell a rate
RECORDS = "records"
VEHICLE = "vehicle"


@dataclass(frozen=True)
class Timeline:
    """Seconds from the start of the log for every record, never decreasing."""

    clock: str  # RECORDS or VEHICLE
    reason: str  # one line: which clock, and why
    t_s: np.ndarray  # float64 per record
    gaps_shortened: int
    record_span_s: float  # of the record stamps, where the vehicle clock advanced too
    vehicle_span_s: float

    @property
    def duration_s(self) -> float:
        return float(self.t_s[-1]) if len(self.t_s) else 0.0


def build(index: LogIndex, vehicle: int | None) -> Timeline:
    stamps = index.stamps_usec
    anchors, vehicle_usec, field = _vehicle_clock(index, vehicle)
    record_span = vehicle_span = 0.0
    if len(anchors) > 1:
        dv = np.diff(vehicle_usec) / 1e6
        dr = np.diff(stamps[anchors]) / 1e6
        both = (dv > 0) & (dv <= MAX_GAP_S) & (dr >= 0)
        vehicle_span, record_span = float(dv[both].sum()), float(dr[both].sum())
    if vehicle_span >= MIN_VEHICLE_SPAN_S and record_span < COMPRESSED_BELOW * vehicle_span:
        t, gaps = _vehicle_times(len(stamps), anchors, vehicle_usec)
        reason = (
            f"paced by the vehicle clock ({field}): the record stamps span {record_span:.1f} s"
            f" for {vehicle_span:.1f} s of vehicle time"
            f" (compressed {vehicle_span / max(record_span, 1e-6):.1f}x)"
        )
        clock = VEHICLE
    else:
        t, gaps = _record_times(stamps)
        if vehicle_span >= MIN_VEHICLE_SPAN_S:
            rate = record_span / vehicle_span
            reason = f"paced by the record stamps (they run at {rate:.2f}x the vehicle clock)"
        else:
            reason = "paced by the record stamps (no vehicle clock to compare them with)"
        clock = RECORDS
    if gaps:
        reason += f"; {gaps} pause(s) longer than {MAX_GAP_S:g} s shortened"
    return Timeline(clock, reason, t, gaps, record_span, vehicle_span)


def _vehicle_clock(index: LogIndex, vehicle: int | None) -> tuple[np.ndarray, np.ndarray, str]:
    """Record indices that carry the vehicle's clock, that clock in µs, and its field."""
    if vehicle is None:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), ""
    mine = index.sources == vehicle
    anchors = np.flatnonzero(mine & (index.boot_ms != NO_TIME))
    if len(anchors) > 1:
        return anchors, index.boot_ms[anchors] * 1000, "time_boot_ms"
    anchors = np.flatnonzero(mine & (index.boot_usec != NO_TIME))
    return anchors, index.boot_usec[anchors], "time_usec"


def _record_times(stamps_usec: np.ndarray) -> tuple[np.ndarray, int]:
    if len(stamps_usec) == 0:
        return np.zeros(0), 0
    steps = np.diff(stamps_usec) / 1e6
    long = steps > MAX_GAP_S
    steps = np.clip(steps, 0.0, MAX_GAP_S)
    return np.concatenate(([0.0], np.cumsum(steps))), int(long.sum())


def _vehicle_times(
    records: int, anchors: np.ndarray, vehicle_usec: np.ndarray
) -> tuple[np.ndarray, int]:
    """Each record at the time of the last vehicle-clock message at or before it."""
    at_anchor = np.zeros(len(anchors))
    t = 0.0
    gaps = 0
    high = int(vehicle_usec[0])
    for k in range(1, len(anchors)):
        v = int(vehicle_usec[k])
        if v > high:
            step = (v - high) / 1e6
            if step > MAX_GAP_S:
                step, gaps = MAX_GAP_S, gaps + 1
            t += step
            high = v
        elif v < high - REBOOT_BACK_S * 1e6:
            high = v  # a restart: carry on from here
        at_anchor[k] = t
    last_anchor = np.searchsorted(anchors, np.arange(records), side="right") - 1
    return np.where(last_anchor >= 0, at_anchor[np.maximum(last_anchor, 0)], 0.0), gaps
