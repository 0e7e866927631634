"""Paper-style result tables, shared by ``3d43d evaluate`` (runs as columns) and study reports
(models as columns): categories as rows, metric groups as column groups, the class mean last.

Values go in raw (normalized units); :data:`METRIC_GROUPS` says how each metric is shown:
Chamfer-L1 in OccNet's table unit (one tenth of the largest bounding-box edge as 1, i.e. ×10),
every other metric as it is.  The best value of each group in a row is bold.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from recon.metrics import CHAMFER_L1_TABLE_SCALE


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
