"""PID gains for an identified plant, placed on the discrete closed loop the paper's way.

The loop is built as the testbed builds it (paper sections 9-10): the plant
behind a zero-order hold at the control period T_s, and the controller of the
chosen form in z:

- positional, eq. (29): C(z) = K_pc + K_ic T_s z^-1 / (1 - z^-1) + (K_dc/T_s)(1 - z^-1),
  acting on the error, so r -> y is C G / (1 + C G);
- velocity, eq. (39): the same C(z) acts on the measurement, and the reference
  enters only through the integral, C_r(z) = K_ic T_s / (1 - z^-1), so
  r -> y is C_r G / (1 + C G).

Both forms share the characteristic polynomial z(z-1) D_G + N_C N_G (as eq. 66
and eq. 71 share theirs), hence the poles and the margins of L = C G.

The plant K e^(-tau s) / (T s + 1), and for the heading that followed by the
integrator psi' = r, is discretised exactly with its dead time: tau = d T_s + eps
(0 <= eps < T_s), the held input reaches the plant as u[k-d-1] for eps and
u[k-d] for the rest of each period, which is a state-space model with one
extra state (`discrete_plant`). With 1/s it is the paper's eq. (60),
T_s z^-1 / (1 - z^-1).

The rule that places the gains:
1. the gains come from Skogestad's SIMC rules, one knob tau_c (the closed-loop
   time constant wanted), the integral time as a multiple f of tau_c + tau and,
   for the heading, the derivative time as a multiple g of T (SIMC's g = 1
   cancels the lag; less brakes a large turn later):
   heading (integrating with a lag), K_c = 1 / (K (tau_c + tau)), tau_I = f (tau_c + tau),
   tau_D = g T, series form turned parallel: K_pc = K_c (1 + tau_D/tau_I),
   K_ic = K_c / tau_I, K_dc = K_c tau_D;
   speed (a lag), K_c = T / (K (tau_c + tau)), tau_I = min(T, f (tau_c + tau)), no D;
2. a candidate is admissible when its gains lie within the parameters' ranges
   and, on the discrete loop of every plant given (the design speed's and the
   other identified speeds'), all poles lie inside the unit circle, the phase
   margin, the gain margin and the sensitivity peak Ms (the largest
   |1 / (1 + L)| on the unit circle, python-control's stability margin
   inverted: one figure that bounds how much any disturbance or model error is
   amplified, Ms <= 1.7 giving at least 7.3 dB and 34 deg whatever L's shape)
   meet the targets, and for a reference
   step of `reference_step` (ramped at `reference_slew`, as the heading loop
   ramps its setpoint) the controller's output stays within its limit and its
   rate limit; on the design plant the step response also overshoots at most
   the target (performance at the design point, robustness over the range);
3. for the heading, steps through the autopilot's own heading loop too
   (autopilot.tuning.loop_sim: the setpoint ramp, the nozzle's limit and slew,
   the PID's anti-windup, all of which the linear loop leaves out) must
   overshoot by at most their own targets, on every plant (one set of gains
   flies at every speed);
4. the load target: a step of `load_step` added to the controller's output (a
   steady disturbance in the actuator's units: for the heading a yaw moment
   the nozzle must hold) may leave an error of at most `load_error_max` on
   any plant (the peak of d -> y = G / (1 + C G)). A reference step alone
   does not ask for stiffness: a large step is slew- and ramp-limited, so the
   gentlest gains settle it as fast as any, and a boat that turns fast per
   unit of nozzle would get gains too soft to hold it against the wind. The
   choice below is made among the admissible candidates that meet the load
   target; when none does, the stiffest admissible one (the smallest load
   error) is chosen and the shortfall is said with the gains, as a settling
   time the boat cannot reach is;
5. of the candidates (tau_c on a log grid, f in TI_FACTORS, g in
   TD_FACTORS), those settling (2 % band) within NEAR_OPTIMAL of the fastest
   tie, and the gentlest of them (the largest tau_c) is chosen; or, with
   `Targets.gentlest` (the speed loop, under guidance loops slower than it),
   the gentlest that settles within the target. Settling is on the design
   plant (performance at the design point, robustness over the range): that of
   the first of those steps when there are any (a large one: what a mission's
   corner and the heading-step scenario ask), else the reference step's. The
   design meets its targets when the reference step's settling time is within
   the target too; a design that misses only that is still proposed, with why.

python-control computes the step responses, step_info, poles and margins.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import control
import numpy as np
from scipy import linalg, signal

from autopilot.control.pid import FORM_POSITIONAL, FORM_VELOCITY

# The integral time's multiples of tau_c + tau searched, by form and plant (inf: no
# integral). The positional form on the integrating heading makes a type-2 loop, whose
# error integrates to zero after a step, so it overshoots unless the integral is slow;
# the velocity form's reference enters only through the integral, which must be fast.
TI_FACTORS = {
    (FORM_POSITIONAL, True): (2.0, 4.0, 8.0, 16.0, math.inf),
    (FORM_VELOCITY, True): (0.5, 1.0, 2.0, 4.0, 8.0),
    (FORM_POSITIONAL, False): (0.5, 1.0, 2.0, 4.0),
    (FORM_VELOCITY, False): (0.5, 1.0, 2.0, 4.0),
}
TD_FACTORS = (0.25, 0.5, 1.0)  # the heading's derivative time as multiples of T
TAU_C_GRID_POINTS = 20
TAU_C_MAX_S = 30.0
SETTLING_BAND = 0.02
NEAR_OPTIMAL = 0.05  # candidates settling within this fraction of the fastest all but tie
RATE_WINDOW_S = 0.3  # the output's rate limit holds over this window (see _windowed_rate)


@dataclass(frozen=True)
class Plant:
    """K e^(-tau s) / (T s + 1), times 1/s when `integrating` (the heading)."""

    gain: float
    time_constant_s: float
    dead_time_s: float
    integrating: bool
    label: str = ""


@dataclass(frozen=True)
class Gains:
    kp: float
    ki: float
    kd: float


@dataclass(frozen=True)
class Targets:
    overshoot_pct_max: float
    settling_s_max: float
    phase_margin_deg_min: float = 45.0
    gain_margin_db_min: float = 6.0
    output_limit: float = math.inf  # |m| for the reference step
    output_rate_limit: float = math.inf  # |dm/dt| [1/s] for the reference step
    reference_step: float = 1.0
    reference_slew: float = math.inf  # [1/s]; inf: a plain step
    gain_max: tuple[float, float, float] = (math.inf, math.inf, math.inf)  # the params' ranges
    gentlest: bool = False  # choose the gentlest gains that settle in time, not the fastest
    sensitivity_peak_max: float = math.inf  # Ms: the peak of |1 / (1 + L)| on the unit circle
    load_step: float = 0.0  # a step at the plant's input, in the output's units (0: none)
    load_error_max: float = math.inf  # the largest error it may cause, in the plant's units

    def gain_violations(self, gains: Gains) -> list[str]:
        return [
            f"{name} {value:.3g} beyond its range (at most {top:g})"
            for name, value, top in zip(
                ("K_pc", "K_ic", "K_dc"), (gains.kp, gains.ki, gains.kd), self.gain_max, strict=True
            )
            if value > top
        ]


@dataclass(frozen=True)
class Prediction:
    """The discrete closed loop of one plant with one set of gains."""

    label: str
    overshoot_pct: float
    settling_time_s: float
    rise_time_s: float
    peak: float
    peak_time_s: float
    poles: tuple[complex, ...]
    stable: bool
    gain_margin_db: float
    phase_margin_deg: float
    output_peak: float  # for the (ramped) reference step of the targets
    load_error_peak: float  # the largest error after the targets' load step (0 without one)
    sensitivity_peak: float  # Ms (NaN: not computed, with the margins)
    output_rate_peak: float
    t_s: np.ndarray  # the unit step response
    y: np.ndarray
    m: np.ndarray  # the controller's output for it

    def violations(self, targets: Targets, nominal: bool = True) -> list[str]:
        """The targets this loop misses; off the design plant (`nominal` False) only the
        robustness ones: stability, margins and the output's limits."""
        out = []
        if not self.stable:
            out.append(f"{self.label}: unstable (a pole outside the unit circle)")
            return out
        if nominal and self.overshoot_pct > targets.overshoot_pct_max:
            out.append(
                f"{self.label}: overshoot {self.overshoot_pct:.1f} % > "
                f"{targets.overshoot_pct_max:g} %"
            )
        # NaN margins were not computed (another target already failed): no verdict.
        if self.phase_margin_deg < targets.phase_margin_deg_min:
            out.append(
                f"{self.label}: phase margin {self.phase_margin_deg:.0f} deg < "
                f"{targets.phase_margin_deg_min:g}"
            )
        if self.gain_margin_db < targets.gain_margin_db_min:
            out.append(
                f"{self.label}: gain margin {self.gain_margin_db:.1f} dB < "
                f"{targets.gain_margin_db_min:g}"
            )
        if self.sensitivity_peak > targets.sensitivity_peak_max:
            out.append(
                f"{self.label}: sensitivity peak Ms {self.sensitivity_peak:.2f} > "
                f"{targets.sensitivity_peak_max:g}"
            )
        if self.output_peak > targets.output_limit * (1.0 + 1e-9):
            out.append(
                f"{self.label}: output {self.output_peak:.2f} beyond its limit "
                f"{targets.output_limit:g}"
            )
        if self.output_rate_peak > targets.output_rate_limit * (1.0 + 1e-9):
            out.append(
                f"{self.label}: output rate {self.output_rate_peak:.2f}/s beyond its limit "
                f"{targets.output_rate_limit:g}/s"
            )
        return out


