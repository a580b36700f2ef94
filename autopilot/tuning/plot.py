"""The tuning's figure: the models against the held-out data, the designed loops' responses."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from autopilot.tuning.design import LoopDesign
from autopilot.tuning.first_order import initial_value
from autopilot.tuning.proposal import Proposal
from autopilot.tuning.series import Series

COLOURS = ("tab:blue", "tab:orange", "tab:green", "tab:red", "tab:purple", "tab:brown")


def plot(proposal: Proposal, series: Series, path: str | Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 2, figsize=(13, 12))
    _heading_fits(axes[0, 0], proposal, series)
    _speed_fit(axes[0, 1], proposal, series)
    for row, (name, design) in enumerate(
        (("Heading", proposal.heading), ("Speed", proposal.speed)), start=1
    ):
        if design is not None:
            _steps(axes[row, 0], name, design)
            _poles(axes[row, 1], name, design)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _heading_fits(ax: Any, proposal: Proposal, series: Series) -> None:
    t0, h = float(series.t_s[0]), series.ts
    measured_label: str | None = "measured"
    for b, colour in zip(proposal.heading_model.bins, COLOURS, strict=False):
        if b.fit is None:
            continue
        label: str | None = f"{b.speed_mps:.1f} m/s: VAF {b.fit.vaf_held_out_pct:.1f} %"
        for segment in b.fit.held_out:
            t = series.t_s[segment.start : segment.stop] - t0
            y0 = initial_value(series.yaw_rate_radps, segment)
            predicted = b.fit.model.simulate(series.nozzle, segment, h, y0)
            measured = series.yaw_rate_radps[segment.start : segment.stop]
            ax.plot(t, np.degrees(measured), "k-", lw=0.6, label=measured_label)
            ax.plot(t, np.degrees(predicted), "-", color=colour, lw=1.2, label=label)
            measured_label = label = None
    ax.set(
        title="Yaw rate on held-out data: Nomoto model against measured",
        xlabel="t [s]",
        ylabel="yaw rate [deg/s]",
    )
    _finish(ax)


def _speed_fit(ax: Any, proposal: Proposal, series: Series) -> None:
    t0 = float(series.t_s[0])
    sm = proposal.speed_model
    if sm.chosen:
        for k, segment in enumerate(sm.held_out):
            t = series.t_s[segment.start : segment.stop] - t0
            measured = series.speed_mps[segment.start : segment.stop]
            label = f"{sm.chosen}: VAF {sm.vaf_held_out_pct:.1f} %" if k == 0 else None
            ax.plot(t, measured, "k-", lw=0.6, label="measured" if k == 0 else None)
            ax.plot(t, sm.predicted(series, segment), "-", color=COLOURS[0], lw=1.2, label=label)
    ax.set(
        title="Speed on held-out data: model against measured",
        xlabel="t [s]",
        ylabel="speed [m/s]",
    )
    _finish(ax)


def _steps(ax: Any, name: str, design: LoopDesign) -> None:
    for p, colour in zip((design.design, *design.others), COLOURS, strict=False):
        ax.plot(p.t_s, p.y, color=colour, label=f"{p.label}, discrete loop")
    for run, style in zip(design.steps, ("k--", "k:"), strict=False):
        step = run.heading_rad[-1] if run.heading_rad.size else 1.0
        ax.plot(run.t_s, run.heading_rad / step, style, label=run.label)
    settling = design.design.settling_time_s
    ax.set_xlim(0, max(3 * settling, 5.0) if math.isfinite(settling) else None)
    g = design.gains
    ax.set(
        title=f"{name}: predicted unit step, K_pc {g.kp:.3g}, K_ic {g.ki:.3g}, K_dc {g.kd:.3g}",
        xlabel="t [s]",
        ylabel="output / step",
    )
    _finish(ax)


def _poles(ax: Any, name: str, design: LoopDesign) -> None:
    circle = np.linspace(0.0, 2.0 * np.pi, 3601)
    ax.plot(np.cos(circle), np.sin(circle), "k-", lw=0.8, label="unit circle")
    predictions = (design.design, *design.others)
    every = np.concatenate([np.array(p.poles) for p in predictions])
    for p, colour in zip(predictions, COLOURS, strict=False):
        poles = np.array(p.poles)
        ax.plot(
            poles.real,
            poles.imag,
            "x",
            color=colour,
            label=f"{p.label}: PM {p.phase_margin_deg:.0f} deg, GM {p.gain_margin_db:.1f} dB",
        )
    # The slow poles crowd near z = 1: show where they are, against the circle's arc.
    reach = max(0.1, float(np.max(np.abs(every.imag))) + 0.05)
    ax.set_xlim(min(float(np.min(every.real)) - 0.05, 1.0 - 2.0 * reach), 1.02)
    ax.set_ylim(-reach, reach)
    ax.set(title=f"{name}: closed-loop poles in the z-plane", xlabel="Re z", ylabel="Im z")
    _finish(ax)


def _finish(ax: Any) -> None:
    ax.grid(True)
    handles, _ = ax.get_legend_handles_labels()
    if handles:
        ax.legend(loc="best", fontsize=8)
