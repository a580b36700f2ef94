"""A first-order lag with a dead time, fitted by output error: y' = (K u(t - tau) + c - y) / T.

Both loops' plants have this shape around an operating point: the heading's
Nomoto model (u the nozzle, y the yaw rate, c a gyro bias or a steady yaw
moment) and the speed's model around cruise (u the throttle, y the speed, c
the speed at zero throttle of the line through the operating point).

Discretisation is exact for the recorded input: the commands are held between
samples (a zero-order hold), so with the dead time tau = d h + eps (d whole
samples of h, 0 <= eps < h) the input over one step is u[n-d-1] for eps and
u[n-d] for the rest, and

    y[n+1] = a y[n] + b0 u[n-d] + b1 u[n-d-1] + (1 - a) c,
    a = exp(-h/T), b0 = K (1 - exp(-(h-eps)/T)), b1 = K exp(-(h-eps)/T) (1 - exp(-eps/T)).

b0 + b1 = K (1 - a) for every eps, and the step is continuous in tau, so a
gradient method can move tau between samples. The recursion is one
`scipy.signal.lfilter` per segment.

Output error, not equation error: the model is simulated over each segment
from the measured initial value and compared with the measurement, so white
measurement noise does not bias the estimates, even on closed-loop data (the
input is recorded, and noise now only changes inputs later). The dead time
makes the cost non-convex, so it is first searched on a grid DEAD_TIME_GRID_S
apart (K, T and c fitted by `scipy.optimize.least_squares` at each) and then
refined together with the others from the best grid point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import optimize, signal

from autopilot.tuning.series import FloatArray, Segment
from autopilot.tuning.stats import ParameterEstimate, estimates_from_jacobian, vaf_pct

INITIAL_SAMPLES = 3  # the measured initial value of a segment: the median of its first samples
MAX_TIME_CONSTANT_S = 60.0
DEAD_TIME_GRID_S = 0.1  # the dead time's first search, before the joint refinement


@dataclass(frozen=True)
class FirstOrderModel:
    """y' = (K u(t - tau) + c - y) / T."""

    gain: float  # K: output per unit input, in steady state
    time_constant_s: float  # T
    dead_time_s: float  # tau
    offset: float  # c: the steady output at zero input

    def simulate(self, u: FloatArray, segment: Segment, h: float, y0: float) -> FloatArray:
        """The model's output over `segment` from y0, driven by `u` (with its history before)."""
        return _simulate(
            self.gain, self.time_constant_s, self.dead_time_s, self.offset, u, segment, h, y0
        )


@dataclass(frozen=True)
class FirstOrderFit:
    model: FirstOrderModel
    gain: ParameterEstimate
    time_constant: ParameterEstimate
    dead_time: ParameterEstimate
    offset: ParameterEstimate
    vaf_fit_pct: float  # on the samples fitted
    vaf_held_out_pct: float  # on the samples held out: the figure that counts
    residual_std: float  # on the held-out samples
    residual_lag1: float  # their autocorrelation at one sample: ~0 white noise, ~1 misfit
    samples_fit: int
    samples_held_out: int
    fit_segments: tuple[Segment, ...] = ()
    held_out: tuple[Segment, ...] = ()


def _simulate(
    k: float,
    tc: float,
    tau: float,
    c: float,
    u: FloatArray,
    segment: Segment,
    h: float,
    y0: float,
) -> FloatArray:
    d = math.floor(tau / h + 1e-9)
    eps = max(0.0, tau - d * h)
    a = math.exp(-h / tc)
    late = math.exp(-(h - eps) / tc)
    b0 = k * (1.0 - late)
    b1 = k * late * (1.0 - math.exp(-eps / tc))
    index = np.arange(segment.start, segment.stop)
    # Before the recording began the input is taken as its first value.
    x = b0 * u[np.maximum(index - d, 0)] + b1 * u[np.maximum(index - d - 1, 0)]
    forced = signal.lfilter([0.0, 1.0], [1.0, -a], x)
    n = np.arange(len(segment))
    return np.asarray(a**n * (y0 - c) + c + forced)


def initial_value(y: FloatArray, segment: Segment) -> float:
    return float(np.median(y[segment.start : segment.start + INITIAL_SAMPLES]))


def _residuals(
    params: FloatArray, u: FloatArray, y: FloatArray, segments: list[Segment], h: float
) -> FloatArray:
    k, tc, tau, c = params
    parts = [
        y[s.start : s.stop] - _simulate(k, tc, tau, c, u, s, h, initial_value(y, s))
        for s in segments
    ]
    return np.concatenate(parts)


