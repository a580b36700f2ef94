"""A Proposal as JSON and as lines for a terminal, the gains as parameter assignments."""

from __future__ import annotations

import math
from typing import Any

from autopilot.control.pid import FORM_VELOCITY
from autopilot.tuning.design import LoopDesign, Prediction
from autopilot.tuning.first_order import FirstOrderFit
from autopilot.tuning.heading import HeadingModel
from autopilot.tuning.proposal import Proposal
from autopilot.tuning.speed import QuadraticFit, SpeedModel
from autopilot.tuning.stats import ParameterEstimate

PARAM_ORDER = (
    "HDG_KP",
    "HDG_KI",
    "HDG_KD",
    "HDG_FORM",
    "SPD_KP",
    "SPD_KI",
    "SPD_KD",
    "SPD_FORM",
    "CRUISE_THROTTLE",
)


def _num(x: float, digits: int = 4) -> float | None:
    """A float for JSON: rounded, None for inf and NaN (JSON has neither)."""
    return round(float(x), digits) if math.isfinite(x) else None


def _estimate(e: ParameterEstimate, digits: int = 4) -> dict[str, Any]:
    lo, hi = e.ci95
    return {"value": _num(e.value, digits), "ci95": [_num(lo, digits), _num(hi, digits)]}


def _first_order(fit: FirstOrderFit) -> dict[str, Any]:
    return {
        "K": _estimate(fit.gain),
        "T_s": _estimate(fit.time_constant),
        "dead_time_s": _estimate(fit.dead_time),
        "offset": _estimate(fit.offset, 5),
        "vaf_fit_pct": _num(fit.vaf_fit_pct, 2),
        "vaf_held_out_pct": _num(fit.vaf_held_out_pct, 2),
        "samples_fit": fit.samples_fit,
        "samples_held_out": fit.samples_held_out,
    }


def _quadratic(fit: QuadraticFit) -> dict[str, Any]:
    return {
        "alpha": _estimate(fit.alpha, 6),
        "beta": _estimate(fit.beta, 5),
        "dead_time_s": _num(fit.dead_time_s),
        "input": "rpm/1000" if fit.input_is_rpm else "throttle",
        "vaf_fit_pct": _num(fit.vaf_fit_pct, 2),
        "vaf_held_out_pct": _num(fit.vaf_held_out_pct, 2),
    }


def heading_json(model: HeadingModel) -> dict[str, Any]:
    bins = []
    for b in model.bins:
        entry: dict[str, Any] = {"speed_mps": _num(b.speed_mps, 3), "usable": b.usable}
        if b.fit is not None:
            entry |= _first_order(b.fit)
        entry["reasons"] = [i.text for i in b.issues]
        bins.append(entry)
    out: dict[str, Any] = {
        "model": "r' = (K nozzle(t - dead_time) + offset - r) / T",
        "usable": model.usable,
        "bins": bins,
        "reasons": [i.text for i in model.issues],
    }
    if model.gain is not None and model.time_constant is not None:
        out["schedule"] = {
            "K": {"at_0": _num(model.gain.a), "per_mps": _num(model.gain.b)},
            "T_s": {"at_0": _num(model.time_constant.a), "per_mps": _num(model.time_constant.b)},
            "dead_time_s": _num(model.dead_time_s),
            "speed_range_mps": [_num(v, 3) for v in model.speed_range_mps],
        }
    return out


def speed_json(model: SpeedModel) -> dict[str, Any]:
    return {
        "chosen": model.chosen or None,
        "criterion": model.criterion,
        "usable": model.usable,
        "first_order": None if model.first_order is None else _first_order(model.first_order),
        "quadratic": None if model.quadratic is None else _quadratic(model.quadratic),
        "rpm_per_throttle": None if model.rpm_line is None else _num(model.rpm_line[0], 1),
        "speed_range_mps": [_num(v, 3) for v in model.speed_range_mps],
        "reasons": [i.text for i in model.issues],
    }


def _prediction(p: Prediction) -> dict[str, Any]:
    return {
        "plant": p.label,
        "overshoot_pct": _num(p.overshoot_pct, 2),
        "settling_time_s": _num(p.settling_time_s, 3),
        "rise_time_s": _num(p.rise_time_s, 3),
        "stable": p.stable,
        "poles": [[_num(z.real, 6), _num(z.imag, 6)] for z in p.poles],
        "gain_margin_db": _num(p.gain_margin_db, 2),
        "phase_margin_deg": _num(p.phase_margin_deg, 1),
        "output_peak": _num(p.output_peak, 3),
        "output_rate_peak": _num(p.output_rate_peak, 3),
        "sensitivity_peak": _num(p.sensitivity_peak, 3),
        "load_error_peak": _num(p.load_error_peak, 5),
    }


