"""The heading dynamics: a first-order Nomoto model with a dead time, per speed.

    r' = (K delta(t - tau) - r) / T,     psi' = r

with delta the nozzle command (fraction of full angle), r the yaw rate. The
jet's steering authority is its thrust, which grows with RPM, and the hull's
yaw damping grows with speed, so K and T change with speed: the data are cut
into speed bins (SPEED_BIN_MPS wide, centred on its multiples), a model is
fitted in every bin that holds enough data; between the usable bins K and T
are interpolated, and the weighted least-squares lines K(u), T(u) through them
(constant from a single bin) are the schedule reported.

Only samples with the bucket up (astern the nozzle's effect reverses), with
the boat making way (a jet at rest has no authority) and with the autopilot
engaged are used. The yaw rate is the gyro's (or the estimator's, from a log
without raw sensors); its bias is the model's offset c, so r' = (K delta + c - r)/T.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from autopilot.tuning.first_order import FirstOrderFit, FirstOrderModel, fit_first_order
from autopilot.tuning.quality import FitIssue, excitation_issues, fit_issues
from autopilot.tuning.series import CHUNK_S, Series, held_out_split, runs
from autopilot.tuning.stats import ParameterEstimate

SPEED_BIN_MPS = 0.5
MIN_SPEED_MPS = 0.3  # below this the jet has hardly any authority, and the model none
BUCKET_UP = 0.05
MIN_BIN_S = 20.0  # data a speed bin needs to be fitted (fit plus held out)
MIN_SEGMENT_S = 3.0  # shorter stretches inside a bin are left out
MIN_NOZZLE_STD = 0.05
MAX_DEAD_TIME_S = 1.0
NOZZLE_LIMITS = (-1.0, 1.0)


@dataclass(frozen=True)
class SpeedBinFit:
    """The Nomoto model fitted in one speed bin, and whether it may be used."""

    speed_mps: float  # the mean measured speed of the bin's samples
    fit: FirstOrderFit | None  # None when there were too few samples to fit
    issues: tuple[FitIssue, ...]

    @property
    def usable(self) -> bool:
        return self.fit is not None and not self.issues


@dataclass(frozen=True)
class Line:
    """value(u) = a + b u, with 1-sigma uncertainties of a and b."""

    a: float
    b: float
    a_std: float
    b_std: float

    def __call__(self, u: float) -> float:
        return self.a + self.b * u


@dataclass(frozen=True)
class HeadingModel:
    """Every speed bin's fit and the speed schedule through the usable ones."""

    bins: tuple[SpeedBinFit, ...]
    gain: Line | None  # K(u) [rad/s per unit nozzle]
    time_constant: Line | None  # T(u) [s]
    dead_time_s: float  # the bins' weighted mean
    issues: tuple[FitIssue, ...] = field(default=())  # why nothing is usable, when not

    @property
    def usable(self) -> bool:
        return self.gain is not None

    @property
    def usable_bins(self) -> tuple[SpeedBinFit, ...]:
        return tuple(b for b in self.bins if b.usable)

    @property
    def speed_range_mps(self) -> tuple[float, float]:
        speeds = [b.speed_mps for b in self.usable_bins]
        return min(speeds), max(speeds)

    def at(self, speed_mps: float) -> FirstOrderModel:
        """The Nomoto model at a speed: the usable bins' K and T interpolated piecewise
        linearly, clamped to the identified range (K may grow faster than linearly with
        speed, so the straight-line schedule is for the report, not for this)."""
        usable = [b for b in self.usable_bins if b.fit is not None]
        if not usable:
            raise ValueError("no usable heading model")
        speeds = [b.speed_mps for b in usable]
        models = [b.fit.model for b in usable if b.fit is not None]
        gain = float(np.interp(speed_mps, speeds, [m.gain for m in models]))
        tc = float(np.interp(speed_mps, speeds, [m.time_constant_s for m in models]))
        return FirstOrderModel(gain, tc, self.dead_time_s, 0.0)


