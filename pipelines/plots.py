"""A study report's plots (matplotlib, Agg backend; PNGs written atomically).

Every plotted value is the number a report's mean row shows (the mean over categories of the
per-category mean, :func:`pipelines.records.category_means`), so a plot and its table never
disagree; error bars are that mean's 95% stratified bootstrap interval over test objects
(:func:`pipelines.differences.mean_interval`).
"""

from __future__ import annotations

import re
from collections import defaultdict
from pathlib import Path

from core.atomic import atomic_path
from pipelines.differences import mean_interval
from pipelines.records import METRIC_LABELS, category_means, cells, model_label, ordered_models
from recon.records import ALL_VIEWS, Cell, base_label


def slug(text: str) -> str:
    """``text`` as a plot's file-name part (runs of other characters become ``-``; the names
    committed reports link to)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", text).strip("-") or "default"


def write_plots(records: list[dict], study_dir: Path) -> list[tuple[str, Path]]:
    """Every plot of a report under ``study_dir/plots``: ``(title, path)`` in report order."""
    plots: list[tuple[str, Path]] = []
    for regime in sorted({Cell.of(r).viewpoints for r in records}):
        for metric in ("iou", "fscore"):
            path = study_dir / "plots" / f"{metric}_vs_views_{slug(regime)}.png"
            if plot_metric_vs_views(records, metric, path, regime):
                plots.append((f"{METRIC_LABELS[metric]} vs number of views ({regime} viewpoints)", path))
    for cell in cells(records):
        path = study_dir / "plots" / f"iou_per_category_{cell.views}v_{slug(cell.viewpoints)}.png"
        plot_category_bars(records, "iou", cell, path)
        plots.append((f"IoU per category, {cell.label}", path))
    return plots


def plot_metric_vs_views(records: list[dict], metric: str, path: Path, viewpoints: str = ALL_VIEWS) -> bool:
    """A metric's mean row against the number of views: one line per model, with its 95%
    interval as error bars, in a seen and an unseen panel (those the records have).

    Returns False (and writes nothing) when the regime has fewer than two view counts.
    """
    recs = [r for r in records if Cell.of(r).viewpoints == viewpoints]
    view_counts = sorted({int(r["views"]) for r in recs})
    if len(view_counts) < 2:
        return False
    plt = _pyplot()
    panels = [(s, t) for s, t in ((True, "seen categories"), (False, "unseen categories")) if any(bool(r.get("seen")) == s for r in recs)]
    models = ordered_models({r["model"] for r in recs})
    styles = _line_styles(models)
    # side by side around each view count, so that the error bars do not hide each other
    spread = 0.04 * (view_counts[-1] - view_counts[0])
    fig, axes = plt.subplots(1, len(panels), figsize=(5 * len(panels), 3.6), squeeze=False, sharey=True)
    for ax, (seen, title) in zip(axes[0], panels):
        for k, model in enumerate(models):
            xs, means, below, above = [], [], [], []
            for n in view_counts:
                found = mean_interval(recs, model, Cell(n, viewpoints), seen, metric)
                if found is None:
                    continue
                xs.append(n + (k - (len(models) - 1) / 2) * spread / max(len(models) - 1, 1))
                means.append(found.value)
                below.append(found.value - found.low)
                above.append(found.high - found.value)
            if xs:
                ax.errorbar(xs, means, yerr=[below, above], marker="o", capsize=3, label=model_label(model), **styles[model])
        ax.set_title(title)
        ax.set_xlabel("number of input views")
        ax.set_xticks(view_counts)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel(f"mean {METRIC_LABELS.get(metric, metric)} (95% interval)")
    axes[0][-1].legend(loc="best", fontsize=8)
    fig.tight_layout()
    _save(fig, path)
    return True


def _line_styles(models: list[str]) -> dict[str, dict]:
    """A colour per base model; its refinement variants share it, dashed, then dotted."""
    colours = {base: f"C{k % 10}" for k, base in enumerate(dict.fromkeys(base_label(m) for m in models))}
    dashes = ("-", "--", ":", "-.")
    styles, drawn = {}, defaultdict(int)
    for model in models:  # in report order: a base model before its variants
        base = base_label(model)
        styles[model] = {"color": colours[base], "linestyle": dashes[drawn[base] % len(dashes)]}
        drawn[base] += 1
    return styles


def plot_category_bars(records: list[dict], metric: str, cell: Cell, path: Path) -> None:
    """Per-category bars of one cell, models side by side, seen categories first and shaded."""
    plt = _pyplot()
    table = category_means(records, metric, cell)
    seen_of = {r["category"]: bool(r.get("seen")) for r in records}
    categories = sorted(table, key=lambda c: (not seen_of.get(c, False), c))
    models = ordered_models({m for t in table.values() for m in t})
    width = 0.8 / max(len(models), 1)
    fig, ax = plt.subplots(figsize=(max(6, 0.6 * len(categories) * max(1, len(models) / 2)), 3.6))
    for k, model in enumerate(models):
        xs = [i + (k - (len(models) - 1) / 2) * width for i in range(len(categories))]
        ax.bar(xs, [table[c].get(model, float("nan")) for c in categories], width, label=model_label(model))
    for i, c in enumerate(categories):
        if seen_of.get(c):
            ax.axvspan(i - 0.5, i + 0.5, color="0.9", zorder=-1)
    ax.set_xticks(range(len(categories)))
    ax.set_xticklabels(categories, rotation=35, ha="right")
    ax.set_ylabel(METRIC_LABELS.get(metric, metric))
    ax.set_title(f"{METRIC_LABELS.get(metric, metric)} per category, {cell.label} (shaded: seen in training)")
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    _save(fig, path)


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    _pyplot().close(fig)