@dataclass(frozen=True)
class LoopDesign:
    form: int
    ts: float
    gains: Gains
    tau_c_s: float
    ti_factor: float
    td_factor: float
    targets: Targets
    design: Prediction  # on the design plant
    others: tuple[Prediction, ...]  # on the other plants
    met: bool  # every target, the settling time's included
    admissible: bool  # every target but the settling time: the gains may be used
    reasons: tuple[str, ...] = field(default=())  # why the targets are not met
    steps: tuple[Any, ...] = ()  # the StepRuns of the step checks through the autopilot's loop
    other_steps: tuple[tuple[Any, ...], ...] = ()  # the same on the other plants


def discrete_plant(plant: Plant, ts: float) -> control.TransferFunction:
    """The plant behind a zero-order hold at `ts`, its dead time exact (module docstring)."""
    k, tc = plant.gain, plant.time_constant_s
    if plant.integrating:  # x = (psi, r): psi' = r, r' = (K u - r) / T
        a = np.array([[0.0, 1.0], [0.0, -1.0 / tc]])
        b = np.array([[0.0], [k / tc]])
        c = np.array([[1.0, 0.0]])
    else:  # x = y: y' = (K u - y) / T
        a = np.array([[-1.0 / tc]])
        b = np.array([[k / tc]])
        c = np.array([[1.0]])
    n = a.shape[0]
    d = math.floor(plant.dead_time_s / ts + 1e-9)
    eps = plant.dead_time_s - d * ts
    if eps < 1e-6 * ts:  # a fraction this small is rounding; its extra state would be noise
        eps = 0.0

    def hold(seconds: float) -> tuple[np.ndarray, np.ndarray]:
        """e^(A t) and the integral of e^(A s) B over [0, t], from one matrix exponential."""
        block = np.zeros((n + 1, n + 1))
        block[:n, :n], block[:n, n:] = a * seconds, b * seconds
        e = linalg.expm(block)
        return e[:n, :n], e[:n, n:]

    phi, _ = hold(ts)
    late_phi, gamma_late = hold(ts - eps)  # the part of the period after the fraction eps
    _, gamma_eps = hold(eps)
    if eps > 0.0:
        # x[k+1] = Phi x[k] + Gamma(T_s - eps) v[k] + e^(A (T_s - eps)) Gamma(eps) v[k-1],
        # with v the input delayed by d samples; v[k-1] is one more state.
        big_a = np.block([[phi, late_phi @ gamma_eps], [np.zeros((1, n)), np.zeros((1, 1))]])
        big_b = np.vstack((gamma_late, np.ones((1, 1))))
        big_c = np.hstack((c, np.zeros((1, 1))))
        base = control.ss2tf(control.ss(big_a, big_b, big_c, 0.0, ts))
    else:
        base = control.ss2tf(control.ss(phi, gamma_late, c, 0.0, ts))
    num, den = (np.atleast_1d(np.squeeze(x)) for x in control.tfdata(base))
    num = np.trim_zeros(num, "f") if np.any(num) else np.zeros(1)
    den = np.concatenate((den, np.zeros(d)))  # times z^-d
    return control.tf(num, den, ts)


