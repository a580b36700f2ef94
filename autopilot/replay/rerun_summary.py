"""A re-run's figures: its outputs against the logged ones, its estimate against the log's.

The keys of CONTRACT.md's replay JSON (`outputs_max_abs_diff`,
`estimator_vs_log`, `estimator_vs_truth`, `log_estimate_vs_truth`) and more:
the raw GPS against the log's estimate and the truth by the same method
(autopilot/replay/tracks.py), so a reader sees whether our estimate is closer to
the log's than the GPS it was fed, and what was assumed to re-run the log.
"""

from __future__ import annotations

from typing import Any

from autopilot.replay.load import LoadedLog
from autopilot.replay.rerun import RerunResult, finite_or_none
from autopilot.replay.setup import Setup
from autopilot.replay.tracks import (
    Path2D,
    at_common_times,
    headings,
    positions,
    track_path,
    versus,
)
from drivers.geo import LocalFrame

OPEN_LOOP = (
    "open loop: the same inputs as logged, so the boat moved as it did then; with these "
    "commands it would have moved differently (--refly flies it)"
)


def comparisons(result: RerunResult) -> dict[str, Any]:
    refs = result.references
    frame = result.track.origin or _first_frame(result)
    if frame is None:
        return {k: None for k in _KEYS}
    ours = track_path(result.track) if len(result.track.t_usec) > 1 else None
    log_pos = _pos(refs.log_position, frame)
    log_hdg = headings(refs.log_heading) if len(refs.log_heading) else None
    truth_pos = _pos(refs.truth_position, frame)
    truth_hdg = headings(refs.truth_heading) if len(refs.truth_heading) else None
    gps = _pos(refs.gps, frame) or _pos(refs.sim_gps, frame)
    # Every figure against one reference on the same instants (autopilot/replay/tracks.py).
    at_log = None if log_pos is None else at_common_times(log_pos, ours, gps)
    at_truth = None if truth_pos is None else at_common_times(truth_pos, ours, gps, log_pos)
    out: dict[str, Any] = {
        "estimator_vs_log": versus(at_log, ours, log_hdg, ours),
        "estimator_vs_truth": versus(at_truth, ours, truth_hdg, ours),
        "log_estimate_vs_truth": versus(at_truth, log_pos, truth_hdg, log_hdg),
        "gps_vs_log": versus(at_log, gps),
        "gps_vs_truth": versus(at_truth, gps),
        # Ours wherever it had an estimate (dead reckoning through a GPS gap included).
        "estimator_vs_log_every_instant": versus(log_pos, ours),
    }
    if refs.log_excluded:
        out["log_estimate_not_its_filter"] = refs.log_excluded
    if refs.truth_from:
        for key in ("estimator_vs_truth", "log_estimate_vs_truth", "gps_vs_truth"):
            if out[key] is not None:
                out[key]["truth"] = refs.truth_from
    return out


_KEYS = ("estimator_vs_log", "estimator_vs_truth", "log_estimate_vs_truth", "gps_vs_log",
         "gps_vs_truth")  # fmt: skip


def _pos(series: Any, frame: LocalFrame) -> Path2D | None:
    return positions(series, frame) if len(series) > 1 else None


def _first_frame(result: RerunResult) -> LocalFrame | None:
    for series in (result.references.log_position, result.references.gps,
                   result.references.truth_position):  # fmt: skip
        if len(series):
            return LocalFrame(series.a[0], series.b[0])
    return None


def rerun_summary(
    log: LoadedLog,
    setup: Setup,
    result: RerunResult,
    what_if: RerunResult | None = None,
    changes: dict[str, float] | None = None,
) -> dict[str, Any]:
    feed = result.feed
    outputs = result.outputs
    log_s = log.timeline.duration_s
    summary: dict[str, Any] = {
        "outputs_max_abs_diff": finite_or_none(outputs.max_abs_diff(), 9),
        **comparisons(result),
        "rerun": {
            "feed": feed.kind,
            "records_told_apart": feed.how,
            "imu": feed.imu_message or "HIL_SENSOR",
            "gps": feed.gps_message or "HIL_GPS",
            "started_from": setup.source,
            "assumed": list(setup.assumptions),
            "frames": result.frames,
            "sample_batches": result.batches,
            "control_ticks": result.ticks,
            "ground_station_messages": result.station_messages,
            "answers_compared": len(outputs.t_usec),
            "answer_time_mismatches": outputs.time_mismatches,
            "answers_without_frame": outputs.unpaired,
            "outputs_by_channel": outputs.by_channel(),
            "estimate_points": len(result.track.t_usec),
            "wall_time_s": round(result.wall_time_s, 3),
            "log_seconds_per_wall_second": round(log_s / result.wall_time_s, 1)
            if result.wall_time_s > 0
            else None,
            "counters": result.counters,
            "said": [f"[{t / 1e6:9.3f} s] {text}" for t, text in result.said[:50]],
        },
    }
    if what_if is not None:
        summary["what_if"] = {
            "changes": changes or {},
            "note": OPEN_LOOP,
            "commands_vs_logged": what_if.outputs.by_channel(),
            "outputs_max_abs_diff": finite_or_none(what_if.outputs.max_abs_diff(), 9),
            "answers_compared": len(what_if.outputs.t_usec),
            "estimator_vs_log": comparisons(what_if)["estimator_vs_log"],
        }
    return summary


def print_rerun(summary: dict[str, Any]) -> None:
    rerun = summary["rerun"]
    print(
        f"re-run ({rerun['feed']}: {rerun['imu']}, {rerun['gps']}) from {rerun['started_from']}: "
        f"{rerun['frames'] or rerun['sample_batches']} {'frames' if rerun['frames'] else 'batches'}"
        f", {rerun['control_ticks']} control ticks, {rerun['ground_station_messages']} ground "
        f"station messages in {rerun['wall_time_s']:.2f} s"
    )
    for line in rerun["assumed"]:
        print(f"  assumed: {line}")
    diff = summary["outputs_max_abs_diff"]
    if diff is None:
        print("  outputs: the log has none of ours (HIL_ACTUATOR_CONTROLS) to compare")
    else:
        verdict = "exactly as logged" if diff == 0 else f"differ by up to {diff:g}"
        print(f"  outputs: {rerun['answers_compared']} answers, {verdict}")
    for key in _KEYS:
        figures = summary.get(key)
        if figures is None:
            continue
        heading = figures.get("heading_rms_deg")
        print(
            f"  {key:22} position RMS {figures['position_rms_m']} m (median "
            f"{figures['position_median_m']} m), "
            + (f"heading RMS {heading} deg, " if heading is not None else "")
            + f"{figures['samples']} samples"
        )
    what_if = summary.get("what_if")
    if what_if is not None:
        changes = ", ".join(f"{k}={v:g}" for k, v in what_if["changes"].items())
        print(f"what if {changes}: {what_if['note']}")
        for channel, figures in what_if["commands_vs_logged"].items():
            print(
                f"  {channel:8} differs from the logged command by up to "
                f"{figures['max_abs']:g} (RMS {figures['rms']:g})"
            )
