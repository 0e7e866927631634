"""Paper-style result tables, shared by ``3d43d evaluate`` (runs as columns) and study reports
(models as columns): categories as rows, metric groups as column groups, the class mean last.

Values go in raw (normalized units); :data:`METRIC_GROUPS` says how each metric is shown:
Chamfer-L1 in OccNet's table unit (one tenth of the largest bounding-box edge as 1, i.e. ×10),
every other metric as it is.  The best value of each group in a row is bold.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

from recon.metrics import CHAMFER_L1_TABLE_SCALE, HEADLINE_FSCORE
from recon.records import Cell, EvaluationRow


@dataclass(frozen=True)
class MetricGroup:
    """How one metric appears in a table."""

    key: str
    """Column of the per-object rows (``iou``, ``chamfer_l1``, ``fscore@0.01`` …)."""
    title: str
    """Header text, with the unit where there is one."""
    scale: float = 1.0
    """Displayed value = scale × raw value."""
    higher_is_better: bool = True
    """Which end is bold."""


METRIC_GROUPS: tuple[MetricGroup, ...] = (
    MetricGroup("iou", "IoU ↑"),
    MetricGroup("chamfer_l1", f"Chamfer-L1 ↓ (×{CHAMFER_L1_TABLE_SCALE:g}: 1 = max edge/10)",
                CHAMFER_L1_TABLE_SCALE, higher_is_better=False),
    MetricGroup("normal_consistency", "Normal consistency ↑"),
)


def fscore_group(column: str, threshold: float) -> MetricGroup:
    """The F-score group for the per-object column ``column`` at ``threshold`` (fraction of the cube)."""
    return MetricGroup(column, f"F-score@{100 * threshold:g}% ↑")


def _fmt(value: float | None) -> str:
    return "–" if value is None or math.isnan(value) else f"{value:.3f}"


def paper_table(
    values: dict[str, dict[str, dict[str, float]]],
    categories: list[tuple[str, str]],
    columns: list[tuple[str, str]],
    groups: tuple[MetricGroup, ...],
) -> str:
    """Markdown table. ``values[metric][column][category]`` holds raw per-category means.

    ``categories`` and ``columns`` are (key, label) pairs in display order. The last row is the
    mean over the listed categories (OccNet's class mean: each category counts once), computed
    here from the per-category values; a column missing a category gets no mean.
    """
    header = ["category"] + [f"{g.title} · {label}" for g in groups for _, label in columns]
    lines = ["| " + " | ".join(header) + " |", "|---|" + "---:|" * (len(header) - 1)]

    def row(label: str, cell) -> str:
        out = [label]
        for g in groups:
            shown = [cell(g.key, column) for column, _ in columns]
            shown = [None if v is None or math.isnan(v) else g.scale * v for v in shown]
            finite = [v for v in shown if v is not None]
            best = (max if g.higher_is_better else min)(finite) if len(finite) > 1 else None
            out += [f"**{_fmt(v)}**" if v is not None and v == best else _fmt(v) for v in shown]
        return "| " + " | ".join(out) + " |"

    def per_category(category: str):
        return lambda metric, column: values.get(metric, {}).get(column, {}).get(category)

    def mean(metric: str, column: str) -> float | None:
        found = [values.get(metric, {}).get(column, {}).get(c) for c, _ in categories]
        if not found or any(v is None for v in found):
            return None
        return sum(found) / len(found)

    for category, label in categories:
        lines.append(row(label, per_category(category)))
    lines.append(row("**mean**", mean))
    return "\n".join(lines) + "\n"


def rows_to_csv(rows: Iterable[EvaluationRow]) -> str:
    """The per-object rows as ``objects.csv`` text: columns in the order they first appear (a
    row's optional columns, refinement's and pose errors', come after those of the rows before)."""
    buffer = io.StringIO()
    dicts = [row.to_dict() for row in rows]
    if dicts:
        fields = list(dict.fromkeys(k for r in dicts for k in r))
        writer = csv.DictWriter(buffer, fieldnames=fields, lineterminator="\n", restval="")
        writer.writeheader()
        writer.writerows(dicts)
    return buffer.getvalue()


def read_csv_rows(path: str | Path) -> tuple[list[str], list[EvaluationRow]]:
    """``objects.csv`` read back: its columns in file order and its rows."""
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        rows = [EvaluationRow.from_dict(r) for r in reader]
        return list(reader.fieldnames or []), rows


def markdown_tables(summary: dict[str, Any], config: Any, names: dict[str, str]) -> str:
    """``3d43d evaluate``'s table.md: one paper-style table per (view count, regime) of
    ``config`` (an EvaluationConfig), categories as rows, metric groups × runs."""
    groups = METRIC_GROUPS + (fscore_group(HEADLINE_FSCORE, config.metrics.fscore_thresholds[0]),)
    runs = list(summary["results"])
    lines = [
        f"# Evaluation on `{summary['dataset_id']}` (split `{config.split}`)",
        "",
        "Means over the objects of each category; **mean** is the mean over categories (OccNet's class mean). "
        f"Chamfer-L1 is ×{CHAMFER_L1_TABLE_SCALE:g} the normalized distance: OccNet's unit, 1/10 of the "
        "object's largest bounding-box edge. F-score threshold in % of the unit cube. Empty or failed predictions "
        "count with im2mesh's worst-case values.",
        "",
    ]
    for count in config.views:
        for regime in config.viewpoints:
            key = Cell(count, regime).summary_key
            cells = {run: summary["results"][run][key] for run in runs}
            categories = sorted({c for cell in cells.values() for c in cell["per_category"]}, key=lambda c: names.get(c, c))
            values = {
                g.key: {run: {c: stats[g.key] for c, stats in cells[run]["per_category"].items()} for run in runs}
                for g in groups
            }
            lines += [f"## {count} view{'s' if count > 1 else ''}, viewpoints `{regime}`", ""]
            lines.append(paper_table(values, [(c, names.get(c, c)) for c in categories], [(r, r) for r in runs], groups))
            counts = ", ".join(f"{run}: {cells[run]['empty']} empty, {cells[run]['failed']} failed of {cells[run]['objects']}" for run in runs)
            lines += ["", f"Empty / failed predictions: {counts}.", ""]
    return "\n".join(lines)
