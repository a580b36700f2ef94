"""The report's HTML page: one file, the plots embedded as data URIs, no scripts, no fetches."""

from __future__ import annotations

import base64
import html
from typing import Any

MAX_EVENT_ROWS = 500
TITLES = {
    "track": "Track",
    "speed_heading": "Speed and heading",
    "loops": "Loops",
    "estimator": "Estimator",
    "commands": "Commands",
}
_STYLE = """
body { font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1100px; color: #222; }
h1 { font-size: 1.5em; } h2 { font-size: 1.15em; margin-top: 1.6em; }
table { border-collapse: collapse; font-size: 0.9em; }
td, th { border-bottom: 1px solid #ddd; padding: 0.2em 0.8em; text-align: left; }
img { max-width: 100%; border: 1px solid #eee; }
.missing { color: #777; font-style: italic; }
.scroll { max-height: 24em; overflow-y: auto; }
"""


def _e(value: object) -> str:
    return html.escape(str(value))


def _facts(summary: dict[str, Any]) -> list[tuple[str, str]]:
    mission = summary.get("mission") or {}
    rows = [
        ("log", summary["log"]),
        ("duration", f"{summary['log_duration_s']:.1f} s ({summary['clock_reason']})"),
        ("messages", f"{summary['messages']:,}"),
        ("bad data", f"{summary['bad_data']} stretch(es), {summary['bad_data_bytes']:,} bytes"),
        ("vehicle", summary["vehicle"] or "none found"),
        ("ground stations", ", ".join(summary["ground_stations"]) or "none"),
        ("distance", "-" if summary.get("distance_m") is None else f"{summary['distance_m']} m"),
        (
            "mission",
            f"{mission.get('waypoints_reached', 0)} of {mission.get('waypoints_total', 0)}"
            " waypoints reached",
        ),
    ]
    truth = summary.get("log_estimate_vs_truth")
    if truth:
        heading = truth["heading_rms_deg"]
        rows.append(
            (
                "the log's estimate vs truth",
                f"position {truth['position_rms_m']:.3f} m RMS"
                + ("" if heading is None else f", heading {heading:.2f}° RMS")
                + f" ({truth['samples']} samples against {truth['truth']})",
            )
        )
    gps = summary.get("gps_vs_log_estimate")
    if gps:
        rows.append(
            (
                "GPS vs the log's estimate",
                f"{gps['position_rms_m']:.2f} m RMS, median {gps['position_median_m']:.2f} m",
            )
        )
    return [(k, str(v)) for k, v in rows]


_COMPARISONS = (
    ("estimator_vs_log", "our estimate vs the log's"),
    ("gps_vs_log", "raw GPS vs the log's estimate"),
    ("estimator_vs_truth", "our estimate vs truth"),
    ("log_estimate_vs_truth", "the log's estimate vs truth"),
    ("gps_vs_truth", "raw GPS vs truth"),
)


def _rerun_rows(summary: dict[str, Any]) -> list[str]:
    """The re-run's section: outputs against the logged ones, the estimates side by side."""
    rerun = summary.get("rerun")
    if not rerun:
        return []
    out = ["<h2>Re-run through our estimator and controllers</h2>"]
    if "not_rerun" in rerun:
        return [*out, f'<p class="missing">Not re-run: {_e(rerun["not_rerun"])}.</p>']
    diff = summary.get("outputs_max_abs_diff")
    outputs = (
        "none of ours in the log to compare"
        if diff is None
        else f"{rerun['answers_compared']} answers, largest difference {diff:g}"
    )
    out += [
        f"<p>Fed {_e(rerun['imu'])} and {_e(rerun['gps'])}, from {_e(rerun['started_from'])};"
        f" outputs: {_e(outputs)}. Compared on the same instants (autopilot/replay/tracks.py)."
        "</p>",
        "<table><tr><th></th><th>position RMS (m)</th><th>median (m)</th>"
        "<th>heading RMS (°)</th><th>samples</th></tr>",
    ]
    for key, label in _COMPARISONS:
        figures = summary.get(key)
        if figures:
            heading = figures.get("heading_rms_deg")
            out.append(
                f"<tr><th>{_e(label)}</th><td>{figures['position_rms_m']}</td>"
                f"<td>{figures['position_median_m']}</td>"
                f"<td>{'-' if heading is None else heading}</td><td>{figures['samples']}</td></tr>"
            )
    out.append("</table>")
    if rerun.get("assumed"):
        out.append("<p>Assumed:</p><ul>")
        out += [f"<li>{_e(line)}</li>" for line in rerun["assumed"]]
        out.append("</ul>")
    return out


def html_page(
    summary: dict[str, Any],
    pngs: dict[str, bytes],
    skipped: dict[str, str],
    events: list[tuple[float, str, str]],
) -> str:
    title = f"Replay report: {summary['log'].rsplit('/', 1)[-1]}"
    out = [
        "<!doctype html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{_e(title)}</title><style>{_STYLE}</style></head><body>",
        f"<h1>{_e(title)}</h1>",
        "<table>",
        *(f"<tr><th>{_e(k)}</th><td>{_e(v)}</td></tr>" for k, v in _facts(summary)),
        "</table>",
    ]
    out += _rerun_rows(summary)
    for name, label in TITLES.items():
        out.append(f"<h2>{_e(label)}</h2>")
        if name in pngs:
            data = base64.b64encode(pngs[name]).decode("ascii")
            out.append(f'<img alt="{_e(label)}" src="data:image/png;base64,{data}">')
        else:
            out.append(f'<p class="missing">Not drawn: {_e(skipped.get(name, "no data"))}.</p>')
    out.append(f"<h2>Events ({len(events)})</h2>")
    if events:
        out.append(
            '<div class="scroll"><table><tr><th>time (s)</th><th>kind</th><th>what</th></tr>'
        )
        out += [
            f"<tr><td>{t:.2f}</td><td>{_e(kind)}</td><td>{_e(text)}</td></tr>"
            for t, kind, text in events[:MAX_EVENT_ROWS]
        ]
        out.append("</table></div>")
        if len(events) > MAX_EVENT_ROWS:
            out.append(f'<p class="missing">{len(events) - MAX_EVENT_ROWS} more in the log.</p>')
    else:
        out.append('<p class="missing">No mode changes or STATUSTEXT in this log.</p>')
    out.append('<h2>Messages by type</h2><div class="scroll"><table>')
    types = sorted(summary["types"].items(), key=lambda kv: -kv[1])
    out += [f"<tr><td>{_e(name)}</td><td>{count:,}</td></tr>" for name, count in types]
    out.append("</table></div>")
    if summary.get("notes"):
        out.append("<h2>Reading notes</h2><ul>")
        out += [f"<li>{_e(note)}</li>" for note in summary["notes"]]
        out.append("</ul>")
    out.append("</body></html>")
    return "\n".join(out) + "\n"
