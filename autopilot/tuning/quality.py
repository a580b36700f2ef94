"""Whether a fit may be used: the checks, and the reason when it may not.

A fit that fails any check is reported with the reasons and never used for a
design. The reasons are data (`FitIssue.kind`), each with a line for a user:

- "no_excitation": the input hardly moved, or the output stayed within its
  noise, or a parameter is poorly determined (its 95 % interval wider than
  MAX_RELATIVE_CI of its value) while the residual is white: the manoeuvre did
  not show the dynamics;
- "saturation": the input sat at a limit for more than MAX_SATURATED of the
  time, so the data show the limit, not the plant;
- "noise": the held-out VAF is below MIN_VAF_PCT and what is left over is
  white (lag-1 autocorrelation below WHITE_LAG1): noise drowns the response;
- "misfit": the held-out VAF is below MIN_VAF_PCT, or a parameter is poorly
  determined, and what is left over is structured: waves, current, or dynamics
  the model does not have;
- "too_few_samples": not enough data to fit and to hold out.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autopilot.tuning.series import FloatArray
from autopilot.tuning.stats import ParameterEstimate

MIN_VAF_PCT = 80.0
# A parameter known to a third is good enough for a design whose gain margin is at least
# 6 dB (a factor of two): the design's robustness covers the rest.
MAX_RELATIVE_CI = 1.0 / 3.0
# The dead time's 95 % half-width may be this, or MAX_RELATIVE_CI of the lag tau + T.
MAX_DEAD_TIME_CI_S = 0.1
MAX_SATURATED = 0.5
WHITE_LAG1 = 0.5
SATURATION_MARGIN = 0.01  # within this of a limit counts as at the limit
OUTPUT_OVER_NOISE = 3.0  # the output's spread must exceed this many noise deviations


@dataclass(frozen=True)
class FitIssue:
    kind: str  # one of the kinds in the module docstring
    text: str  # one line for a user


def excitation_issues(
    input_name: str,
    u: FloatArray,
    min_input_std: float,
    limits: tuple[float, float],
) -> list[FitIssue]:
    """The input must move, and not sit at a limit most of the time."""
    issues = []
    spread = float(np.std(u)) if u.size else 0.0
    if spread < min_input_std:
        issues.append(
            FitIssue(
                "no_excitation",
                f"too little excitation: the {input_name} varied by {spread:.3g} (std), "
                f"at least {min_input_std:g} is needed",
            )
        )
    lo, hi = limits
    margin = SATURATION_MARGIN * (hi - lo)
    at_limit = float(np.mean((u <= lo + margin) | (u >= hi - margin))) if u.size else 0.0
    if at_limit > MAX_SATURATED:
        issues.append(
            FitIssue(
                "saturation",
                f"saturation: the {input_name} sat at its limit {100 * at_limit:.0f} % of the "
                f"time (at most {100 * MAX_SATURATED:.0f} %)",
            )
        )
    return issues


def fit_issues(
    output_name: str,
    y_held_out: FloatArray,
    vaf_held_out_pct: float,
    residual_std: float,
    residual_lag1: float,
    estimates: dict[str, ParameterEstimate],
    dead_time: ParameterEstimate | None = None,
    time_constant_s: float = 0.0,
) -> list[FitIssue]:
    """The held-out fit must account for the output, and its parameters must be determined."""
    issues = []
    spread = float(np.std(y_held_out)) if y_held_out.size else 0.0
    if spread < OUTPUT_OVER_NOISE * residual_std and vaf_held_out_pct < MIN_VAF_PCT:
        issues.append(
            FitIssue(
                "no_excitation",
                f"too little excitation: the {output_name} spread ({spread:.3g}) is within "
                f"{OUTPUT_OVER_NOISE:g}x the noise ({residual_std:.3g})",
            )
        )
    elif vaf_held_out_pct < MIN_VAF_PCT:
        if residual_lag1 < WHITE_LAG1:
            issues.append(
                FitIssue(
                    "noise",
                    f"too much noise: VAF {vaf_held_out_pct:.1f} % on held-out data (at least "
                    f"{MIN_VAF_PCT:g} %), the rest white noise of std {residual_std:.3g}",
                )
            )
        else:
            issues.append(
                FitIssue(
                    "misfit",
                    f"the model does not fit: VAF {vaf_held_out_pct:.1f} % on held-out data "
                    f"(at least {MIN_VAF_PCT:g} %), the rest structured (lag-1 "
                    f"autocorrelation {residual_lag1:.2f}): disturbances or unmodelled dynamics",
                )
            )
    # A wide interval is the data's fault when what is left over is noise; when it is
    # structured, the model misses part of the dynamics (and the intervals say so too).
    if residual_lag1 < WHITE_LAG1:
        kind, why = "no_excitation", "too little excitation"
    else:
        kind, why = "misfit", "the model misses part of the dynamics"
    for name, estimate in estimates.items():
        if estimate.relative_half_width95 > MAX_RELATIVE_CI:
            lo, hi = estimate.ci95
            issues.append(
                FitIssue(
                    kind,
                    f"{why}: {name} = {estimate.value:.3g} is poorly determined (95 % interval "
                    f"{lo:.3g} .. {hi:.3g}, wider than +-{100 * MAX_RELATIVE_CI:.0f} %)",
                )
            )
    # The dead time matters to a loop in proportion to the plant's whole lag tau + T.
    lag = dead_time.value + time_constant_s if dead_time is not None else 0.0
    if dead_time is not None and dead_time.half_width95 > max(
        MAX_DEAD_TIME_CI_S, MAX_RELATIVE_CI * lag
    ):
        issues.append(
            FitIssue(
                kind,
                f"{why}: the dead time {dead_time.value:.3g} s is poorly determined "
                f"(+-{dead_time.half_width95:.3g} s)",
            )
        )
    return issues
