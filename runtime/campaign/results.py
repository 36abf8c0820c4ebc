"""results.csv (one row per run, in campaign order) and report.md (summary, heat map of the pass
rate over the two main axes, distribution of a figure, the worst runs with their commands)."""

from __future__ import annotations

import csv
import json
import math
import statistics
import threading
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from runtime.campaign.run import PASS, Job
from runtime.campaign.spec import Campaign

Row = dict[str, Any]

LEAD = ["id"]
TAIL = [
    "result",
    "failed_bounds",
    "error",
    "warnings",
    "exit_code",
    "host",
    "wall_time_s",
    "mcap",
    "digest",
]


def columns(campaign: Campaign) -> list[str]:
    """The header of results.csv: id, every axis, seed, outcome, every figure, bookkeeping."""
    head = [*LEAD, *campaign.axes, "seed", *TAIL[:3], *campaign.figures]
    return head + [c for c in TAIL[3:] if c not in head]


def _cell(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, list | dict | bool):
        return json.dumps(value)
    return value


def complete_rows(campaign: Campaign, rows: Mapping[str, Row]) -> list[Row]:
    """The rows of the runs that have one, in campaign order, with axis values and warnings."""
    out = []
    for run in campaign.runs:
        if run.id in rows:
            row = {**run.values, **rows[run.id], "warnings": " | ".join(run.warnings)}
            out.append(row)
    return out


def write_csv(path: Path, campaign: Campaign, rows: Sequence[Row]) -> None:
    """results.csv: one row per run; floats as Python writes them (they read back exactly)."""
    with open(path, "w", newline="") as stream:
        writer = csv.DictWriter(stream, columns(campaign), extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _cell(row.get(k)) for k in columns(campaign)})


def pass_rates(
    rows: Sequence[Row], x: str, y: str
) -> tuple[list[Any], list[Any], list[list[float | None]]]:
    """The pass rate of every (x, y) cell over the other axes and the seeds (None: no runs)."""
    xs = sorted({json.dumps(r[x]) for r in rows}, key=_order)
    ys = sorted({json.dumps(r[y]) for r in rows}, key=_order)
    grid: list[list[float | None]] = []
    for yv in ys:
        line: list[float | None] = []
        for xv in xs:
            cell = [r for r in rows if json.dumps(r[x]) == xv and json.dumps(r[y]) == yv]
            line.append(sum(r["result"] == PASS for r in cell) / len(cell) if cell else None)
        grid.append(line)
    return [json.loads(v) for v in xs], [json.loads(v) for v in ys], grid


def _order(text: str) -> tuple[int, Any]:
    value = json.loads(text)
    if isinstance(value, int | float) and not isinstance(value, bool):
        return (0, value)
    return (1, text)


def _label(value: Any) -> str:
    """An axis value, short enough for a table cell or a tick label."""
    if isinstance(value, float):
        return f"{value:.4g}"
    text = json.dumps(value)
    return text if len(text) <= 16 else text[:14] + "…"


def import_plotting() -> Any:
    """matplotlib's pyplot on the Agg backend, or None without matplotlib. Its import takes
    a second or two, so a campaign starts it in a thread while the runs go (``warm_up``)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    return plt


def warm_up() -> threading.Thread:
    """``import_plotting`` in a thread of its own, started; the report's drawing then waits
    only for what is left of it."""
    thread = threading.Thread(target=import_plotting, name="import-matplotlib", daemon=True)
    thread.start()
    return thread


def _plots(folder: Path, campaign: Campaign, rows: Sequence[Row]) -> list[str]:
    """The heat map and the histogram as PNG files (none without matplotlib)."""
    plt = import_plotting()
    if plt is None:
        return []
    written: list[str] = []
    if campaign.heatmap and rows:
        x, y = campaign.heatmap
        xs, ys, grid = pass_rates(rows, x, y)
        fig, ax = plt.subplots(figsize=(1.0 + 0.8 * len(xs), 1.2 + 0.5 * len(ys)))
        values = [[math.nan if v is None else v for v in line] for line in grid]
        image = ax.imshow(values, vmin=0.0, vmax=1.0, cmap="RdYlGn", origin="lower", aspect="auto")
        ax.set_xticks(range(len(xs)), [_label(v) for v in xs], rotation=45)
        ax.set_yticks(range(len(ys)), [_label(v) for v in ys])
        ax.set_xlabel(x)
        ax.set_ylabel(y)
        for i, line in enumerate(grid):
            for j, v in enumerate(line):
                if v is not None:
                    ax.text(j, i, f"{v:.0%}", ha="center", va="center", fontsize=7)
        fig.colorbar(image, ax=ax, label="pass rate")
        ax.set_title(f"{campaign.name}: pass rate")
        fig.tight_layout()
        fig.savefig(folder / "heatmap.png", dpi=110)
        plt.close(fig)
        written.append("heatmap.png")
    values = [r.get(campaign.distribution) for r in rows] if campaign.distribution else []
    values = [v for v in values if isinstance(v, int | float)]
    if values:
        fig, ax = plt.subplots(figsize=(6, 3.2))
        ax.hist(values, bins=min(30, max(5, len(values) // 3)))
        ax.set_xlabel(campaign.distribution)
        ax.set_ylabel("runs")
        ax.set_title(f"{campaign.name}: distribution of {campaign.distribution}")
        fig.tight_layout()
        fig.savefig(folder / "distribution.png", dpi=110)
        plt.close(fig)
        written.append("distribution.png")
    return written


def _severity(row: Row, by: str | None) -> tuple[int, float]:
    """Errors first, then failures, then by the ``by`` figure, largest first."""
    rank = {"error": 0, "fail": 1}.get(row["result"], 2)
    value = row.get(by) if by else None
    return (rank, -value if isinstance(value, int | float) else 0.0)


PHASES = {
    "dispatch_s": "dispatch",
    "load_s": "loading",
    "build_s": "building the nodes",
    "stepping_s": "stepping",
    "recorder_s": "of it recording",
    "finish_s": "closing the recording",
    "judging_s": "judging",
    "row_s": "writing the row",
}
"""A run's phases (its row's ``timing``, runtime/campaign/run.py ``execute``), in order."""


def time_spent(rows: Sequence[Row]) -> str:
    """The median of each phase of the runs' ``timing``, as a phrase ("" when none has one)."""
    parts = []
    for key, name in PHASES.items():
        values = [r["timing"][key] for r in rows if key in (r.get("timing") or {})]
        if values:
            parts.append(f"{name} {statistics.median(values):.3g} s")
    return ", ".join(parts)


