"""The speed dynamics from throttle steps: two models, and the better one by a stated rule.

- "first_order": a first-order lag with a dead time around the cruise point,
  u' = (K thr(t - tau) + c - u) / T (autopilot.tuning.first_order);
- "quadratic": the physics of appendix A, thrust growing with RPM^2 against a
  drag growing with speed^2, u' = alpha n(t - tau)^2 - beta u |u|, with n the
  measured RPM in thousands when the log has it, else the throttle.

The rule: the model with the higher VAF on the held-out data wins; within
TIE_VAF_PCT points the first-order model wins, being the simpler one and the
one the design uses as it is. The quadratic model is linearised at the cruise
speed u0 for the design: T = 1 / (2 beta u0), and d(u_steady)/dn = u0 / n0
with n0 = u0 sqrt(beta / alpha), times dn/dthr from the throttle-to-RPM line
when n is the RPM.

Samples are those with the bucket up, the autopilot engaged and the boat on a
steady course (|yaw rate| below MAX_TURN_RADPS): a turn's drag is not the
speed model's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize

from autopilot.tuning.first_order import (
    FirstOrderFit,
    FirstOrderModel,
    fit_first_order,
    initial_value,
    lag1,
)
from autopilot.tuning.quality import FitIssue, excitation_issues, fit_issues
from autopilot.tuning.series import CHUNK_S, FloatArray, Segment, Series, held_out_split, runs
from autopilot.tuning.stats import ParameterEstimate, estimates_from_jacobian, vaf_pct

BUCKET_UP = 0.05
MAX_TURN_RADPS = 0.05  # about 3 deg/s
MIN_SEGMENT_S = 5.0
MIN_DATA_S = 20.0
MIN_THROTTLE_STD = 0.03
MAX_DEAD_TIME_S = 1.0
THROTTLE_LIMITS = (0.0, 1.0)
RPM_UNIT = 1000.0  # the quadratic model's n is RPM / RPM_UNIT
TIE_VAF_PCT = 1.0


@dataclass(frozen=True)
class QuadraticFit:
    """u' = alpha n(t - tau)^2 - beta u |u|."""

    alpha: ParameterEstimate
    beta: ParameterEstimate
    dead_time_s: float  # on the grid of whole samples
    input_is_rpm: bool
    vaf_fit_pct: float
    vaf_held_out_pct: float
    residual_std: float
    residual_lag1: float
    held_out: tuple[Segment, ...] = ()

    def simulate(self, n: FloatArray, segment: Segment, h: float, y0: float) -> FloatArray:
        d = round(self.dead_time_s / h)
        return _simulate_quadratic(self.alpha.value, self.beta.value, d, n, segment, h, y0)

    def steady_input(self, speed_mps: float) -> float:
        """n at which the drag at `speed_mps` balances the thrust."""
        return speed_mps * math.sqrt(self.beta.value / self.alpha.value)


