"""A batch's summary: `DIR/report.md` with its plots, from the rows in `DIR`.

Per parameter set (the values of the swept autopilot parameters; one set, the
defaults, when none is swept) the ranking metric over every seed and sea state
it met: the mean, the 95th percentile, the worst (and the same of the sweep's
`report_metrics`, each over the jobs that have it), and the completion rate (the
share of its jobs that ran and completed their mission; guided-only scenarios
count a run that ended well). The best set is the best mean among the sets with
the highest completion rate, with a 95 % confidence interval of that mean
(Student's t over its jobs) and its difference to the runner-up paired over the
same scenarios, seeds and sea states, which is what tells a real difference from
the luck of the draw.

Plots (PNG, matplotlib): a heatmap of the mean metric over two swept names
(parameters first, else conditions; sampled ones binned), the metric against each
swept condition, and the Pareto front of cross-track RMS against the energy the
motors drew (`energy_wh`), per parameter set (per job when there is one set).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from scipy import stats

from drivers.errors import JetpilotError
from harness.results import load_batch, read_rows, write_table

RESULTS_PNG = ("heatmap.png", "conditions.png", "pareto.png")
PARETO_X, PARETO_Y = "cross_track_rms_m", "energy_wh"
MAX_SETS_DRAWN = 6
BINS = 5


class ReportError(JetpilotError):
    """The folder cannot be summarised (no batch, no rows)."""


def write_report(folder: Path) -> Path:
    """Write `folder`/report.md and its plots; the report's path."""
    batch = load_batch(folder)
    rows = read_rows(folder)
    if not rows:
        raise ReportError(f"{folder}: no rows yet")
    write_table(folder / "results.parquet", rows.values())  # current whatever happened
    frame = pd.DataFrame(list(rows.values()))
    summary = Summary(frame, batch)
    lines = summary.markdown()
    for name, draw in (
        ("heatmap.png", summary.heatmap),
        ("conditions.png", summary.conditions_plot),
        ("pareto.png", summary.pareto),
    ):
        caption = draw(folder / name)
        if caption is not None:
            lines += [f"### {caption}", "", f"![{caption}]({name})", ""]
    path = folder / "report.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