def _pid_polynomial(gains: Gains, ts: float) -> np.ndarray:
    """N_C of C(z) = N_C / (z^2 - z), eq. (29): the coefficients of z^2, z, 1."""
    kd_ts = gains.kd / ts
    return np.array([gains.kp + kd_ts, gains.ki * ts - gains.kp - 2.0 * kd_ts, kd_ts])


def _controller_polynomials(gains: Gains, ts: float) -> tuple[np.ndarray, np.ndarray]:
    """C(z)'s numerator and denominator: N_C over z (z - 1)."""
    if gains.ki == 0.0:
        # Without an integral N_C has the root z = 1 too; cancelled here, or it would stay
        # in the closed loop as a pole on the unit circle that no input reaches.
        return np.array([gains.kp + gains.kd / ts, -gains.kd / ts]), np.array([1.0, 0.0])
    return _pid_polynomial(gains, ts), np.array([1.0, -1.0, 0.0])


def closed_loop(
    form: int, gains: Gains, plant_z: control.TransferFunction, ts: float
) -> tuple[control.TransferFunction, control.TransferFunction, control.TransferFunction]:
    """(r -> y, r -> m, L = C G) of the loop in `form` around a discrete plant."""
    num_g, den_g = (np.atleast_1d(np.squeeze(x)) for x in control.tfdata(plant_z))
    num_c, den_c = _controller_polynomials(gains, ts)
    char = np.polyadd(np.polymul(den_c, den_g), np.polymul(num_c, num_g))
    if form == FORM_POSITIONAL:
        ref_num = num_c  # r enters through C itself
    elif form == FORM_VELOCITY:
        # C_r = K_ic T_s z / (z - 1); over C's denominator z (z - 1) it is K_ic T_s z^2
        # (and nothing without an integral: the reference then never reaches the loop).
        ref_num = np.array([gains.ki * ts, 0.0, 0.0] if gains.ki != 0.0 else [0.0])
    else:
        raise ValueError(f"PID form must be 0 or 1, got {form!r}")
    to_y = control.tf(np.polymul(ref_num, num_g), char, ts)
    to_m = control.tf(np.polymul(ref_num, den_g), char, ts)
    loop = control.tf(np.polymul(num_c, num_g), np.polymul(den_c, den_g), ts)
    return to_y, to_m, loop