@dataclass(frozen=True)
class SpeedModel:
    """Both candidates, the one the rule chose, and whether it may be used."""

    first_order: FirstOrderFit | None
    quadratic: QuadraticFit | None
    chosen: str  # "first_order", "quadratic" or "" when none is usable
    criterion: str
    rpm_line: tuple[float, float] | None  # (rpm per unit throttle, rpm at zero throttle)
    speed_range_mps: tuple[float, float]
    issues: tuple[FitIssue, ...] = field(default=())

    @property
    def usable(self) -> bool:
        return bool(self.chosen) and not self.issues

    @property
    def vaf_held_out_pct(self) -> float:
        if self.chosen == "quadratic" and self.quadratic is not None:
            return self.quadratic.vaf_held_out_pct
        return self.first_order.vaf_held_out_pct if self.first_order is not None else math.nan

    def predicted(self, series: Series, segment: Segment) -> FloatArray:
        """The chosen model's speed over `segment`, from the measured initial speed."""
        y0 = initial_value(series.speed_mps, segment)
        if self.chosen == "quadratic" and self.quadratic is not None:
            n = model_input(series, self.quadratic.input_is_rpm)
            return self.quadratic.simulate(n, segment, series.ts, y0)
        if self.first_order is None:
            raise ValueError("no speed model")
        return self.first_order.model.simulate(series.throttle, segment, series.ts, y0)

    @property
    def held_out(self) -> tuple[Segment, ...]:
        if self.chosen == "quadratic" and self.quadratic is not None:
            return self.quadratic.held_out
        return self.first_order.held_out if self.first_order is not None else ()

    def linear_at(self, speed_mps: float) -> FirstOrderModel:
        """The chosen model as a first-order lag from throttle at `speed_mps`."""
        if self.chosen == "quadratic" and self.quadratic is not None:
            q = self.quadratic
            n0 = q.steady_input(speed_mps)
            per_n = speed_mps / n0
            per_throttle = per_n * (
                self.rpm_line[0] / RPM_UNIT if q.input_is_rpm and self.rpm_line is not None else 1.0
            )
            tc = 1.0 / (2.0 * q.beta.value * speed_mps)
            return FirstOrderModel(per_throttle, tc, q.dead_time_s, 0.0)
        if self.first_order is None:
            raise ValueError("no speed model")
        return self.first_order.model

    def cruise_throttle(self, speed_mps: float) -> float:
        """The throttle that holds `speed_mps` in steady state (the feed-forward)."""
        if self.chosen == "quadratic" and self.quadratic is not None:
            n0 = self.quadratic.steady_input(speed_mps)
            if self.quadratic.input_is_rpm and self.rpm_line is not None:
                slope, at_zero = self.rpm_line
                return (n0 * RPM_UNIT - at_zero) / slope
            return n0
        if self.first_order is None:
            raise ValueError("no speed model")
        model = self.first_order.model
        return (speed_mps - model.offset) / model.gain


def model_input(series: Series, rpm: bool) -> FloatArray:
    """The quadratic model's n: RPM in thousands, or the throttle."""
    return np.nan_to_num(series.rpm, nan=0.0) / RPM_UNIT if rpm else series.throttle


def speed_mask(series: Series) -> np.ndarray:
    steady = np.abs(np.nan_to_num(series.yaw_rate_radps, nan=np.inf)) <= MAX_TURN_RADPS
    return np.asarray(
        series.engaged & (series.bucket <= BUCKET_UP) & np.isfinite(series.speed_mps) & steady
    )


def rpm_line(series: Series) -> tuple[float, float] | None:
    """rpm = slope * throttle + at_zero, by least squares over the engaged samples."""
    ok = series.engaged & np.isfinite(series.rpm)
    if np.sum(ok) < 10 or np.ptp(series.throttle[ok]) < 0.05:
        return None
    slope, at_zero = np.polyfit(series.throttle[ok], series.rpm[ok], 1)
    return float(slope), float(at_zero)


def identify_speed(series: Series) -> SpeedModel:
    h = series.ts
    mask = speed_mask(series)
    segments = runs(mask, round(MIN_SEGMENT_S / h))
    count = sum(len(s) for s in segments)
    line = rpm_line(series)
    if count * h < MIN_DATA_S:
        issue = FitIssue(
            "too_few_samples",
            f"too few samples: {count * h:.0f} s on a steady course with the bucket up "
            f"(at least {MIN_DATA_S:g} s in stretches of {MIN_SEGMENT_S:g} s)",
        )
        return SpeedModel(None, None, "", "", line, (math.nan, math.nan), (issue,))
    samples = np.concatenate([np.arange(s.start, s.stop) for s in segments])
    speeds = series.speed_mps[samples]
    speed_range = (float(np.min(speeds)), float(np.max(speeds)))
    throttle, speed = series.throttle, series.speed_mps
    excitation = excitation_issues("throttle", throttle[samples], MIN_THROTTLE_STD, THROTTLE_LIMITS)
    if any(i.kind == "no_excitation" for i in excitation):
        return SpeedModel(None, None, "", "", line, speed_range, tuple(excitation))
    fit_segments, held = held_out_split(segments, round(CHUNK_S / h))
    linear = fit_first_order(throttle, speed, fit_segments, held, h, MAX_DEAD_TIME_S)
    use_rpm = series.has_rpm and bool(np.all(np.isfinite(series.rpm[samples])))
    n = model_input(series, use_rpm)
    quadratic = fit_quadratic(n, speed, fit_segments, held, h, use_rpm, linear)
    if quadratic is not None and quadratic.vaf_held_out_pct > linear.vaf_held_out_pct + TIE_VAF_PCT:
        chosen = "quadratic"
    else:
        chosen = "first_order"
    criterion = (
        f"held-out VAF: first-order {linear.vaf_held_out_pct:.1f} %, quadratic "
        + (f"{quadratic.vaf_held_out_pct:.1f} %" if quadratic else "not fitted")
        + f"; the higher wins, within {TIE_VAF_PCT:g} point the first-order"
    )
    held_speed = np.concatenate([speed[s.start : s.stop] for s in held])
    if chosen == "quadratic" and quadratic is not None:
        issues = fit_issues(
            "speed",
            held_speed,
            quadratic.vaf_held_out_pct,
            quadratic.residual_std,
            quadratic.residual_lag1,
            {"alpha": quadratic.alpha, "beta": quadratic.beta},
        )
    else:
        issues = fit_issues(
            "speed",
            held_speed,
            linear.vaf_held_out_pct,
            linear.residual_std,
            linear.residual_lag1,
            {"K": linear.gain, "T": linear.time_constant},
            linear.dead_time,
            linear.model.time_constant_s,
        )
    return SpeedModel(
        linear, quadratic, chosen, criterion, line, speed_range, tuple(excitation + issues)
    )