def _arx_guess(
    u: FloatArray, y: FloatArray, segments: list[Segment], d: int, h: float
) -> tuple[float, float, float]:
    """K, T, c from the equation-error regression y[n+1] = a y[n] + b u[n-d] + e: a start."""
    rows, targets = [], []
    for s in segments:
        n = np.arange(s.start, s.stop - 1)
        rows.append(np.column_stack((y[n], u[np.maximum(n - d, 0)], np.ones(n.size))))
        targets.append(y[n + 1])
    coef, *_ = np.linalg.lstsq(np.vstack(rows), np.concatenate(targets), rcond=None)
    a, b, e = (float(v) for v in coef)
    if not 0.0 < a < 1.0:
        a = math.exp(-h / 1.0)
    return b / (1.0 - a), -h / math.log(a), e / (1.0 - a)


def fit_first_order(
    u: FloatArray,
    y: FloatArray,
    fit_segments: list[Segment],
    held_out: list[Segment],
    h: float,
    max_dead_time_s: float = 1.0,
) -> FirstOrderFit:
    """Fit K, T, tau and c on `fit_segments`; score them on `held_out` (VAF)."""
    best: optimize.OptimizeResult | None = None
    t_min = 0.25 * h
    # The grid needs only to land near the optimum: the refinement moves tau continuously.
    stride = max(1, round(DEAD_TIME_GRID_S / h))
    for d in range(0, round(max_dead_time_s / h) + 1, stride):
        k0, t0, c0 = _arx_guess(u, y, fit_segments, d, h)
        t0 = min(max(t0, t_min * 2), MAX_TIME_CONSTANT_S / 2)
        tau = d * h

        def fixed_tau(p: FloatArray, tau: float = tau) -> FloatArray:
            return _residuals(np.array([p[0], p[1], tau, p[2]]), u, y, fit_segments, h)

        trial = optimize.least_squares(
            fixed_tau,
            np.array([k0, t0, c0]),
            bounds=([-np.inf, t_min, -np.inf], [np.inf, MAX_TIME_CONSTANT_S, np.inf]),
            x_scale="jac",
        )
        trial.tau = tau
        if best is None or trial.cost < best.cost:
            best = trial
    assert best is not None
    k0, t0, c0 = best.x
    start = np.array([k0, t0, min(best.tau + 0.25 * h, max_dead_time_s), c0])
    result = optimize.least_squares(
        _residuals,
        start,
        args=(u, y, fit_segments, h),
        bounds=(
            [-np.inf, t_min, 0.0, -np.inf],
            [np.inf, MAX_TIME_CONSTANT_S, max_dead_time_s, np.inf],
        ),
        x_scale="jac",
    )
    if result.cost > best.cost:  # the refinement must not lose the grid's optimum
        result = optimize.least_squares(
            _residuals,
            np.array([k0, t0, best.tau, c0]),
            args=(u, y, fit_segments, h),
            bounds=(
                [-np.inf, t_min, 0.0, -np.inf],
                [np.inf, MAX_TIME_CONSTANT_S, max_dead_time_s, np.inf],
            ),
            x_scale="jac",
        )
    k, tc, tau, c = (float(v) for v in result.x)
    gain, time_constant, dead_time, offset = estimates_from_jacobian(
        result.x, result.jac, result.fun
    )
    model = FirstOrderModel(k, tc, tau, c)
    measured_fit = np.concatenate([y[s.start : s.stop] for s in fit_segments])
    held_residual = _residuals(result.x, u, y, held_out, h)
    measured_held = np.concatenate([y[s.start : s.stop] for s in held_out])
    return FirstOrderFit(
        model=model,
        gain=gain,
        time_constant=time_constant,
        dead_time=dead_time,
        offset=offset,
        vaf_fit_pct=vaf_pct(measured_fit, result.fun),
        vaf_held_out_pct=vaf_pct(measured_held, held_residual),
        residual_std=float(np.std(held_residual)),
        residual_lag1=lag1(held_residual),
        samples_fit=int(measured_fit.size),
        samples_held_out=int(measured_held.size),
        fit_segments=tuple(fit_segments),
        held_out=tuple(held_out),
    )


def lag1(x: FloatArray) -> float:
    """The autocorrelation of `x` at one sample."""
    x = x - np.mean(x)
    denominator = float(np.dot(x, x))
    return float(np.dot(x[1:], x[:-1]) / denominator) if denominator > 0.0 else 0.0
