"""References for the speed and heading loops, as far as a log tells them.

No log carries the loops' setpoints tick by tick yet (ours will with PID_TUNING;
the re-run recomputes them exactly). What a log does support, each labelled
with where it came from:

- our own logs, in AUTO: the mission's speed (DO_CHANGE_SPEED in force on the
  current leg) and the direction of the leg being flown (previous waypoint, or
  home, to the current one), which is what line-of-sight guidance converges on.
  These are our own guidance's targets, so the loops' errors against them mean
  something (`for_loops`);
- an ArduPilot log: the bearing to the current waypoint
  (NAV_CONTROLLER_OUTPUT.target_bearing; its nav_bearing is mostly left at 0 by
  Rover), a reference to read the heading against, not a loop setpoint. Its
  speed targets are not in the log.

Outside a guided mode (AUTO, GUIDED, RTL, SMART_RTL, LOITER), and while
disarmed, there is none.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot.mode_numbers import AUTO, GUIDED, LOITER, RTL, SMART_RTL
from autopilot.replay.logged import LoggedVehicle
from autopilot.replay.series import LogSeries
from autopilot.replay.timeline import Timeline

GUIDED_MODES = (AUTO, GUIDED, RTL, SMART_RTL, LOITER)


@dataclass(frozen=True)
class Setpoint:
    label: str  # what it is and where it came from, for a plot's legend
    t_s: np.ndarray
    value: np.ndarray
    for_loops: bool  # the target our loops were given (else only a reference to read by)


def modes_at(vehicle: LoggedVehicle, timeline: Timeline, t_s: np.ndarray) -> tuple[np.ndarray, ...]:
    """The custom mode (-1 before the first heartbeat) and armed state at each time."""
    if not vehicle.modes:
        return np.full(len(t_s), -1), np.zeros(len(t_s), dtype=bool)
    change_t = timeline.t_s[[m.record for m in vehicle.modes]]
    modes = np.asarray([m.custom_mode for m in vehicle.modes])
    armed = np.asarray([m.armed for m in vehicle.modes])
    at = np.searchsorted(change_t, t_s, side="right") - 1
    before = at < 0
    at = np.maximum(at, 0)
    mode, arm = modes[at].copy(), armed[at].copy()
    mode[before], arm[before] = -1, False
    return mode, arm


def heading_setpoint(
    ls: LogSeries, vehicle: LoggedVehicle, timeline: Timeline, ours: bool
) -> Setpoint | None:
    if not ours:
        nav = ls.get("NAV_CONTROLLER_OUTPUT")
        if nav is None:
            return None
        mode, armed = modes_at(vehicle, timeline, nav.t_s)
        value = nav["target_bearing_deg"].copy()
        value[~(armed & np.isin(mode, GUIDED_MODES))] = np.nan
        if not np.isfinite(value).any():
            return None
        label = "bearing to the waypoint (NAV_CONTROLLER_OUTPUT)"
        return Setpoint(label, nav.t_s, value, for_loops=False)
    current = ls.get("MISSION_CURRENT")
    if current is None or not len(ls.mission_seqs):
        return None
    legs = _leg_directions_deg(ls)
    mode, armed = modes_at(vehicle, timeline, current.t_s)
    value = np.asarray([legs.get(int(s), math.nan) for s in current["seq"]])
    value[~(armed & (mode == AUTO))] = np.nan
    if not np.isfinite(value).any():
        return None
    return Setpoint("mission leg direction (derived)", current.t_s, value, for_loops=True)


def speed_setpoint(
    ls: LogSeries, vehicle: LoggedVehicle, timeline: Timeline, ours: bool
) -> Setpoint | None:
    current = ls.get("MISSION_CURRENT")
    if not ours or current is None or not ls.mission_speed_mps:
        return None
    mode, armed = modes_at(vehicle, timeline, current.t_s)
    value = np.asarray([ls.mission_speed_mps.get(int(s), math.nan) for s in current["seq"]])
    value[~(armed & (mode == AUTO))] = np.nan
    if not np.isfinite(value).any():
        return None
    return Setpoint("mission speed (DO_CHANGE_SPEED)", current.t_s, value, for_loops=True)


def _leg_directions_deg(ls: LogSeries) -> dict[int, float]:
    """Mission seq -> direction of the leg that ends there, from north, clockwise."""
    out: dict[int, float] = {}
    previous = (0.0, 0.0)  # home is the local frame's origin
    for seq, (n, e) in zip(ls.mission_seqs, ls.mission_ne, strict=True):
        dn, de = n - previous[0], e - previous[1]
        if math.hypot(dn, de) > 1e-6:
            out[seq] = math.degrees(math.atan2(de, dn)) % 360.0
        previous = (n, e)
    return out


def wrap_deg(angle: np.ndarray) -> np.ndarray:
    """Into [-180, 180)."""
    return (angle + 180.0) % 360.0 - 180.0