def load_response(
    gains: Gains, plant_z: control.TransferFunction, ts: float
) -> control.TransferFunction:
    """d -> y for a disturbance d added to the controller's output (a load: the wind's
    yaw moment in nozzle units), G / (1 + C G), the same in either form."""
    num_g, den_g = (np.atleast_1d(np.squeeze(x)) for x in control.tfdata(plant_z))
    num_c, den_c = _controller_polynomials(gains, ts)
    char = np.polyadd(np.polymul(den_c, den_g), np.polymul(num_c, num_g))
    return control.tf(np.polymul(den_c, num_g), char, ts)


def _margins(loop: control.TransferFunction) -> tuple[float, float, float]:
    """Gain margin [dB] (the smallest factor up or down that destabilises), phase margin
    [deg] and the sensitivity peak Ms, the inverse of the stability margin: L's nearest
    distance to -1 on the unit circle."""
    with warnings.catch_warnings(), np.errstate(divide="ignore", invalid="ignore"):
        # A loop of high order (the dead time's samples) makes python-control check its
        # polynomial answer on a frequency grid, and say so each time; the loop's poles
        # at z = 1 make its evaluation there divide by zero, which it handles.
        warnings.simplefilter("ignore", UserWarning)
        gm, pm, sm, *_ = control.stability_margins(loop)
    gm_db = 20.0 * math.log10(gm) if gm > 0 and math.isfinite(gm) else math.inf
    if not math.isfinite(pm):
        pm = math.inf
    ms = 1.0 / sm if sm > 0 and math.isfinite(sm) else math.inf
    # A gain margin below 1 is how far the gain may fall: as robust as its inverse rising.
    return abs(gm_db), float(pm), float(ms)


