"""The heading steps a manoeuvre flew, as measured and as the identified model predicts them.

The zig-zag is flown by the autopilot's own heading loop with the gains it had,
so each of its heading steps is a closed-loop step response of the boat. The
identified Nomoto model put in the same loop (autopilot.tuning.loop_sim's
HeadingStep: the setpoint ramp, the PID of the vehicle's form and gains, the
nozzle's limit and slew) predicts each one. Where prediction and measurement
agree, the model holds in closed loop too, not only open-loop on the held-out
data: the check the live tune shows before it offers new gains.

A step's figures, on y = (psi - psi_from) / (psi_to - psi_from) with the
setpoints before and after it: the overshoot, 100 (max y - 1) %, and the rise,
the time from the step to y = RISE_FRACTION. Steps are grouped by speed and
size; a group's measured figures are its means.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from autopilot.tuning.design import Gains, Plant
from autopilot.tuning.heading import HeadingModel
from autopilot.tuning.loop_sim import HeadingStep
from autopilot.tuning.proposal import TuneSettings
from autopilot.tuning.series import FloatArray, Series

RISE_FRACTION = 0.9
MIN_COVERED = 0.9  # of a step's samples that must have a heading, or it is left out


@dataclass(frozen=True)
class FlownStep:
    """A heading setpoint step the manoeuvre commanded, on the series' clock."""

    t_s: float
    from_rad: float
    to_rad: float
    speed_mps: float  # commanded
    duration_s: float  # until the next step


@dataclass(frozen=True)
class StepComparison:
    speed_mps: float  # the mean measured speed of the group's steps
    step_deg: float
    steps: int
    measured_overshoot_pct: float
    predicted_overshoot_pct: float
    measured_rise_s: float
    predicted_rise_s: float


def step_figures(t_s: FloatArray, y: FloatArray) -> tuple[float, float]:
    """(overshoot %, rise time s) of a normalised step response starting at t_s[0]."""
    overshoot = max(0.0, 100.0 * (float(np.max(y)) - 1.0))
    reached = np.flatnonzero(y >= RISE_FRACTION)
    rise = float(t_s[reached[0]] - t_s[0]) if reached.size else math.inf
    return overshoot, rise


def compare_steps(
    series: Series,
    model: HeadingModel,
    flown: Sequence[FlownStep],
    gains: Gains,
    form: int,
    settings: TuneSettings,
) -> list[StepComparison]:
    """Every flown step measured, grouped by commanded speed and size, against the model."""
    if not model.usable:
        return []
    groups: dict[tuple[float, float], list[tuple[float, float, float]]] = {}
    for step in flown:
        measured = _measured(series, step)
        if measured is not None:
            key = (step.speed_mps, round(math.degrees(abs(_wrap(step.to_rad - step.from_rad)))))
            groups.setdefault(key, []).append(measured)
    out = []
    params = {
        "NOZZLE_MAX": settings.nozzle_max,
        "NOZZLE_SLEW": settings.nozzle_slew,
        "HDG_SP_SLEW": settings.heading_setpoint_slew_degps,
    }
    for (_, step_deg), figures in sorted(groups.items()):
        speed = float(np.mean([f[2] for f in figures]))
        nomoto = model.at(speed)
        plant = Plant(nomoto.gain, nomoto.time_constant_s, nomoto.dead_time_s, True)
        duration = min(s.duration_s for s in flown)
        run = HeadingStep(
            plant, form, settings.ctrl_ts, math.radians(step_deg), speed, duration, params
        )(gains)
        predicted = step_figures(run.t_s, run.heading_rad / math.radians(step_deg))
        out.append(
            StepComparison(
                speed,
                float(step_deg),
                len(figures),
                float(np.mean([f[0] for f in figures])),
                predicted[0],
                float(np.mean([f[1] for f in figures])),
                predicted[1],
            )
        )
    return out


def _wrap(angle: float) -> float:
    return math.remainder(angle, math.tau)


def _measured(series: Series, step: FlownStep) -> tuple[float, float, float] | None:
    """(overshoot %, rise s, mean speed) of one flown step, None without enough data."""
    inside = (series.t_s >= step.t_s) & (series.t_s < step.t_s + step.duration_s)
    t, psi = series.t_s[inside], series.heading_rad[inside]
    if t.size < 2 or np.mean(np.isfinite(psi)) < MIN_COVERED:
        return None
    keep = np.isfinite(psi)
    t, psi = t[keep], psi[keep]
    delta = _wrap(step.to_rad - step.from_rad)
    if abs(delta) < 1e-6:
        return None
    # The setpoint before the step on the unwrapped heading's turn count.
    start = step.from_rad + math.tau * round((psi[0] - step.from_rad) / math.tau)
    overshoot, rise = step_figures(t, (psi - start) / delta)
    speed = series.speed_mps[inside]
    return overshoot, rise, float(np.nanmean(speed)) if np.any(np.isfinite(speed)) else math.nan
