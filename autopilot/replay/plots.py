"""The report's figures, one function each, drawn with matplotlib's object API (no pyplot).

Every function takes the `ReportData` of one log and returns a `Figure`, or a
one-line reason when the log holds nothing it could draw: a figure never has
an empty axis. A panel whose reference is missing (a foreign log has no speed
setpoint) draws what there is and says on the panel what is not there.

Events are marked on every time axis: mode and arming changes as dashed lines,
waypoints reached as dotted green ones (labelled on the first panel),
STATUSTEXTs as ticks along the top (red for warnings and worse); the HTML page
lists their texts.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import FuncFormatter, MultipleLocator
from matplotlib.transforms import blended_transform_factory

from autopilot.replay.series import LogSeries, Series
from autopilot.replay.setpoints import Setpoint, wrap_deg
from autopilot.replay.timeline import VEHICLE, Timeline

WARNING = 4  # MAV_SEVERITY_WARNING: this and lower numbers are problems
MAX_UNWRAPPED_DEG = 450.0
_NOTE: dict[str, Any] = {"fontsize": 9, "color": "0.35", "style": "italic"}


@dataclass(frozen=True)
class Marks:
    modes: list[tuple[float, str]]  # (t_s, "AUTO armed")
    reached: list[tuple[float, int]]  # (t_s, seq)
    texts: list[tuple[float, int, str]]  # (t_s, severity, text)


@dataclass(frozen=True)
class ReportData:
    series: LogSeries
    timeline: Timeline
    marks: Marks
    speed_setpoint: Setpoint | None
    heading_setpoint: Setpoint | None
    foreign: bool  # not one of our own logs (no HIL_ACTUATOR_CONTROLS from the vehicle)


Drawing = Figure | str  # a figure, or why there is none
PLOTS: dict[str, Callable[[ReportData], Drawing]] = {}


def plot(name: str) -> Callable[[Callable[[ReportData], Drawing]], Callable[[ReportData], Drawing]]:
    def register(fn: Callable[[ReportData], Drawing]) -> Callable[[ReportData], Drawing]:
        PLOTS[name] = fn
        return fn

    return register


def _figure(panels: int, title: str) -> tuple[Figure, list[Axes]]:
    fig = Figure(figsize=(10.0, 1.2 + 2.6 * panels), dpi=100, layout="constrained")
    axes = fig.subplots(panels, 1, sharex=True, squeeze=False)[:, 0].tolist()
    fig.suptitle(title)
    for ax in axes:
        ax.grid(True, alpha=0.3)
    return fig, axes


def _time_label(data: ReportData) -> str:
    return "time (s, vehicle clock)" if data.timeline.clock == VEHICLE else "time (s)"


def _note(ax: Axes, text: str) -> None:
    """What a panel lacks, said above it (clear of the data and of the event labels)."""
    notes = ax.get_title(loc="left")
    ax.set_title(f"{notes}; {text}" if notes else text, loc="left", **_NOTE)


def _mark(ax: Axes, marks: Marks, labels: bool) -> None:
    top = blended_transform_factory(ax.transData, ax.transAxes)
    for t, text in marks.modes:
        ax.axvline(t, color="0.45", ls="--", lw=0.8)
        if labels:
            ax.text(t, 0.98, f" {text}", transform=top, rotation=90, va="top", fontsize=7)
    for t, seq in marks.reached:
        ax.axvline(t, color="tab:green", ls=":", lw=0.9)
        if labels:
            ax.text(
                t,
                0.02,
                f" WP{seq}",
                transform=top,
                rotation=90,
                va="bottom",
                fontsize=7,
                color="tab:green",
            )
    if marks.texts:
        times = np.asarray([m[0] for m in marks.texts])
        bad = np.asarray([m[1] <= WARNING for m in marks.texts])
        for mask, color in ((~bad, "0.55"), (bad, "tab:red")):
            if mask.any():
                ax.plot(
                    times[mask],
                    np.ones(mask.sum()),
                    "|",
                    color=color,
                    ms=9,
                    transform=top,
                    clip_on=False,
                )


def _line(
    ax: Axes,
    s: Series | Setpoint | None,
    key: str | None,
    label: str,
    angle: HeadingTrack | None = None,
    angle_like: bool = False,
    **kw: object,
) -> bool:
    """Draw one series if it has finite values; True when it did. An `angle_like` series
    (degrees) is drawn on the turn of the `angle` track nearest to it when there is one,
    and broken where it still jumps a half turn."""
    if s is None:
        return False
    if isinstance(s, Setpoint):
        t, y = s.t_s, s.value
    else:
        if key is None or not s.has(key):
            return False
        t, y = s.t_s, s[key]
    if angle is not None:
        y = angle.nearest_turn(t, y)
    if angle_like and len(y) > 1:
        wraps = np.flatnonzero(np.abs(np.diff(y)) > 180.0) + 1
        t = np.insert(t.astype(np.float64), wraps, np.nan)
        y = np.insert(y.astype(np.float64), wraps, np.nan)
    ax.plot(t, y, label=label, **kw)  # type: ignore[arg-type]
    return True


def _finish(axes: list[Axes], data: ReportData) -> None:
    for i, ax in enumerate(axes):
        _mark(ax, data.marks, labels=i == 0)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel(_time_label(data))


# --------------------------------------------------------------------------- the figures


@plot("track")
def track(data: ReportData) -> Drawing:
    ls = data.series
    if ls.origin is None:
        return "no position in this log"
    fig = Figure(figsize=(8.0, 8.0), dpi=100, layout="constrained")
    ax = fig.subplots()
    drew = False
    truth = ls.get("HIL_STATE_QUATERNION") or ls.get("SIMSTATE")
    if truth is not None and truth.has("north_m"):
        ax.plot(
            truth["east_m"],
            truth["north_m"],
            color="0.2",
            lw=2.2,
            alpha=0.35,
            label=f"truth ({truth.name})",
        )
        drew = True
    gps = ls.get("GPS_RAW_INT") or ls.get("HIL_GPS")
    if gps is not None and gps.has("north_m"):
        ax.plot(
            gps["east_m"],
            gps["north_m"],
            ".",
            ms=2,
            color="tab:orange",
            alpha=0.6,
            label=f"GPS ({gps.name})",
        )
        drew = True
    estimate = ls.get("GLOBAL_POSITION_INT")
    if estimate is not None and estimate.has("north_m"):
        ax.plot(
            estimate["east_m"],
            estimate["north_m"],
            color="tab:blue",
            lw=1.2,
            label="estimate (GLOBAL_POSITION_INT)",
        )
        drew = True
        _reached_on_track(ax, data, estimate)
    if not drew:
        return "no valid position in this log"
    if len(ls.mission_ne):
        path = np.vstack([[0.0, 0.0], ls.mission_ne])
        ax.plot(path[:, 1], path[:, 0], "--", color="tab:purple", lw=1.0, label="mission")
        ax.plot(ls.mission_ne[:, 1], ls.mission_ne[:, 0], "s", color="tab:purple", ms=6, mfc="none")
        for seq, (n, e) in zip(ls.mission_seqs, ls.mission_ne, strict=True):
            ax.annotate(
                str(seq),
                (e, n),
                textcoords="offset points",
                xytext=(5, 5),
                fontsize=8,
                color="tab:purple",
            )
    ax.plot([0.0], [0.0], "*", color="k", ms=12, label=f"origin ({ls.origin_from})")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("east (m)")
    ax.set_ylabel("north (m)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"Track in local metres around {ls.origin[0]:.6f}, {ls.origin[1]:.6f}")
    return fig


def _reached_on_track(ax: Axes, data: ReportData, estimate: Series) -> None:
    if not data.marks.reached:
        return
    t = np.asarray([m[0] for m in data.marks.reached])
    at = np.clip(np.searchsorted(estimate.t_s, t), 0, len(estimate) - 1)
    ax.plot(
        estimate["east_m"][at],
        estimate["north_m"][at],
        "o",
        color="tab:green",
        ms=7,
        label="waypoint reached",
    )


@plot("speed_heading")
def speed_heading(data: ReportData) -> Drawing:
    ls = data.series
    fig, (speed_ax, heading_ax) = _figure(2, "Speed and heading against their setpoints")
    attitude = ls.get("ATTITUDE")
    track = HeadingTrack.of(attitude)
    drew_speed = _line(speed_ax, ls.get("VFR_HUD"), "groundspeed_mps", "ground speed (VFR_HUD)")
    if not drew_speed:
        drew_speed = _line(
            speed_ax,
            ls.get("GLOBAL_POSITION_INT"),
            "speed_mps",
            "ground speed (GLOBAL_POSITION_INT)",
        )
    _line(speed_ax, ls.get("GPS_RAW_INT"), "speed_mps", "GPS speed", alpha=0.5, lw=0.8)
    truth = ls.get("HIL_STATE_QUATERNION")
    _line(speed_ax, truth, "speed_mps", "truth", color="0.2", alpha=0.4, lw=1.5)
    drew_heading = _line(
        heading_ax, attitude, "heading_deg", "heading (ATTITUDE)", angle=track, angle_like=True
    )
    _line(
        heading_ax,
        ls.get("GPS_RAW_INT"),
        "course_deg",
        "GPS course",
        angle=track,
        angle_like=True,
        ls="",
        marker=".",
        ms=1.5,
        alpha=0.5,
    )
    if not (drew_speed or drew_heading):
        return "no speed or heading in this log"
    if not _line(
        speed_ax, data.speed_setpoint, None, _label(data.speed_setpoint), color="k", lw=1.2, ls="--"
    ):
        _note(speed_ax, "no speed setpoint in this log")
    heading_ref = data.heading_setpoint
    _line(
        heading_ax,
        heading_ref,
        None,
        _label(heading_ref),
        angle=track,
        angle_like=True,
        color="k",
        lw=1.0,
        ls="--",
    )
    if heading_ref is None or not heading_ref.for_loops:
        _note(heading_ax, "no heading setpoint in this log")
    speed_ax.set_ylabel("speed (m/s)")
    heading_ax.yaxis.set_major_locator(MultipleLocator(90.0))
    if track is None:
        heading_ax.set_ylabel("heading (deg)")
        heading_ax.set_ylim(0.0, 360.0)
    else:
        heading_ax.set_ylabel("heading (deg, unwrapped)")
        heading_ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v % 360:.0f}"))
    _finish([speed_ax, heading_ax], data)
    return fig


@dataclass(frozen=True)
class HeadingTrack:
    """The heading unwrapped (359 -> 361, not 359 -> 1), for headings to be drawn along it."""

    t_s: np.ndarray
    deg: np.ndarray

    @classmethod
    def of(cls, s: Series | None) -> HeadingTrack | None:
        """The track, when unwrapping keeps it within a turn and a quarter (a square, a
        leg and back); a log that circles round and round is drawn 0..360 instead."""
        if s is None or not s.has("heading_deg"):
            return None
        ok = np.isfinite(s["heading_deg"])
        deg = np.degrees(np.unwrap(np.radians(s["heading_deg"][ok])))
        if np.ptp(deg) > MAX_UNWRAPPED_DEG:
            return None
        return cls(s.t_s[ok], deg)

    def nearest_turn(self, t_s: np.ndarray, deg: np.ndarray) -> np.ndarray:
        near = np.interp(t_s, self.t_s, self.deg)
        return deg + 360.0 * np.round((near - deg) / 360.0)


def _label(setpoint: Setpoint | None) -> str:
    return "" if setpoint is None else setpoint.label


@plot("loops")
def loops(data: ReportData) -> Drawing:
    """PID terms when logged (PID_TUNING); else each loop's error and command, derived."""
    ls = data.series
    pid = ls.get("PID_TUNING")
    if pid is not None:
        axes_present = [int(a) for a in np.unique(pid["axis"])]
        fig, axes = _figure(len(axes_present), "PID terms (PID_TUNING)")
        for ax, axis in zip(axes, axes_present, strict=True):
            rows = pid["axis"] == axis
            for key in ("P", "I", "D", "FF"):
                ax.plot(pid.t_s[rows], pid[key][rows], label=key, lw=0.9)
            ax.set_ylabel(f"axis {axis}")
        _finish(axes, data)
        return fig
    command = ls.get("HIL_ACTUATOR_CONTROLS")
    panels: list[tuple[str, np.ndarray, np.ndarray, np.ndarray | None, str]] = []
    speed = ls.get("VFR_HUD")
    speed_sp, heading_sp = (
        sp if sp is not None and sp.for_loops else None
        for sp in (data.speed_setpoint, data.heading_setpoint)
    )
    if speed_sp is not None and speed is not None and speed.has("groundspeed_mps"):
        sp = speed_sp
        error = sp.value - np.interp(sp.t_s, speed.t_s, speed["groundspeed_mps"])
        panels.append(
            ("speed error (m/s)", sp.t_s, error, _at(command, "throttle", sp.t_s), "throttle")
        )
    heading = ls.get("ATTITUDE")
    if heading_sp is not None and heading is not None:
        sp = heading_sp
        error = wrap_deg(sp.value - _interp_deg(sp.t_s, heading.t_s, heading["heading_deg"]))
        panels.append(
            ("heading error (deg)", sp.t_s, error, _at(command, "nozzle", sp.t_s), "nozzle")
        )
    if not panels:
        return "no PID terms (PID_TUNING) and no setpoints in this log"
    fig, axes = _figure(
        len(panels),
        "Loops: error against the mission's reference, and the command"
        " (P, I, D terms are not in this log)",
    )
    for ax, (label, t, error, out, out_label) in zip(axes, panels, strict=True):
        ax.plot(t, error, color="tab:red", lw=0.9, label=label.split(" (")[0])
        ax.set_ylabel(label)
        ax.axhline(0.0, color="0.3", lw=0.6)
        if out is not None:
            twin = ax.twinx()
            twin.plot(t, out, color="tab:blue", lw=0.9, alpha=0.7, label=out_label)
            twin.set_ylabel(out_label)
            twin.legend(loc="lower right", fontsize=8)
    _finish(axes, data)
    return fig