def design_json(d: LoopDesign) -> dict[str, Any]:
    t = d.targets
    out: dict[str, Any] = {
        "form": "velocity" if d.form == FORM_VELOCITY else "positional",
        "ts": d.ts,
        "kp": _num(d.gains.kp, 5),
        "ki": _num(d.gains.ki, 5),
        "kd": _num(d.gains.kd, 5),
        "rule": {
            "tau_c_s": _num(d.tau_c_s, 3),
            "ti_factor": _num(d.ti_factor, 2),
            "td_factor": _num(d.td_factor, 2),
        },
        "targets": {
            "overshoot_pct_max": t.overshoot_pct_max,
            "settling_s_max": t.settling_s_max,
            "phase_margin_deg_min": t.phase_margin_deg_min,
            "gain_margin_db_min": t.gain_margin_db_min,
            "output_limit": _num(t.output_limit),
            "output_rate_limit": _num(t.output_rate_limit),
            "reference_step": _num(t.reference_step, 5),
            "reference_slew": _num(t.reference_slew, 5),
            "sensitivity_peak_max": _num(t.sensitivity_peak_max),
            "load_step": _num(t.load_step, 5),
            "load_error_max": _num(t.load_error_max, 5),
        },
        "met": d.met,
        "admissible": d.admissible,
        "reasons": list(d.reasons),
        "predicted": _prediction(d.design),
        "robustness": [_prediction(p) for p in d.others],
    }
    out["steps_through_loop"] = [
        {
            "step_deg": _num(math.degrees(run.heading_rad[-1]) if run.heading_rad.size else 0.0, 1),
            "overshoot_pct": _num(run.overshoot_pct, 2),
            "settling_time_s": _num(run.settling_time_s, 3),
        }
        for run in d.steps
    ]
    return out


def to_json_dict(proposal: Proposal, log: str | None = None) -> dict[str, Any]:
    s = proposal.settings
    return {
        "log": log,
        "settings": {
            "form": "velocity" if s.form == FORM_VELOCITY else "positional",
            "ctrl_ts": s.ctrl_ts,
            "design_speed_mps": s.design_speed_mps,
            "cruise_speed_mps": s.cruise_speed_mps,
        },
        "heading": heading_json(proposal.heading_model),
        "speed": speed_json(proposal.speed_model),
        "design": {
            "heading": None if proposal.heading is None else design_json(proposal.heading),
            "speed": None if proposal.speed is None else design_json(proposal.speed),
        },
        "params": {name: proposal.params[name] for name in PARAM_ORDER if name in proposal.params},
        "refused": list(proposal.refused),
        "warnings": list(proposal.warnings),
        "complete": proposal.complete,
    }


def _loop_lines(name: str, d: LoopDesign) -> list[str]:
    p = d.design
    lines = [
        f"{name} design ({'velocity' if d.form == FORM_VELOCITY else 'positional'} form, "
        f"T_s {d.ts:g} s): K_pc {d.gains.kp:.4g}, K_ic {d.gains.ki:.4g}, K_dc {d.gains.kd:.4g}"
        f" (SIMC tau_c {d.tau_c_s:.3g} s)",
        f"  predicted at {p.label}: overshoot {p.overshoot_pct:.1f} % (target <= "
        f"{d.targets.overshoot_pct_max:g}), settling {p.settling_time_s:.2f} s (target <= "
        f"{d.targets.settling_s_max:g}), phase margin {p.phase_margin_deg:.0f} deg, gain margin "
        f"{p.gain_margin_db:.1f} dB, Ms {p.sensitivity_peak:.2f}, poles |z| <= "
        f"{max(abs(z) for z in p.poles):.4f}",
    ]
    if d.targets.load_step:
        lines.append(
            f"  a load step of {d.targets.load_step:g} at the output: peak error "
            f"{p.load_error_peak:.3g} (target <= {d.targets.load_error_max:.3g})"
        )
    for run in d.steps:
        lines.append(
            f"  {run.label}: overshoot {run.overshoot_pct:.1f} %, settling "
            f"{run.settling_time_s:.2f} s"
        )
    for other in d.others:
        lines.append(
            f"  at {other.label}: overshoot {other.overshoot_pct:.1f} %, settling "
            f"{other.settling_time_s:.2f} s, phase margin {other.phase_margin_deg:.0f} deg, gain "
            f"margin {other.gain_margin_db:.1f} dB, Ms {other.sensitivity_peak:.2f}"
        )
    return lines


def text_lines(proposal: Proposal) -> list[str]:
    lines = []
    for b in proposal.heading_model.bins:
        if b.fit is None:
            lines.append(
                f"heading at {b.speed_mps:.2f} m/s: not fitted: "
                + "; ".join(i.text for i in b.issues)
            )
            continue
        f = b.fit
        state = "usable" if b.usable else "NOT USED: " + "; ".join(i.text for i in b.issues)
        lines.append(
            f"heading at {b.speed_mps:.2f} m/s: K {f.gain.value:.4g} +-{f.gain.half_width95:.2g}"
            f" rad/s, T {f.time_constant.value:.3g} +-{f.time_constant.half_width95:.2g} s, dead "
            f"time {f.dead_time.value:.3f} +-{f.dead_time.half_width95:.2g} s, VAF held out "
            f"{f.vaf_held_out_pct:.1f} % ({state})"
        )
    sm = proposal.speed_model
    if sm.chosen:
        lines.append(f"speed model: {sm.chosen} ({sm.criterion})")
        if sm.issues:
            lines.append("  NOT USED: " + "; ".join(i.text for i in sm.issues))
    for name, design in (("heading", proposal.heading), ("speed", proposal.speed)):
        if design is not None:
            lines += _loop_lines(name, design)
    lines += [f"refused: {r}" for r in proposal.refused]
    lines += [f"warning: {w}" for w in proposal.warnings]
    lines += [
        f"{name}={proposal.params[name]:g}" for name in PARAM_ORDER if name in proposal.params
    ]
    return lines