def _line(speeds: list[float], values: list[ParameterEstimate]) -> Line:
    """The weighted least-squares line through (speed, value); a constant from one point."""
    x = np.array(speeds)
    y = np.array([v.value for v in values])
    sigma = np.array([v.std if math.isfinite(v.std) and v.std > 0 else 1.0 for v in values])
    if x.size == 1 or np.ptp(x) < 1e-6:
        w = 1.0 / sigma**2
        mean = float(np.sum(w * y) / np.sum(w))
        return Line(mean, 0.0, float(1.0 / math.sqrt(np.sum(w))), 0.0)
    coef, cov = np.polyfit(x, y, 1, w=1.0 / sigma, cov="unscaled")
    return Line(
        float(coef[1]), float(coef[0]), float(math.sqrt(cov[1, 1])), float(math.sqrt(cov[0, 0]))
    )


def heading_mask(series: Series) -> np.ndarray:
    return np.asarray(
        series.engaged
        & (series.bucket <= BUCKET_UP)
        & np.isfinite(series.yaw_rate_radps)
        & np.isfinite(series.speed_mps)
        & (series.speed_mps >= MIN_SPEED_MPS)
    )


def identify_heading(series: Series, speed_bin_mps: float = SPEED_BIN_MPS) -> HeadingModel:
    """Fit the Nomoto model in every speed bin with enough data; schedule K and T on speed."""
    h = series.ts
    mask = heading_mask(series)
    centre = np.where(mask, np.round(series.speed_mps / speed_bin_mps) * speed_bin_mps, np.nan)
    min_segment = round(MIN_SEGMENT_S / h)
    bins = []
    for c in sorted(set(centre[np.isfinite(centre)].tolist())):
        segments = runs(mask & (centre == c), min_segment)
        count = sum(len(s) for s in segments)
        if count * h < MIN_BIN_S:
            continue
        bins.append(_fit_bin(series, segments, h))
    issues: tuple[FitIssue, ...] = ()
    usable = [b for b in bins if b.usable]
    if not bins:
        seconds = float(np.sum(mask)) * h
        issues = (
            FitIssue(
                "too_few_samples",
                f"too few samples: {seconds:.0f} s of engaged, bucket-up data above "
                f"{MIN_SPEED_MPS:g} m/s, no speed bin with {MIN_BIN_S:g} s",
            ),
        )
    elif not usable:
        issues = tuple(issue for b in bins for issue in b.issues)
    if not usable:
        return HeadingModel(tuple(bins), None, None, math.nan, issues)
    fits = [b.fit for b in usable if b.fit is not None]
    speeds = [b.speed_mps for b in usable]
    gain = _line(speeds, [f.gain for f in fits])
    time_constant = _line(speeds, [f.time_constant for f in fits])
    dead = _line(speeds, [f.dead_time for f in fits])
    return HeadingModel(tuple(bins), gain, time_constant, max(dead.a, 0.0))


def _fit_bin(series: Series, segments: list, h: float) -> SpeedBinFit:
    samples = np.concatenate([np.arange(s.start, s.stop) for s in segments])
    speed = float(np.mean(series.speed_mps[samples]))
    nozzle, rate = series.nozzle, series.yaw_rate_radps
    issues = excitation_issues("nozzle", nozzle[samples], MIN_NOZZLE_STD, NOZZLE_LIMITS)
    if any(i.kind == "no_excitation" for i in issues):
        return SpeedBinFit(speed, None, tuple(issues))
    fit_segments, held = held_out_split(segments, round(CHUNK_S / h))
    fit = fit_first_order(nozzle, rate, fit_segments, held, h, MAX_DEAD_TIME_S)
    held_samples = np.concatenate([rate[s.start : s.stop] for s in held])
    issues += fit_issues(
        "yaw rate",
        held_samples,
        fit.vaf_held_out_pct,
        fit.residual_std,
        fit.residual_lag1,
        {"K": fit.gain, "T": fit.time_constant},
        fit.dead_time,
        fit.model.time_constant_s,
    )
    return SpeedBinFit(speed, fit, tuple(issues))
