"""The autopilot's own heading loop on an identified plant: how a large heading step goes.

The linear analysis (autopilot.tuning.design) holds while nothing saturates. A
large heading change (the heading-step scenario's 90 deg, a mission's corner)
runs the nozzle into its limit and its slew rate, where the PID's anti-windup
and the setpoint ramp decide the response. So, as the paper's testbed runs
the autopilot's PID classes block by block, this runs the autopilot's whole
heading loop (`autopilot.control.loops.Controllers`: setpoint ramp HDG_SP_SLEW,
the PID of the chosen form with its output limit NOZZLE_MAX, the nozzle slew
NOZZLE_SLEW) one control period at a time on the identified Nomoto plant behind
its zero-order hold, from rest at heading 0 to a step of `step_rad`.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass

import control
import numpy as np

from autopilot.control.loops import Controllers
from autopilot.control.pid import wrap_pi
from autopilot.params import Params
from autopilot.tuning.design import SETTLING_BAND, Gains, Plant, discrete_plant
from autopilot.types import NavState, Setpoint

SETTLED_FOR_S = 4.0  # inside the band this long, a step is taken as settled and the run ends


@dataclass(frozen=True)
class StepRun:
    """One simulated heading step."""

    label: str
    t_s: np.ndarray
    heading_rad: np.ndarray
    nozzle: np.ndarray
    overshoot_pct: float
    settling_time_s: float  # into +-SETTLING_BAND of the step; inf when it never settles


@dataclass(frozen=True)
class HeadingStep:
    """A large heading step through the autopilot's loop, for any gains (a design's check)."""

    plant: Plant
    form: int
    ts: float
    step_rad: float
    speed_mps: float
    duration_s: float
    params: dict[str, float]  # NOZZLE_MAX, NOZZLE_SLEW, HDG_SP_SLEW and the like
    overshoot_pct_max: float = math.inf  # the design's target for this step

    @property
    def label(self) -> str:
        return f"{math.degrees(self.step_rad):.0f} deg step through the autopilot's loop"

    def at(self, plant: Plant) -> HeadingStep:
        """The same step on another plant (another speed's Nomoto model)."""
        return dataclasses.replace(self, plant=plant)

    @functools.cached_property
    def _system(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        system = control.ss(discrete_plant(self.plant, self.ts))
        return np.asarray(system.A), np.asarray(system.B).ravel(), np.asarray(system.C).ravel()

    def __call__(self, gains: Gains) -> StepRun:
        values = dict(self.params)
        values |= {
            "HDG_KP": gains.kp,
            "HDG_KI": gains.ki,
            "HDG_KD": gains.kd,
            "HDG_FORM": float(self.form),
            "CTRL_TS": self.ts,
        }
        controllers = Controllers(Params(overrides=values))
        a, b, c = self._system
        x = np.zeros(a.shape[0])
        n = round(self.duration_s / self.ts) + 1
        heading = np.empty(n)
        nozzle = np.empty(n)
        setpoint = Setpoint(self.speed_mps, self.step_rad)
        band = SETTLING_BAND * abs(self.step_rad)
        settled_for = round(SETTLED_FOR_S / self.ts)
        inside = 0
        for k in range(n):
            psi = float(c @ x)
            heading[k] = psi
            # Settled long enough: the rest would only repeat the last sample.
            inside = inside + 1 if abs(psi - self.step_rad) < band else 0
            if inside > settled_for:
                heading[k:] = psi
                nozzle[k:] = nozzle[k - 1]
                break
            yaw = wrap_pi(psi)
            nav = NavState(
                round(k * self.ts * 1e6),
                0.0,
                0.0,
                self.speed_mps * math.cos(yaw),
                self.speed_mps * math.sin(yaw),
                yaw,
                0.0,
                0.0,
                0.5,
                0.01,
                True,
                True,
            )
            command = controllers.update(nav, setpoint, None, round(k * self.ts * 1e6))
            nozzle[k] = command.nozzle
            x = a @ x + b * command.nozzle
        controllers.close()
        t = np.arange(n) * self.ts
        return StepRun(self.label, t, heading, nozzle, *_figures(t, heading / self.step_rad))


def _figures(t: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    """Overshoot [%] and settling time into the band, as python-control's step_info has them."""
    if not np.all(np.isfinite(y)) or abs(y[-1] - 1.0) >= SETTLING_BAND:
        return math.inf, math.inf
    info = control.step_info(y, t, SettlingTimeThreshold=SETTLING_BAND, final_output=1.0)
    return float(info["Overshoot"]), float(info["SettlingTime"])