class Summary:
    def __init__(self, frame: pd.DataFrame, batch: dict[str, Any]) -> None:
        self.batch = batch
        self.metric: str = batch["metric"]
        self.higher: bool = batch["higher_is_better"]
        self.parameters: list[str] = [p for p in batch["parameters"] if p in frame]
        self.conditions: list[str] = [c for c in batch["conditions"] if c in frame]
        self.all = frame
        ok = frame["status"] == "ok"
        self.ok = frame[ok].copy()
        for column in (self.metric, PARETO_X, PARETO_Y):
            if column in self.ok:
                self.ok[column] = pd.to_numeric(self.ok[column], errors="coerce")
        complete = frame.get("mission_complete", pd.Series(False, index=frame.index))
        total = frame.get("waypoints_total", pd.Series(0, index=frame.index))
        self.all = frame.assign(
            completed=ok & (complete.fillna(False).astype(bool) | (total.fillna(0) == 0))
        )
        self.sets = self._sets()

    # --- the table of parameter sets --------------------------------------------------------

    def _keys(self, frame: pd.DataFrame) -> Any:
        return [frame[p] for p in self.parameters] if self.parameters else np.zeros(len(frame))

    def _sets(self) -> pd.DataFrame:
        metric = self.metric
        worst = "max" if not self.higher else "min"
        rows = []
        groups = self.all.groupby(self._keys(self.all), dropna=False)
        for key, group in groups:
            values = pd.to_numeric(self.ok.loc[self.ok.index.intersection(group.index), metric]
                                   if metric in self.ok else pd.Series(dtype=float),
                                   errors="coerce").dropna()  # fmt: skip
            key = key if isinstance(key, tuple) else (key,)
            entry: dict[str, Any] = dict(zip(self.parameters, key, strict=False))
            entry |= {
                "jobs": len(group),
                "completion": float(group["completed"].mean()),
                "n": len(values),
                "mean": float(values.mean()) if len(values) else math.nan,
                "p95": float(np.percentile(values, 95)) if len(values) else math.nan,
                "worst": float(getattr(values, worst)()) if len(values) else math.nan,
                "ci95": _ci95(values.to_numpy()),
            }
            reported = self.batch.get("report_metrics", [])
            for extra in dict.fromkeys((*reported, PARETO_X, PARETO_Y)):
                if extra != metric and extra in self.ok:
                    column = pd.to_numeric(self.ok.loc[self.ok.index.intersection(group.index),
                                                       extra], errors="coerce")  # fmt: skip
                    column = column.dropna()
                    has = len(column) > 0
                    entry[f"{extra} mean"] = float(column.mean()) if has else math.nan
                    if extra in reported:  # the sweep's report_metrics: their spread too
                        p95 = float(np.percentile(column, 95)) if has else math.nan
                        entry[f"{extra} p95"] = p95
                        entry[f"{extra} max"] = float(column.max()) if has else math.nan
            rows.append(entry)
        sets = pd.DataFrame(rows)
        sign = -1.0 if self.higher else 1.0
        sets["_rank"] = sets["mean"] * sign
        sets = sets.sort_values(
            ["completion", "_rank"], ascending=[False, True], na_position="last"
        )
        return sets.drop(columns="_rank").reset_index(drop=True)

    def markdown(self) -> list[str]:
        batch, frame = self.batch, self.all
        failed = frame[frame["status"] != "ok"]
        hosts = sorted(frame["host"].dropna().unique()) if "host" in frame else []
        wall = pd.to_numeric(frame["wall_time_s"], errors="coerce")
        direction = "higher is better" if self.higher else "lower is better"
        lines = [
            f"# Batch report: {Path(batch['sweep']).name}",
            "",
            *([batch["description"], ""] if batch.get("description") else []),
            f"- jobs: {len(frame)} of {batch['jobs']} in the sweep; {len(frame) - len(failed)} "
            f"ok, {len(failed)} failed",
            f"- scenarios: {', '.join(batch['scenarios'])}; harness: {batch['harness']}"
            + (f"; boat: {Path(batch['boat']).name}" if batch.get("boat") else ""),
            f"- swept parameters: {', '.join(self.parameters) or 'none (the defaults)'}; "
            f"conditions: {', '.join(self.conditions) or 'none'}",
            f"- ranked by `{self.metric}` ({direction})",
            f"- wall time per job: mean {wall.mean():.2f} s, total {wall.sum():.0f} s, on "
            f"{len(hosts)} host(s)",
            "",
        ]
        if len(failed):
            lines += ["## Failures", "", "| reason | jobs |", "|---|---|"]
            for reason, count in failed["status"].value_counts().items():
                lines.append(f"| {_cell(reason)} | {count} |")
            lines.append("")
        lines += self._sets_table() + self._best()
        return lines

    def _sets_table(self) -> list[str]:
        sets = self.sets
        extras = [c for c in sets.columns if c.endswith((" mean", " p95", " max"))]
        head = [*self.parameters, "jobs", "completion", f"{self.metric} mean", "p95", "worst",
                *extras]  # fmt: skip
        lines = ["## Parameter sets (best first)", "", "| " + " | ".join(head) + " |",
                 "|" + "---|" * len(head)]  # fmt: skip
        for _, s in sets.iterrows():
            cells = [_num(s[p]) for p in self.parameters]
            cells += [str(int(s["jobs"])), f"{s['completion']:.0%}", _num(s["mean"]),
                      _num(s["p95"]), _num(s["worst"])]  # fmt: skip
            cells += [_num(s[c]) for c in extras]
            lines.append("| " + " | ".join(cells) + " |")
        return [*lines, ""]

    def _best(self) -> list[str]:
        sets = self.sets
        if sets.empty or math.isnan(sets.loc[0, "mean"]):
            return ["## Best set", "", "No job produced the metric.", ""]
        best = sets.loc[0]
        name = ", ".join(f"{p} = {_num(best[p])}" for p in self.parameters) or "the defaults"
        lo, hi = best["ci95"]
        lines = [
            "## Best set",
            "",
            f"**{name}**: `{self.metric}` mean {_num(best['mean'])} (95 % CI {_num(lo)} .. "
            f"{_num(hi)}, {int(best['n'])} jobs), completion {best['completion']:.0%}.",
        ]
        if len(sets) > 1:
            lines.append("")
            lines.append(self._paired(sets.loc[0], sets.loc[1]))
        return [*lines, ""]

    def _paired(self, best: pd.Series, second: pd.Series) -> str:
        """The best set against the runner-up on the same scenario, seed and sea state."""
        pairing = ["scenario", "seed", "sample", *self.conditions]
        pairing = [c for c in pairing if c in self.ok and self.ok[c].notna().any()]

        def of(s: pd.Series) -> pd.DataFrame:
            mask = np.ones(len(self.ok), dtype=bool)
            for p in self.parameters:
                mask &= (self.ok[p] == s[p]).to_numpy()
            return self.ok[mask][[*pairing, self.metric]]

        joined = of(best).merge(of(second), on=pairing, suffixes=("_a", "_b")).dropna()
        name = ", ".join(f"{p} = {_num(second[p])}" for p in self.parameters)
        if joined.empty:
            return f"Runner-up {name}: no jobs in common to compare with."
        diff = (joined[f"{self.metric}_a"] - joined[f"{self.metric}_b"]).to_numpy()
        lo, hi = _ci95(diff)
        verdict = (
            "a real difference"
            if not (lo <= 0.0 <= hi)
            else "not a significant difference: more seeds or samples would tell"
        )
        return (f"Against the runner-up ({name}), paired over {len(diff)} identical runs: "
                f"difference {_num(float(diff.mean()))} (95 % CI {_num(lo)} .. {_num(hi)}), "
                f"{verdict}.")

    # --- plots --------------------------------------------------------------------------------

    def heatmap(self, path: Path) -> str | None:
        """The mean metric over two swept names; None (no plot) with fewer than two."""
        names = (self.parameters + [c for c in self.batch["grid"] if c in self.conditions]
                 + [c for c in self.batch["random"] if c in self.conditions])  # fmt: skip
        names = list(dict.fromkeys(names))[:2]
        if len(names) < 2 or self.metric not in self.ok or self.ok.empty:
            path.unlink(missing_ok=True)
            return None
        plt = _pyplot()
        data = self.ok[[*names, self.metric]].copy()
        for n in names:
            if n in self.batch["random"]:
                data[n] = pd.cut(data[n], BINS).apply(lambda b: round(b.mid, 3))
        table = data.pivot_table(index=names[1], columns=names[0], values=self.metric,
                                 aggfunc="mean", observed=True)  # fmt: skip
        fig, ax = plt.subplots(figsize=(7, 5.5))
        cmap = "viridis" if self.higher else "viridis_r"
        image = ax.imshow(table.to_numpy(dtype=float), origin="lower", cmap=cmap, aspect="auto")
        ax.set_xticks(range(len(table.columns)), [_num(c) for c in table.columns])
        ax.set_yticks(range(len(table.index)), [_num(i) for i in table.index])
        ax.set_xlabel(names[0])
        ax.set_ylabel(names[1])
        for (i, j), v in np.ndenumerate(table.to_numpy(dtype=float)):
            if math.isfinite(v):
                ax.text(j, i, f"{v:.3g}", ha="center", va="center", color="white", fontsize=8)
        fig.colorbar(image, ax=ax, label=f"mean {self.metric}")
        others = "over every other swept name, seed and scenario"
        ax.set_title(f"mean {self.metric} {others}", fontsize=9)
        _save(fig, path)
        return f"Mean {self.metric} over {names[0]} and {names[1]}"

    def conditions_plot(self, path: Path) -> str | None:
        """The metric against each swept condition, the mean drawn per value (or bin)."""
        conditions = self.conditions
        if not conditions or self.metric not in self.ok or self.ok.empty:
            path.unlink(missing_ok=True)
            return None
        plt = _pyplot()
        fig, axes = plt.subplots(1, len(conditions), figsize=(4.2 * len(conditions), 3.8),
                                 squeeze=False, sharey=True)  # fmt: skip
        drawn = self.sets.head(MAX_SETS_DRAWN)
        for ax, name in zip(axes[0], conditions, strict=True):
            ax.scatter(self.ok[name], self.ok[self.metric], s=8, alpha=0.3, color="grey",
                       label="jobs")  # fmt: skip
            for _, s in drawn.iterrows():
                subset = self.ok
                for p in self.parameters:
                    subset = subset[subset[p] == s[p]]
                # A sampled name is binned; each bin's mean is drawn where its jobs are
                # on average (a bin's middle may hold none of them).
                groups = (pd.cut(subset[name], BINS) if name in self.batch["random"]
                          else subset[name])  # fmt: skip
                means = subset.groupby(groups, observed=True)[[name, self.metric]].mean()
                label = ", ".join(f"{p}={_num(s[p])}" for p in self.parameters) or "mean"
                ax.plot(means[name].to_numpy(), means[self.metric].to_numpy(), "o-", label=label)
            ax.set_xlabel(name)
            ax.grid(True, alpha=0.3)
        axes[0][0].set_ylabel(self.metric)
        axes[0][-1].legend(fontsize=7, loc="best")
        _save(fig, path)
        return f"{self.metric} against each swept condition"

    def pareto(self, path: Path) -> str | None:
        """Cross-track RMS against energy: the sets (or jobs) no other beats on both."""
        ok = self.ok
        if PARETO_X not in ok or PARETO_Y not in ok:
            path.unlink(missing_ok=True)
            return None
        per_set = len(self.sets) > 1
        if per_set:
            points = ok.groupby(self._keys(ok))[[PARETO_X, PARETO_Y]].mean().reset_index()
        else:
            points = ok[[PARETO_X, PARETO_Y]]
        points = points.dropna(subset=[PARETO_X, PARETO_Y])
        if points.empty:
            path.unlink(missing_ok=True)
            return None
        xy = points[[PARETO_X, PARETO_Y]].to_numpy(dtype=float)
        front = pareto_front(xy)
        plt = _pyplot()
        fig, ax = plt.subplots(figsize=(7, 5))
        ax.scatter(xy[:, 0], xy[:, 1], s=18, color="grey", alpha=0.6,
                   label="parameter sets (means)" if per_set else "jobs")  # fmt: skip
        order = front[np.argsort(xy[front, 0])]
        ax.plot(xy[order, 0], xy[order, 1], "o-", color="tab:red", label="Pareto front")
        if per_set:
            for i in order:
                label = ", ".join(f"{p}={_num(points.iloc[i][p])}" for p in self.parameters)
                ax.annotate(label, xy[i], textcoords="offset points", xytext=(4, 4), fontsize=7)
        ax.set_xlabel(f"{PARETO_X} (lower is better)")
        ax.set_ylabel(f"{PARETO_Y}: energy the motors drew (lower is better)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        _save(fig, path)
        return "Pareto front: cross-track RMS against energy"


def pareto_front(points: np.ndarray) -> np.ndarray:
    """Indices of the points that no other point beats or equals on both axes (minimising)."""
    front = []
    for i, p in enumerate(points):
        dominated = np.any(np.all(points <= p, axis=1) & np.any(points < p, axis=1))
        if not dominated:
            front.append(i)
    return np.array(front, dtype=int)


def _ci95(values: np.ndarray) -> tuple[float, float]:
    """The 95 % confidence interval of the mean (Student's t); NaN for fewer than two."""
    values = values[np.isfinite(values)]
    if len(values) < 2:
        return math.nan, math.nan
    mean, sem = float(values.mean()), float(values.std(ddof=1) / math.sqrt(len(values)))
    half = float(stats.t.ppf(0.975, len(values) - 1)) * sem
    return mean - half, mean + half


def _num(value: Any) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, float | np.floating):
        return f"{value:.4g}"
    return str(value)


def _cell(text: str) -> str:
    return str(text).replace("|", "\\|")[:160]


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    _pyplot().close(fig)