def write_report(
    folder: Path,
    campaign: Campaign,
    rows: Sequence[Row],
    jobs: Mapping[str, Job],
    note: str,
    events: Sequence[str] = (),
) -> None:
    """report.md beside results.csv, with its pictures; ``events``: what happened on the way
    (a host lost, runs run again), a line each."""
    total = len(campaign.runs)
    passed = sum(r["result"] == PASS for r in rows)
    errors = sum(r["result"] == "error" for r in rows)
    lines = [f"# Campaign {campaign.name}", ""]
    if campaign.description:
        lines += [campaign.description, ""]
    lines += [
        f"Base stack `{campaign.base.name}`, {total} runs ({len(rows)} with a result{note}): "
        f"{passed} pass, {len(rows) - passed - errors} fail a bound, {errors} did not finish.",
        "",
        "Axes: " + ", ".join(f"`{a}`" for a in campaign.axes) + "; fixed: "
        + (", ".join(f"`{k}={json.dumps(v)}`" for k, v in campaign.fixed.items()) or "none"),
        "",
    ]  # fmt: skip
    spent = time_spent(rows)
    if spent:
        lines += [f"Median time per run: {spent} (each run's in timing.json).", ""]
    hosts = sorted({str(r["host"]) for r in rows if r.get("host")})
    if hosts:
        lines += ["Hosts: " + ", ".join(f"`{h}`" for h in hosts), ""]
    if events:
        lines += ["## What happened on the way", "", *(f"- {e}" for e in events), ""]
    pictures = _plots(folder, campaign, rows)
    if campaign.heatmap and rows:
        x, y = campaign.heatmap
        xs, ys, grid = pass_rates(rows, x, y)
        lines += [f"## Pass rate over `{x}` (columns) and `{y}` (rows)", ""]
        if "heatmap.png" in pictures:
            lines += ["![pass rate](heatmap.png)", ""]
        lines.append("| " + y + " \\ " + x + " | " + " | ".join(_label(v) for v in xs) + " |")
        lines.append("|---" * (len(xs) + 1) + "|")
        for yv, line in zip(ys, grid, strict=True):
            cells = ["-" if v is None else f"{v:.0%}" for v in line]
            lines.append(f"| {_label(yv)} | " + " | ".join(cells) + " |")
        lines.append("")
    if "distribution.png" in pictures:
        lines += [f"## Distribution of {campaign.distribution}", "", "![](distribution.png)", ""]
    worst = sorted(rows, key=lambda r: _severity(r, campaign.worst_by))[: campaign.worst]
    if worst:
        lines += ["## The worst runs, each with the command that reproduces it alone", ""]
        for row in worst:
            why = row.get("error") or row.get("failed_bounds") or "all bounds hold"
            figure = row.get(campaign.worst_by) if campaign.worst_by else None
            shown = f", {campaign.worst_by} = {figure:.4g}" if isinstance(figure, float) else ""
            values = ", ".join(f"{a} = {_label(row[a])}" for a in campaign.axes)
            job = jobs[row["id"]]
            lines += [
                f"- `{row['id']}` ({values}, seed {row['seed']}): **{row['result']}**{shown}: "
                f"{why}",
                "",
                f"  ```\n  {job.command()}\n  hil check {job.mcap} --spec {job.spec}\n  ```",
                "",
            ]
    (folder / "report.md").write_text("\n".join(lines))