def response(system: control.TransferFunction, u: np.ndarray) -> np.ndarray:
    """The output of a discrete SISO transfer function for input samples `u`, from rest.

    `scipy.signal.lfilter` on its coefficients: the same samples as python-control's
    forced_response, which steps a state-space model in Python and costs a hundred times
    more in the design's search.
    """
    num, den = (np.atleast_1d(np.squeeze(x)) for x in control.tfdata(system))
    num = np.concatenate((np.zeros(den.size - num.size), num))
    return np.asarray(signal.lfilter(num, den, u), dtype=float)


def _windowed_rate(output: np.ndarray, ts: float) -> float:
    """The fastest change of `output` over RATE_WINDOW_S, per second.

    A one-sample kick (the D term at the corner of a ramp) is taken up by the
    command's slew limiter within a few samples; a rate sustained over the window
    is what would leave the loop rate-limited, unlike the linear design.
    """
    lag = max(1, round(RATE_WINDOW_S / ts))
    if output.size <= lag:
        return 0.0
    return float(np.max(np.abs(output[lag:] - output[:-lag])) / (lag * ts))


def predict(
    form: int,
    gains: Gains,
    plant: Plant,
    ts: float,
    targets: Targets,
    duration_s: float,
    plant_z: control.TransferFunction | None = None,
    margins: bool = True,
) -> Prediction:
    """The loop's figures; overshoot and settling for the reference as the loop gets it.

    That is the step of `targets.reference_step` ramped at `targets.reference_slew`
    (the heading loop ramps its setpoint at HDG_SP_SLEW), scaled to a unit step;
    with no slew limit it is the plain step response. `y` and `m` are the plain
    unit step responses, the paper's testbed figures. With `margins` False the
    margins (the dearest figures, some 17 ms a loop) are left NaN.
    """
    if plant_z is None:
        plant_z = discrete_plant(plant, ts)
    to_y, to_m, loop = closed_loop(form, gains, plant_z, ts)
    poles = tuple(complex(p) for p in control.poles(to_y))
    stable = all(abs(p) < 1.0 - 1e-9 for p in poles)
    t = np.arange(round(duration_s / ts) + 1) * ts
    step = np.ones(t.size)
    y, m = response(to_y, step), response(to_m, step)
    if math.isfinite(targets.reference_slew):
        reference = np.minimum(targets.reference_slew * t / targets.reference_step, 1.0)
        y_ref, m_ref = response(to_y, reference), response(to_m, reference)
    else:
        y_ref, m_ref = y, m
    load_error = 0.0
    if targets.load_step:
        load = targets.load_step * response(load_response(gains, plant_z, ts), step)
        load_error = float(np.max(np.abs(load))) if stable else math.inf
    overshoot = settling = rise = peak = peak_time = math.inf
    gm_db = pm = -math.inf
    ms = math.inf
    # step_info needs a response that settles inside the window; anything else is unsettled.
    if stable and np.all(np.isfinite(y_ref)) and abs(y_ref[-1] - 1.0) < SETTLING_BAND:
        info = control.step_info(y_ref, t, SettlingTimeThreshold=SETTLING_BAND)
        overshoot, settling = float(info["Overshoot"]), float(info["SettlingTime"])
        rise, peak, peak_time = (
            float(info["RiseTime"]),
            float(info["Peak"]),
            float(info["PeakTime"]),
        )
        gm_db = pm = ms = math.nan
    output = targets.reference_step * m_ref
    prediction = Prediction(
        label=plant.label,
        overshoot_pct=overshoot,
        settling_time_s=settling,
        rise_time_s=rise,
        peak=peak,
        peak_time_s=peak_time,
        poles=poles,
        stable=stable,
        gain_margin_db=gm_db,
        phase_margin_deg=pm,
        output_peak=float(np.max(np.abs(output))),
        load_error_peak=load_error,
        sensitivity_peak=ms,
        output_rate_peak=_windowed_rate(output, ts),
        t_s=t,
        y=y,
        m=m,
    )
    if margins and math.isnan(prediction.gain_margin_db):
        gm_db, pm, ms = _margins(loop)
        prediction = dataclasses.replace(
            prediction, gain_margin_db=gm_db, phase_margin_deg=pm, sensitivity_peak=ms
        )
    return prediction