def _at(s: Series | None, key: str, t: np.ndarray) -> np.ndarray | None:
    if s is None or not s.has(key):
        return None
    return np.interp(t, s.t_s, s[key])


def _interp_deg(t: np.ndarray, ts: np.ndarray, deg: np.ndarray) -> np.ndarray:
    """Angles interpolated the short way round."""
    rad = np.unwrap(np.radians(np.nan_to_num(deg)))
    return np.degrees(np.interp(t, ts, rad)) % 360.0


@plot("estimator")
def estimator(data: ReportData) -> Drawing:
    ls = data.series
    panels: list[Callable[[Axes], None]] = []
    ekf = ls.get("EKF_STATUS_REPORT")
    if ekf is not None:

        def ratios(ax: Axes) -> None:
            for key in ("velocity", "position", "compass"):
                _line(ax, ekf, key, f"{key} test ratio", lw=0.9)
            ax.axhline(1.0, color="tab:red", lw=0.7, ls="--")
            ax.set_ylabel("innovation test ratio")

        panels.append(ratios)
    std = ls.get("ESTIMATOR_STATUS") or ls.get("GLOBAL_POSITION_INT_COV")
    gps = ls.get("GPS_RAW_INT")
    if std is not None or (gps is not None and gps.has("eph_m")):

        def accuracy(ax: Axes) -> None:
            if not _line(ax, std, "pos_horiz_std_m", f"estimate std ({std.name if std else ''})"):
                _note(ax, "the estimate's position std is not in this log")
            _line(ax, gps, "eph_m", "GPS eph (GPS_RAW_INT)", alpha=0.6, lw=0.8)
            ax.set_ylabel("horizontal (m)")
            ax.set_ylim(bottom=0.0)

        panels.append(accuracy)
    errors = _errors_against_truth(ls)
    if errors:

        def against_truth(ax: Axes) -> None:
            for label, t, err in errors:
                ax.plot(t, err, label=label, lw=0.9)
            ax.set_ylabel("error vs truth (m)")

        panels.append(against_truth)
    if not panels:
        return "no estimator status, accuracy or ground truth in this log"
    fig, axes = _figure(len(panels), "Estimator")
    for ax, draw in zip(axes, panels, strict=True):
        draw(ax)
    _finish(axes, data)
    return fig


