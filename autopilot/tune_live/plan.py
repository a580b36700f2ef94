"""The tuning manoeuvre as a timetable: speed steps on a straight course, then a zig-zag per speed.

Pure: times are seconds from the manoeuvre's start, headings are offsets from
the course the boat had when it started, so the same plan flies wherever the
boat points. The defaults are the manoeuvre of configs/scenarios/tune_zigzag.toml,
which the offline tune is checked on: four 15 s speed steps (1.0, 2.0, 0.7,
1.5 m/s), then at 1.5, 0.7 and 2.0 m/s 10 s on the course and eight 7 s holds
of +20, 0, -20, 0 ... degrees, 258 s in all. What the identification needs
from it (autopilot.tuning): 20 s of turning in each 0.5 m/s speed bin and 20 s
of throttle steps on a steady course.

`room` is the water the plan needs if the boat keeps every heading it is told
at once: how far ahead along the start course and how far to either side. The
real track lags the setpoints, so it stays inside that box (a turn's radius of
a metre or two aside); the prompt asks for a margin on top.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

# configs/scenarios/tune_zigzag.toml's manoeuvre.
SPEED_STEPS_MPS = (1.0, 2.0, 0.7, 1.5)
SPEED_STEP_S = 15.0
ZIGZAG_SPEEDS_MPS = (1.5, 0.7, 2.0)
STRAIGHT_S = 10.0  # on the course at each zig-zag speed before its first turn (unless there)
HOLDS = 8
HOLD_S = 7.0
STEP_DEG = 20.0
FINAL_SPEED_MPS = 1.0  # the last 10 s, slowing down on the course (the scenario's ending)
FINAL_S = 10.0
# The identification's limits (autopilot.tuning): a step at most STEER_ERR_DEG keeps the
# throttle the speed loop's, and the speed model's data needs the boat making way.
MAX_STEP_DEG = 45.0
MAX_SPEED_MPS = 10.0


class PlanError(ValueError):
    """A manoeuvre that cannot be flown as asked (one line, for the command line)."""


@dataclass(frozen=True)
class Step:
    """From `at_s` on: hold `heading_offset_deg` from the start course at `speed_mps`."""

    at_s: float
    heading_offset_deg: float
    speed_mps: float
    label: str


@dataclass(frozen=True)
class Room:
    ahead_m: float  # along the start course
    port_m: float  # to the left of it
    starboard_m: float  # to the right of it


@dataclass(frozen=True)
class Plan:
    """The manoeuvre's settings (checked by `build_plan`) and the timetable made of them."""

    speed_steps_mps: tuple[float, ...]
    zigzag_speeds_mps: tuple[float, ...]
    speed_step_s: float
    straight_s: float
    holds: int
    hold_s: float
    step_deg: float
    steps: tuple[Step, ...]
    duration_s: float

    def room(self) -> Room:
        """The box the ideal track stays in (see the module docstring)."""
        ahead = side = 0.0
        lo = hi = 0.0
        ends = [s.at_s for s in self.steps[1:]] + [self.duration_s]
        for step, end in zip(self.steps, ends, strict=True):
            distance = step.speed_mps * (end - step.at_s)
            angle = math.radians(step.heading_offset_deg)
            ahead += distance * max(0.0, math.cos(angle))
            side += distance * math.sin(angle)
            lo, hi = min(lo, side), max(hi, side)
        return Room(ahead, abs(lo), hi)

    def describe(self) -> str:
        return (
            f"speed steps {_speeds(self.speed_steps_mps)} on the course ({self.speed_step_s:g} s "
            f"each), then at {_speeds(self.zigzag_speeds_mps)} a zig-zag of heading steps of "
            f"+-{self.step_deg:g} deg ({self.holds} holds of {self.hold_s:g} s)"
        )


def _speeds(speeds: Sequence[float]) -> str:
    return ", ".join(f"{v:g}" for v in speeds) + " m/s"


def build_plan(
    speed_steps_mps: Sequence[float] = SPEED_STEPS_MPS,
    zigzag_speeds_mps: Sequence[float] = ZIGZAG_SPEEDS_MPS,
    *,
    speed_step_s: float = SPEED_STEP_S,
    straight_s: float = STRAIGHT_S,
    holds: int = HOLDS,
    hold_s: float = HOLD_S,
    step_deg: float = STEP_DEG,
) -> Plan:
    """The timetable; PlanError when a number cannot be flown (checked here, once)."""
    for name, speeds in (("speed step", speed_steps_mps), ("zig-zag speed", zigzag_speeds_mps)):
        for v in speeds:
            if not (math.isfinite(v) and 0.0 < v <= MAX_SPEED_MPS):
                raise PlanError(f"{name} {v:g} m/s: must be above 0 and at most {MAX_SPEED_MPS:g}")
    if not zigzag_speeds_mps:
        raise PlanError("at least one zig-zag speed is needed")
    for name, seconds in (("speed step", speed_step_s), ("straight", straight_s), ("hold", hold_s)):
        if not (math.isfinite(seconds) and 0.0 < seconds <= 600.0):
            raise PlanError(f"{name} time {seconds:g} s: must be above 0 and at most 600")
    if not 2 <= holds <= 100:
        raise PlanError(f"{holds} holds per speed: at least 2 (one turn each way), at most 100")
    if not (math.isfinite(step_deg) and 0.0 < step_deg <= MAX_STEP_DEG):
        raise PlanError(
            f"heading step {step_deg:g} deg: must be above 0 and at most {MAX_STEP_DEG:g}"
        )
    steps: list[Step] = []
    t = 0.0
    for v in speed_steps_mps:
        steps.append(Step(t, 0.0, v, f"speed step to {v:g} m/s"))
        t += speed_step_s
    pattern = (step_deg, 0.0, -step_deg, 0.0)
    for v in zigzag_speeds_mps:
        if not (steps and steps[-1].speed_mps == v and steps[-1].heading_offset_deg == 0.0):
            steps.append(Step(t, 0.0, v, f"on the course at {v:g} m/s"))
            t += straight_s
        for k in range(holds):
            offset = pattern[k % 4]
            steps.append(Step(t, offset, v, f"zig-zag at {v:g} m/s: {offset:+g} deg"))
            t += hold_s
    steps.append(Step(t, 0.0, FINAL_SPEED_MPS, f"slowing to {FINAL_SPEED_MPS:g} m/s on the course"))
    t += FINAL_S
    return Plan(
        tuple(speed_steps_mps), tuple(zigzag_speeds_mps), speed_step_s, straight_s, holds,
        hold_s, step_deg, tuple(steps), t,
    )  # fmt: skip