def simc_gains(plant: Plant, tau_c_s: float, ti_factor: float, td_factor: float = 1.0) -> Gains:
    """SIMC gains (module docstring, rule 1) for one tau_c and integral and derivative factor."""
    k, tc, tau = plant.gain, plant.time_constant_s, plant.dead_time_s
    if plant.integrating:
        kc = 1.0 / (k * (tau_c_s + tau))
        ti = ti_factor * (tau_c_s + tau)
        td = td_factor * tc
        return Gains(kc * (1.0 + td / ti), kc / ti, kc * td)
    kc = tc / (k * (tau_c_s + tau))
    ti = min(tc, ti_factor * (tau_c_s + tau))
    return Gains(kc, kc / ti, 0.0)


class StepCheck(Protocol):
    """A step through the autopilot's own loop, limits and all (autopilot.tuning.loop_sim)."""

    @property
    def overshoot_pct_max(self) -> float: ...

    def __call__(self, gains: Gains) -> Any: ...  # a StepRun: overshoot_pct, settling_time_s

    def at(self, plant: Plant) -> StepCheck: ...  # the same step on another plant


@dataclass
class _Candidate:
    tau_c: float
    ti_factor: float
    td_factor: float
    gains: Gains
    predictions: list[Prediction]
    runs: list[list[Any]]  # the step checks' StepRuns, per plant
    problems: list[str]

    @property
    def score(self) -> float:
        """What the rule minimises, on the design plant: the first step check's settling,
        else the reference step's."""
        if self.runs and self.runs[0]:
            return float(self.runs[0][0].settling_time_s)
        return self.predictions[0].settling_time_s if self.predictions else math.inf


def design_loop(
    plants: Sequence[Plant],
    form: int,
    ts: float,
    targets: Targets,
    steps: Sequence[StepCheck] = (),
) -> LoopDesign:
    """The rule of the module docstring; plants[0] is the design plant."""
    design_plant = plants[0]
    slowest = max(p.time_constant_s + p.dead_time_s for p in plants)
    duration = max(4.0 * targets.settling_s_max, 20.0 * slowest, 10.0)
    discrete = [discrete_plant(p, ts) for p in plants]
    checks = [[check.at(p) for check in steps] for p in plants]

    def evaluate(c: _Candidate, margins: bool) -> None:
        """Fill in the candidate's figures; the other plants only if the design plant admits it."""
        c.predictions, c.problems = [], targets.gain_violations(c.gains)
        for plant, plant_z in zip(plants, discrete, strict=True):
            if c.problems:
                break
            prediction = predict(form, c.gains, plant, ts, targets, duration, plant_z, margins)
            c.predictions.append(prediction)
            c.problems += prediction.violations(targets, nominal=len(c.predictions) == 1)

    def run_steps(c: _Candidate, plant_checks: list[StepCheck]) -> None:
        runs = []
        for check in plant_checks:
            if c.problems:
                break
            run = check(c.gains)
            runs.append(run)
            if run.overshoot_pct > check.overshoot_pct_max:
                c.problems.append(
                    f"{run.label}: overshoot {run.overshoot_pct:.1f} % > "
                    f"{check.overshoot_pct_max:g} %"
                )
        c.runs.append(runs)

    passing: list[_Candidate] = []
    fallback: _Candidate | None = None
    fastest = math.inf  # the fastest passing candidate's score so far
    derivative = TD_FACTORS if design_plant.integrating else (1.0,)
    lo = max(ts, 0.25 * design_plant.dead_time_s)
    for tau_c, ti_factor, td_factor in itertools.product(
        np.geomspace(lo, TAU_C_MAX_S, TAU_C_GRID_POINTS),
        TI_FACTORS[form, design_plant.integrating],
        derivative,
    ):
        gains = simc_gains(design_plant, float(tau_c), ti_factor, td_factor)
        c = _Candidate(float(tau_c), ti_factor, td_factor, gains, [], [], [])
        evaluate(c, margins=False)  # the margins, dearest, only for the few that get that far
        if steps and not c.problems:
            run_steps(c, checks[0])
            # On the other plants (for their overshoot) only when it may still come near
            # the fastest on the design plant.
            for plant_checks in checks[1:]:
                # (Not with a load target: a stiffer, slower candidate may be the one chosen.)
                slow = c.score > fastest * (1.0 + NEAR_OPTIMAL) + ts and not targets.load_step
                if c.problems or slow:
                    break
                run_steps(c, plant_checks)
            if len(c.runs) < len(plants) and not c.problems:
                continue  # pruned: too slow to matter
        if not c.problems:
            passing.append(c)
            fastest = min(fastest, c.score)
        elif fallback is None or len(c.problems) < len(fallback.problems):
            fallback = c
    reasons: list[str] = []
    stiff = [c for c in passing if _load_error(c) <= targets.load_error_max * (1.0 + 1e-9)]
    if targets.gentlest:
        chosen = _gentlest(stiff, lambda c: evaluate(c, margins=True), targets)
    else:
        chosen = _choose(stiff, lambda c: evaluate(c, margins=True), ts)
    if chosen is None and passing and len(stiff) < len(passing):
        # No admissible gains hold the load: the stiffest admissible ones, said as such.
        chosen = _stiffest(passing, lambda c: evaluate(c, margins=True))
        if chosen is not None:
            reasons.append(
                f"a load step of {targets.load_step:g} leaves an error of "
                f"{_load_error(chosen):.3g} > {targets.load_error_max:.3g} at best: the other "
                "targets allow no stiffer loop"
            )
    if chosen is None:
        assert fallback is not None
        chosen = fallback
        reasons = list(fallback.problems)
        chosen.runs = [[check(chosen.gains) for check in plant_checks] for plant_checks in checks]
    # The chosen gains' figures in full, margins included, on every plant.
    predictions = [
        predict(form, chosen.gains, p, ts, targets, duration, discrete[i])
        for i, p in enumerate(plants)
    ]
    settling = predictions[0].settling_time_s
    if not reasons and settling > targets.settling_s_max:
        reasons.append(
            f"settling {settling:.2f} s > {targets.settling_s_max:g} s at best: the plant "
            "or the limits allow no faster admissible loop"
        )
    return LoopDesign(
        form=form,
        ts=ts,
        gains=chosen.gains,
        tau_c_s=chosen.tau_c,
        ti_factor=chosen.ti_factor,
        td_factor=chosen.td_factor,
        targets=targets,
        design=predictions[0],
        others=tuple(predictions[1:]),
        met=not reasons,
        admissible=chosen is not fallback,
        reasons=tuple(reasons),
        steps=tuple(chosen.runs[0]) if chosen.runs else (),
        other_steps=tuple(tuple(runs) for runs in chosen.runs[1:]),
    )


