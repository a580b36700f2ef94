"""The tuning's figure: the models against the held-out data, the designed loops' responses."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from autopilot.tuning.first_order import initial_value
from autopilot.tuning.proposal import Proposal
from autopilot.tuning.series import Series


def plot(proposal: Proposal, series: Series, path: str | Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 2, figsize=(13, 12))
    t0 = float(series.t_s[0])
    h = series.ts

    ax = axes[0, 0]
    for b in proposal.heading_model.bins:
        if b.fit is None:
            continue
        for k, segment in enumerate(b.fit.held_out):
            t = series.t_s[segment.start : segment.stop] - t0
            y0 = initial_value(series.yaw_rate_radps, segment)
            predicted = b.fit.model.simulate(series.nozzle, segment, h, y0)
            measured = series.yaw_rate_radps[segment.start : segment.stop]
            ax.plot(t, np.degrees(measured), "k-", lw=0.6, label="measured" if k == 0 else None)
            ax.plot(
                t,
                np.degrees(predicted),
                "-",
                lw=1.2,
                label=f"{b.speed_mps:.1f} m/s: VAF {b.fit.vaf_held_out_pct:.1f} %"
                if k == 0
                else None,
            )
    ax.set(
        title="Yaw rate on held-out data: Nomoto model vs measured",
        xlabel="t [s]",
        ylabel="yaw rate [deg/s]",
    )
    _finish(ax)

    ax = axes[0, 1]
    sm = proposal.speed_model
    if sm.chosen:
        for k, segment in enumerate(sm.held_out):
            t = series.t_s[segment.start : segment.stop] - t0
            ax.plot(
                t,
                series.speed_mps[segment.start : segment.stop],
                "k-",
                lw=0.6,
                label="measured" if k == 0 else None,
            )
            ax.plot(
                t,
                sm.predicted(series, segment),
                "-",
                lw=1.2,
                label=f"{sm.chosen}: VAF {sm.vaf_held_out_pct:.1f} %" if k == 0 else None,
            )
    ax.set(title="Speed on held-out data: model vs measured", xlabel="t [s]", ylabel="speed [m/s]")
    _finish(ax)

    for row, (name, design, unit) in enumerate(
        (("Heading", proposal.heading, "rad"), ("Speed", proposal.speed, "m/s")), start=1
    ):
        ax = axes[row, 0]
        if design is not None:
            for p in (design.design, *design.others):
                ax.plot(p.t_s, p.y, label=p.label)
            for run, style in zip(design.steps, ("k--", "k:"), strict=False):
                step = run.heading_rad[-1] if run.heading_rad.size else 1.0
                ax.plot(run.t_s, run.heading_rad / step, style, label=run.label)
            ax.set_xlim(
                0,
                max(3 * design.design.settling_time_s, 5.0)
                if math.isfinite(design.design.settling_time_s)
                else None,
            )
            g = design.gains
            ax.set_title(
                f"{name}: predicted unit step, K_pc {g.kp:.3g}, K_ic {g.ki:.3g}, "
                f"K_dc {g.kd:.3g} [{unit}]"
            )
        ax.set(xlabel="t [s]", ylabel="output / step")
        _finish(ax)
        ax = axes[row, 1]
        circle = np.linspace(0.0, 2.0 * np.pi, 361)
        ax.plot(np.cos(circle), np.sin(circle), "k-", lw=0.8)
        if design is not None:
            for p in (design.design, *design.others):
                poles = np.array(p.poles)
                ax.plot(
                    poles.real,
                    poles.imag,
                    "x",
                    label=f"{p.label}, PM "
                    f"{p.phase_margin_deg:.0f} deg, GM {p.gain_margin_db:.1f} dB",
                )
        ax.set_aspect("equal")
        ax.set_title(f"{name}: closed-loop poles in the z-plane")
        _finish(ax)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def _finish(ax: object) -> None:
    ax.grid(True)  # type: ignore[attr-defined]
    handles, _ = ax.get_legend_handles_labels()  # type: ignore[attr-defined]
    if handles:
        ax.legend(loc="best", fontsize=8)  # type: ignore[attr-defined]