def _simulate_quadratic(
    alpha: float, beta: float, d: int, n: FloatArray, segment: Segment, h: float, y0: float
) -> FloatArray:
    """Heun's method on the grid, the input held over each step (its ZOH)."""
    index = np.arange(segment.start, segment.stop)
    thrust = (alpha * n[np.maximum(index - d, 0)] ** 2).tolist()
    out = np.empty(len(segment))
    u = y0
    for i, push in enumerate(thrust):
        out[i] = u
        k1 = push - beta * u * abs(u)
        guess = u + h * k1
        u = u + 0.5 * h * (k1 + push - beta * guess * abs(guess))
    return out


def _quadratic_residuals(
    params: FloatArray, d: int, n: FloatArray, y: FloatArray, segments: list[Segment], h: float
) -> FloatArray:
    alpha, beta = params
    return np.concatenate(
        [
            y[s.start : s.stop] - _simulate_quadratic(alpha, beta, d, n, s, h, initial_value(y, s))
            for s in segments
        ]
    )


def fit_quadratic(
    n: FloatArray,
    y: FloatArray,
    fit_segments: list[Segment],
    held_out: list[Segment],
    h: float,
    input_is_rpm: bool,
    linear: FirstOrderFit,
) -> QuadraticFit | None:
    """Fit alpha and beta, the dead time taken from the first-order fit's (whole samples)."""
    samples = np.concatenate([np.arange(s.start, s.stop) for s in fit_segments])
    moving = samples[(n[samples] > 1e-3) & (y[samples] > 0.1)]
    if moving.size < 10:
        return None
    ratio = float(np.median(y[moving] ** 2 / n[moving] ** 2))  # alpha / beta in steady state
    u_typical = float(np.median(y[moving]))
    beta0 = 1.0 / (2.0 * max(linear.model.time_constant_s, h) * u_typical)
    d = round(linear.model.dead_time_s / h)
    result = optimize.least_squares(
        _quadratic_residuals,
        np.array([beta0 * ratio, beta0]),
        args=(d, n, y, fit_segments, h),
        bounds=([1e-9, 1e-9], [np.inf, np.inf]),
        x_scale="jac",
    )
    alpha, beta = estimates_from_jacobian(result.x, result.jac, result.fun)
    measured_fit = np.concatenate([y[s.start : s.stop] for s in fit_segments])
    held = _quadratic_residuals(result.x, d, n, y, held_out, h)
    measured_held = np.concatenate([y[s.start : s.stop] for s in held_out])
    return QuadraticFit(
        alpha=alpha,
        beta=beta,
        dead_time_s=d * h,
        input_is_rpm=input_is_rpm,
        vaf_fit_pct=vaf_pct(measured_fit, result.fun),
        vaf_held_out_pct=vaf_pct(measured_held, held),
        residual_std=float(np.std(held)),
        residual_lag1=lag1(held),
        held_out=tuple(held_out),
    )
