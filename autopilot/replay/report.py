"""`--report DIR`: a log's plots as PNGs, its summary as JSON, and one HTML page of both.

DIR/summary.json holds replay's summary keys plus the report's own (what was
drawn and what was not, and why; the mission; the log's own estimate against
the ground truth and against its GPS when the log carries them).
DIR/report.html is self-contained: the PNGs are embedded in it, so it can be
mailed or attached to an issue as one file; the PNGs sit next to it as well.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from autopilot.mode_numbers import MODE_NAMES
from autopilot.replay.load import LoadedLog, load
from autopilot.replay.page import html_page
from autopilot.replay.plots import PLOTS, Marks, ReportData, position_error_m
from autopilot.replay.reader import LogError
from autopilot.replay.series import REPORT_TYPES, LogSeries, Series, extract
from autopilot.replay.setpoints import heading_setpoint, speed_setpoint, wrap_deg
from drivers.errors import JetpilotError

MERGE_MARKS = 0.01  # mode changes closer than this share of the log make one mark
PROGRESS_AFTER_S = 2.0  # a progress bar shows only when a step takes longer than this
HTML_NAME = "report.html"
SUMMARY_NAME = "summary.json"


class ReportError(JetpilotError):
    """The report cannot be written (a file where DIR should be, no permission)."""


@dataclass(frozen=True)
class Report:
    directory: Path
    summary: dict[str, Any]
    plots: dict[str, Path]
    skipped: dict[str, str]

    @property
    def html(self) -> Path:
        return self.directory / HTML_NAME


def write_report(log_path: str | Path, directory: str | Path) -> Report:
    """Read the log, draw what it holds into `directory` (made if missing)."""
    size = Path(log_path).stat().st_size if Path(log_path).is_file() else 0
    with _bar(size, "reading", "B") as bar:
        log = load(log_path, REPORT_TYPES, progress=lambda done: bar.update(done - bar.n))
    directory = Path(directory)  # made once the log has proved readable
    try:
        directory.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        why = exc.strerror or exc
        raise ReportError(f"{directory}: cannot make the report folder ({why})") from None
    data = report_data(log)
    plots: dict[str, Path] = {}
    skipped: dict[str, str] = {}
    with _bar(len(PLOTS), "plotting", "plot") as bar:
        for name, draw in PLOTS.items():
            drawn = draw(data)
            if isinstance(drawn, str):
                skipped[name] = drawn
            else:
                path = directory / f"{name}.png"
                _write(path, drawn.savefig)
                plots[name] = path
            bar.update(1)
    summary = log.summary() | _report_summary(data, directory, plots, skipped) | _rerun(log)
    _write(directory / SUMMARY_NAME, lambda p: p.write_text(json.dumps(summary, indent=2) + "\n"))
    page = html_page(
        summary,
        {name: path.read_bytes() for name, path in plots.items()},
        skipped,
        _event_rows(data),
    )
    _write(directory / HTML_NAME, lambda p: p.write_text(page, encoding="utf-8"))
    return Report(directory, summary, plots, skipped)


def report_data(log: LoadedLog) -> ReportData:
    """What the plots draw, from a log loaded with REPORT_TYPES decoded."""
    ls = extract(log.index, log.origins, log.timeline, log.vehicle)
    # Ours: the vehicle commands a simulator's jets (a foreign log's vehicle drives servos).
    ours = ls.get("HIL_ACTUATOR_CONTROLS") is not None
    return ReportData(
        series=ls,
        timeline=log.timeline,
        marks=_marks(log, ls),
        speed_setpoint=speed_setpoint(ls, log.vehicle, log.timeline, ours),
        heading_setpoint=heading_setpoint(ls, log.vehicle, log.timeline, ours),
        foreign=not ours,
    )


def _rerun(log: LoadedLog) -> dict[str, Any]:
    """The re-run's comparisons (our estimate against the log's, the truth's, the GPS's)
    when the log has sensor messages to re-run; said when it has none."""
    from autopilot.replay.whatif import rerun  # the vehicle: only when there is a log

    try:
        return rerun(log, quiet=True)
    except LogError as exc:
        return {"rerun": {"not_rerun": str(exc)}}


def _bar(total: int, desc: str, unit: str) -> tqdm[Any]:
    # disable=None: no bar unless stderr is a terminal (scripts and CI see none).
    return tqdm(
        total=total,
        desc=desc,
        unit=unit,
        unit_scale=unit == "B",
        delay=PROGRESS_AFTER_S,
        leave=False,
        disable=None,
    )


def _write(path: Path, writer: Callable[[Path], object]) -> None:
    try:
        writer(path)
    except OSError as exc:
        raise ReportError(f"{path}: cannot be written ({exc.strerror or exc})") from None


def _marks(log: LoadedLog, ls: LogSeries) -> Marks:
    t = log.timeline.t_s
    modes: list[tuple[float, str]] = []
    close_s = MERGE_MARKS * log.timeline.duration_s
    for change in log.vehicle.modes:
        name = MODE_NAMES.get(change.custom_mode, f"mode {change.custom_mode}")
        label = f"{name} armed" if change.armed else name
        at = float(t[change.record])
        if modes and at - modes[-1][0] < close_s:
            modes[-1] = (modes[-1][0], label)  # changes in a row: one mark, the state after
        else:
            modes.append((at, label))
    reached: list[tuple[float, int]] = []
    items = ls.get("MISSION_ITEM_REACHED")
    if items is not None:
        for ts, seq in zip(items.t_s, items["seq"], strict=True):
            if not reached or reached[-1][1] != int(seq):
                reached.append((float(ts), int(seq)))
    texts = [(float(t[e.record]), e.severity, e.text) for e in log.vehicle.events]
    return Marks(modes, reached, texts)


def _event_rows(data: ReportData) -> list[tuple[float, str, str]]:
    rows = [(t, "mode", text) for t, text in data.marks.modes]
    rows += [(t, "waypoint", f"reached waypoint {seq}") for t, seq in data.marks.reached]
    rows += [(t, f"severity {sev}", text) for t, sev, text in data.marks.texts]
    return sorted(rows, key=lambda row: row[0])


def _report_summary(
    data: ReportData, directory: Path, plots: dict[str, Path], skipped: dict[str, str]
) -> dict[str, Any]:
    ls = data.series
    reached = sorted({seq for _t, seq in data.marks.reached if seq in ls.mission_seqs})
    estimate = ls.get("GLOBAL_POSITION_INT")
    truth = ls.get("HIL_STATE_QUATERNION") or ls.get("SIMSTATE")
    gps = ls.get("GPS_RAW_INT") or ls.get("HIL_GPS")
    return {
        "ours": not data.foreign,
        "origin": None
        if ls.origin is None
        else {
            "lat_deg": ls.origin[0],
            "lon_deg": ls.origin[1],
            "from": ls.origin_from,
        },
        "distance_m": _distance_m(estimate),
        "mission": {
            "waypoints_total": len(ls.mission_seqs),
            "waypoints_reached": len(reached),
            "reached_at_s": {str(seq): round(t, 2) for t, seq in data.marks.reached},
        },
        "setpoints": {
            "speed": None if data.speed_setpoint is None else data.speed_setpoint.label,
            "heading": None if data.heading_setpoint is None else data.heading_setpoint.label,
        },
        "log_estimate_vs_truth": _versus(estimate, ls.get("ATTITUDE"), truth),
        "gps_vs_log_estimate": _gps_versus(gps, estimate),
        "plots": {name: path.name for name, path in plots.items()},
        "plots_skipped": skipped,
        "report": str(directory / HTML_NAME),
    }


def _distance_m(estimate: Series | None) -> float | None:
    if estimate is None or not estimate.has("north_m"):
        return None
    ok = np.isfinite(estimate["north_m"])
    steps = np.hypot(np.diff(estimate["north_m"][ok]), np.diff(estimate["east_m"][ok]))
    return round(float(steps.sum()), 2)


def _versus(
    estimate: Series | None, attitude: Series | None, truth: Series | None
) -> dict[str, Any] | None:
    """The log's own estimate against the ground truth (SIMSTATE, HIL_STATE_QUATERNION)."""
    if estimate is None or truth is None or not truth.has("north_m") or not estimate.has("north_m"):
        return None
    err = position_error_m(estimate, truth)
    ok = np.isfinite(err)
    out: dict[str, Any] = {
        "position_rms_m": _rms(err[ok]),
        "heading_rms_deg": None,
        "samples": int(ok.sum()),
        "truth": truth.name,
    }
    if attitude is not None and truth.has("heading_deg"):
        good = np.isfinite(truth["heading_deg"])
        unwrapped = np.unwrap(np.radians(truth["heading_deg"][good]))
        truth_at = np.degrees(np.interp(attitude.t_s, truth.t_s[good], unwrapped))
        diff = wrap_deg(attitude["heading_deg"] - truth_at)
        out["heading_rms_deg"] = _rms(diff[np.isfinite(diff)])
    return out


def _gps_versus(gps: Series | None, estimate: Series | None) -> dict[str, Any] | None:
    """The GPS fixes against the log's own estimate at the same times (how far EKF is from GPS)."""
    if gps is None or estimate is None or not gps.has("north_m") or not estimate.has("north_m"):
        return None
    err = position_error_m(gps, estimate)
    err = err[np.isfinite(err)]
    if not len(err):
        return None
    return {
        "position_rms_m": _rms(err),
        "position_median_m": round(float(np.median(err)), 3),
        "samples": len(err),
    }


def _rms(values: np.ndarray) -> float | None:
    if not len(values):
        return None
    value = float(np.sqrt(np.mean(np.square(values))))
    return round(value, 4) if math.isfinite(value) else None