def _errors_against_truth(ls: LogSeries) -> list[tuple[str, np.ndarray, np.ndarray]]:
    truth = ls.get("HIL_STATE_QUATERNION") or ls.get("SIMSTATE")
    if truth is None or not truth.has("north_m"):
        return []
    out = []
    for name, label in (("GLOBAL_POSITION_INT", "estimate"), ("GPS_RAW_INT", "GPS")):
        s = ls.get(name)
        if s is None or not s.has("north_m"):
            continue
        err = position_error_m(s, truth)
        out.append((f"{label} ({name})", s.t_s, err))
    return out


def position_error_m(s: Series, reference: Series) -> np.ndarray:
    """Horizontal distance from `s` to `reference` at the same times (reference interpolated)."""
    ok = np.isfinite(reference["north_m"])
    n = np.interp(s.t_s, reference.t_s[ok], reference["north_m"][ok])
    e = np.interp(s.t_s, reference.t_s[ok], reference["east_m"][ok])
    return np.hypot(s["north_m"] - n, s["east_m"] - e)


@plot("commands")
def commands(data: ReportData) -> Drawing:
    ls = data.series
    jets = ls.get("HIL_ACTUATOR_CONTROLS")
    servos = ls.get("SERVO_OUTPUT_RAW")
    rpm = ls.get("RPM")
    panels: list[Callable[[Axes], None]] = []
    if jets is not None:

        def jet(ax: Axes) -> None:
            for key in ("throttle", "nozzle", "bucket"):
                _line(ax, jets, key, key, lw=0.9)
            ax.set_ylabel("jet command")
            ax.set_ylim(-1.05, 1.05)

        panels.append(jet)
    elif servos is not None:
        moving = [
            k for k, v in servos.values.items() if np.isfinite(v).sum() > 1 and np.nanstd(v) > 1.0
        ]
        if moving:

            def servo(ax: Axes) -> None:
                for key in moving:
                    ax.plot(servos.t_s, servos[key], label=key.replace("_us", ""), lw=0.9)
                ax.set_ylabel("servo output (µs)")

            panels.append(servo)
    if rpm is not None and (rpm.has("rpm1") or rpm.has("rpm2")):

        def rpms(ax: Axes) -> None:
            for key in ("rpm1", "rpm2"):
                if np.nanmax(np.abs(np.nan_to_num(rpm[key]))) > 0.0:
                    _line(ax, rpm, key, key.replace("rpm", "rpm "), lw=0.9)
            ax.set_ylabel("RPM")

        panels.append(rpms)
    if not panels:
        return "no actuator commands, servo outputs or RPM in this log"
    title = "Jet commands and RPM" if jets is not None else "Servo outputs and RPM"
    fig, axes = _figure(len(panels), title)
    for ax, draw in zip(axes, panels, strict=True):
        draw(ax)
    _finish(axes, data)
    return fig