def _load_error(c: _Candidate) -> float:
    """The candidate's largest error after the load step, over the plants it was run on."""
    return max((p.load_error_peak for p in c.predictions), default=math.inf)


def _stiffest(
    passing: list[_Candidate], with_margins: Callable[[_Candidate], None]
) -> _Candidate | None:
    """The admissible candidate with the smallest load error (then the gentlest)."""
    for c in sorted(passing, key=lambda c: (round(_load_error(c), 6), -c.tau_c, c.gains.kp)):
        with_margins(c)
        if not c.problems:
            return c
    return None


def _gentlest(
    passing: list[_Candidate], with_margins: Callable[[_Candidate], None], targets: Targets
) -> _Candidate | None:
    """The gentlest (largest tau_c) admissible candidate that settles within the target;
    the fastest admissible one when none does."""
    for c in sorted(passing, key=lambda c: (-c.tau_c, c.gains.kp)):
        if c.score <= targets.settling_s_max:
            with_margins(c)
            if not c.problems:
                return c
    return _choose(passing, with_margins, 0.0)


def _choose(
    passing: list[_Candidate], with_margins: Callable[[_Candidate], None], ts: float
) -> _Candidate | None:
    """The gentlest (largest tau_c) admissible candidate within NEAR_OPTIMAL of the fastest.

    Past a point a saturated large step hardly gets faster while the gains keep growing
    (and with them the noise they pass and what the model leaves out): of candidates
    that all but tie, the one asking least of the model is the better one.
    """
    fastest = None
    for c in sorted(passing, key=lambda c: c.score):
        with_margins(c)
        if not c.problems:
            fastest = c.score
            break
    if fastest is None:
        return None
    near = [c for c in passing if c.score <= fastest * (1.0 + NEAR_OPTIMAL) + ts]
    for c in sorted(near, key=lambda c: (-c.tau_c, c.gains.kp)):
        with_margins(c)
        if not c.problems:
            return c
    return None
