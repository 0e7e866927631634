"""Paired differences between a study's models, with bootstrap confidence intervals.

Two models evaluated on the same test objects differ, in a report's mean row, by

    Δ = (1 / C) · Σ_c (1 / n_c) · Σ_{o ∈ c} (a_o − b_o)

(the mean over categories of the per-category mean of per-object differences; the paper's
convention, :func:`pipelines.records.category_means`).  Its 95% interval comes from a paired,
stratified bootstrap: the test objects of each category are drawn again with replacement, the
same draw for both models, and Δ recomputed.  It answers "would other test objects of the same
categories order these models the same way?".  It does **not** cover training noise: another
training seed gives another model, and that spread comes on top (another seed moved 3D43D's
five-view mean unseen IoU by up to 0.034 under the colour-jittered ``cpu`` preset of 2026-12-17,
and today's preset's three seeds span 0.009: ``docs/results/gap/report.md``).
:func:`pooled_records` averages several such trainings per object.

Which pairs: consecutive models in the paper's column order (OccNet-v − OccNet, P+C − P,
3D43D − P+C, ...), and each refinement variant against the model it refines.  Where a study
evaluates several viewpoint regimes, each model is also compared with itself: each regime
against the first (:func:`regime_differences`).
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass

import numpy as np

from core.errors import InputError
from pipelines.records import METRIC_LABELS, cell_values, cells, model_label, ordered_models
from recon.records import Cell, base_label


#: bootstrap draws of every interval a report shows
RESAMPLES = 2000

#: below this many test objects per category a report warns that the interval is too narrow
#: (a percentile bootstrap of n values spreads like the sample's standard error times
#: sqrt((n - 1) / n) and cannot see values the sample missed)
FEW_OBJECTS = 8


@dataclass(frozen=True)
class Interval:
    """A mean of per-category means with its stratified bootstrap interval."""

    value: float
    """Mean over categories of the per-category mean (of one model's values, or of per-object
    differences); every category weighs 1 / ``categories``, as in a report's mean row."""
    low: float
    """Lower end of the bootstrap interval."""
    high: float
    """Upper end of the bootstrap interval."""
    objects: int
    """Test objects that entered it."""
    categories: int
    """Categories with at least one such object."""

    @property
    def resolved(self) -> bool:
        """True when the interval excludes zero (for a difference: the test objects order the two)."""
        return self.low > 0.0 or self.high < 0.0


@dataclass(frozen=True)
class Difference:
    """``model − baseline`` of one metric in one cell, over the objects both evaluated."""

    model: str
    """The model whose metric is the first term (e.g. ``3d43d``)."""
    baseline: str
    """The model subtracted (e.g. ``p+c``)."""
    cell: Cell
    """The number of input views and the viewpoint regime compared."""
    seen: bool | None
    """Seen categories only (True), unseen only (False), or all (None)."""
    interval: Interval
    """The mean difference and its interval."""


def _per_object(records: list[dict], model: str, cell: Cell, seen: bool | None, metric: str) -> dict[tuple[str, str], float]:
    return {(r["category"], r["object"]): value
            for r, value in cell_values(records, metric, cell, seen) if r["model"] == model}


def paired_difference(
    records: list[dict],
    model: str,
    baseline: str,
    cell: Cell,
    seen: bool | None = None,
    metric: str = "iou",
    resamples: int = RESAMPLES,
    level: float = 0.95,
    seed: int = 0,
) -> Difference | None:
    """``model − baseline`` over the objects both evaluated in ``cell``; None when they share none.

    Args:
        records: ``results.json`` records (one per model, object, views and viewpoint regime).
        resamples: bootstrap draws (each draws every category's objects again, with replacement).
        level: coverage of the percentile interval, in (0, 1).
        seed: of the bootstrap's random generator (the report is reproducible).
    """
    _check_bootstrap(resamples, level)
    known = {r["model"] for r in records}
    for name in (model, baseline):
        if name not in known:
            raise InputError(f"no records of model {name!r} (have {', '.join(sorted(known)) or 'none'})")
    a = _per_object(records, model, cell, seen, metric)
    b = _per_object(records, baseline, cell, seen, metric)
    found = paired_interval(a, b, resamples, level, seed)
    return None if found is None else Difference(model, baseline, cell, seen, found)


def paired_interval(
    a: dict[tuple[str, str], float],
    b: dict[tuple[str, str], float],
    resamples: int = RESAMPLES,
    level: float = 0.95,
    seed: int = 0,
) -> Interval | None:
    """``a − b`` over the objects both have (keys ``(category, object)``): the mean of
    per-category mean differences and its paired, stratified bootstrap interval; None when they
    share no object.  The test behind every difference a report shows, also between two runs
    of one model (a sweep's variant against its baseline)."""
    _check_bootstrap(resamples, level)
    return _stratified_bootstrap(_paired(a, b), resamples, level, seed)


@dataclass(frozen=True)
class RegimeDifference:
    """One model's ``regime − reference`` of one metric: the same test objects and number of
    views, the views drawn from another viewpoint regime (:mod:`recon.views`)."""

    model: str
    """The model evaluated in both regimes."""
    views: int
    """Number of input views in both."""
    regime: str
    """The viewpoint regime whose metric is the first term (e.g. ``elevation:50:75``)."""
    reference: str
    """The regime subtracted: the study's first (e.g. the training band ``elevation:15:40``)."""
    seen: bool | None
    """Seen categories only (True), unseen only (False), or all (None)."""
    interval: Interval
    """The mean difference over the objects evaluated in both regimes, and its interval."""


def regime_differences(
    records: list[dict], regimes: list[str] | None = None, metric: str = "iou", seed: int = 0
) -> list[RegimeDifference]:
    """Every model's difference of each regime from the first of ``regimes`` (None: the records'
    regimes in report order), per number of views and seen/unseen kind; none with one regime."""
    present = list(dict.fromkeys(c.viewpoints for c in cells(records)))
    regimes = [r for r in (regimes or present) if r in present]
    if len(regimes) < 2:
        return []
    reference = regimes[0]
    out: list[RegimeDifference] = []
    for seen in sorted({bool(r.get("seen")) for r in records}):
        for model in ordered_models({r["model"] for r in records}):
            for views in sorted({int(r["views"]) for r in records}):
                b = _per_object(records, model, Cell(views, reference), seen, metric)
                for regime in regimes[1:]:
                    a = _per_object(records, model, Cell(views, regime), seen, metric)
                    found = _stratified_bootstrap(_paired(a, b), RESAMPLES, 0.95, seed)
                    if found is not None:
                        out.append(RegimeDifference(model, views, regime, reference, seen, found))
    return out


def _paired(a: dict[tuple[str, str], float], b: dict[tuple[str, str], float]) -> dict[str, list[float]]:
    """``{category: [a − b of each object both have]}``."""
    by_category: dict[str, list[float]] = defaultdict(list)
    for key in sorted(a.keys() & b.keys()):
        by_category[key[0]].append(a[key] - b[key])
    return by_category


def mean_interval(
    records: list[dict],
    model: str,
    cell: Cell,
    seen: bool | None = None,
    metric: str = "iou",
    resamples: int = RESAMPLES,
    level: float = 0.95,
    seed: int = 0,
) -> Interval | None:
    """The mean row's value of ``model`` in ``cell`` with a stratified bootstrap interval (each
    category's objects drawn again); None when the model has no value there.

    The same bootstrap as :func:`paired_difference`, on one model's values instead of differences;
    two overlapping intervals do not mean that two models are tied (the paired difference is the
    test of that).
    """
    _check_bootstrap(resamples, level)
    by_category: dict[str, list[float]] = defaultdict(list)
    for (category, _), value in sorted(_per_object(records, model, cell, seen, metric).items()):
        by_category[category].append(value)
    return _stratified_bootstrap(by_category, resamples, level, seed)


def _check_bootstrap(resamples: int, level: float) -> None:
    if not 0.0 < level < 1.0:
        raise InputError(f"level must lie in (0, 1), got {level}")
    if resamples < 1:
        raise InputError(f"resamples must be at least 1, got {resamples}")


def _stratified_bootstrap(
    by_category: dict[str, list[float]], resamples: int, level: float, seed: int
) -> Interval | None:
    """The mean of category means of ``{category: values}`` and its interval; None without values.

    Every draw takes each category's values again with replacement (its size kept), so each
    category keeps its weight 1 / categories.
    """
    if not by_category:
        return None
    rng = np.random.default_rng(seed)
    draws = np.zeros(resamples)
    estimate = 0.0
    for category in sorted(by_category):
        values = np.asarray(by_category[category], dtype=float)
        estimate += values.mean()
        draws += values[rng.integers(0, len(values), size=(resamples, len(values)))].mean(axis=1)
    n_categories = len(by_category)
    draws /= n_categories
    tail = (1.0 - level) / 2.0
    low, high = np.quantile(draws, [tail, 1.0 - tail])
    return Interval(float(estimate / n_categories), float(low), float(high),
                    sum(len(v) for v in by_category.values()), n_categories)


def without_categories(records: list[dict], categories: set[str] | list[str]) -> list[dict]:
    """``records`` less those of ``categories``: a difference with one category left out shows
    whether that category alone carries it (every category weighs 1 / categories, so one strong
    category can move a mean of ten)."""
    dropped, known = set(categories), {r["category"] for r in records}
    missing = sorted(dropped - known)
    if missing:
        raise InputError(f"no records of category {', '.join(map(repr, missing))} "
                         f"(have {', '.join(sorted(known)) or 'none'})")
    return [r for r in records if r["category"] not in dropped]


def pooled_records(runs: list[list[dict]], metric: str = "iou") -> list[dict]:
    """One record per (model, object, views, viewpoints) with ``metric`` averaged over ``runs``
    (e.g. the same study trained with several seeds), kept where every run has a value.

    Its paired differences are those of the seed mean of each object: training noise shrinks
    with the number of runs, and the bootstrap over test objects still sees only the objects.
    """
    if not runs:
        raise InputError("no runs to pool")
    values: dict[tuple, list[float]] = defaultdict(list)
    for records in runs:
        for cell in cells(records):
            for r, value in cell_values(records, metric, cell):
                values[(r["model"], r["category"], r["object"], cell.views, cell.viewpoints,
                        bool(r.get("seen")))].append(value)
    pooled = [{"model": k[0], "category": k[1], "object": k[2], "views": k[3], "viewpoints": k[4],
               "seen": k[5], metric: float(np.mean(v)), "runs": len(v)}
              for k, v in sorted(values.items()) if len(v) == len(runs)]
    if not pooled:
        raise InputError(f"the {len(runs)} runs share no object with a value of {metric!r}")
    return pooled


#: pairs shown besides the consecutive ones when both models are there: the single-view-trained
#: 3D43D against OccNet is the paper's Table 2 comparison.
EXTRA_PAIRS: tuple[tuple[str, str], ...] = (("3d43d-sv", "occnet"),)


def compared_pairs(models: set[str] | list[str]) -> list[tuple[str, str]]:
    """``(model, baseline)`` pairs a report shows: consecutive base models in the paper's column
    order, then :data:`EXTRA_PAIRS`, then each refinement variant against its base."""
    ordered = ordered_models(models)
    bases = [m for m in ordered if base_label(m) == m]
    pairs = list(zip(bases[1:], bases[:-1]))
    pairs += [p for p in EXTRA_PAIRS if set(p) <= set(bases) and p not in pairs]
    pairs += [(m, base_label(m)) for m in ordered if base_label(m) != m]
    return pairs


def model_differences(records: list[dict], metric: str = "iou", seed: int = 0) -> list[Difference]:
    """Every :func:`compared_pairs` difference, per cell and per seen/unseen kind present."""
    pairs = compared_pairs({r["model"] for r in records})
    kinds = sorted({bool(r.get("seen")) for r in records})
    out: list[Difference] = []
    for seen in kinds:
        for cell in cells(records):
            for model, baseline in pairs:
                d = paired_difference(records, model, baseline, cell, seen, metric, seed=seed)
                if d is not None:
                    out.append(d)
    return out


def differences_section(records: list[dict], metric: str = "iou") -> list[str]:
    """Markdown lines: one table of paired differences (none when the study has one model)."""
    found = model_differences(records, metric)
    if not found:
        return []
    lines = [
        "## Differences between models",
        "",
        f"Mean {METRIC_LABELS.get(metric, metric)} difference over the test objects both models evaluated (mean of per-category "
        "means), with a 95% paired bootstrap interval that draws each category's objects again "
        f"({RESAMPLES} draws). *resolved*: the interval excludes zero. The interval covers the choice of test "
        "objects only, not training noise: another training seed moved 3D43D's five-view mean unseen "
        "IoU by up to 0.034 under the colour-jittered cpu preset of 2026-12-17, and today's preset's three "
        "seeds span 0.009 (the gap study, docs/results/gap/report.md).",
        "",
        "| categories | views | difference | Δ | 95% interval | objects | resolved |",
        "|---|---|---|---:|---|---:|---|",
    ]
    for d in found:
        lines.append(
            f"| {_kind(d.seen)} | {d.cell.label} | {model_label(d.model)} − {model_label(d.baseline)} | "
            f"{_interval_cells(d.interval)} |"
        )
    return lines + [""] + _few_objects_note([d.interval for d in found])


def regime_section(records: list[dict], regimes: list[str] | None = None, metric: str = "iou") -> list[str]:
    """Markdown lines: one table of :func:`regime_differences` (none with one regime)."""
    found = regime_differences(records, regimes, metric)
    if not found:
        return []
    lines = [
        "## Differences between viewpoint regimes",
        "",
        f"Each model's mean {METRIC_LABELS.get(metric, metric)} in a regime minus its mean in `{found[0].reference}` "
        "(the study's first regime), on the same test objects with the same number of views; 95% paired "
        f"bootstrap interval over test objects ({RESAMPLES} draws). *resolved*: the interval excludes zero.",
        "",
        "| categories | model | views | regime | Δ | 95% interval | objects | resolved |",
        "|---|---|---:|---|---:|---|---:|---|",
    ]
    for d in found:
        lines.append(
            f"| {_kind(d.seen)} | {model_label(d.model)} | {d.views} | `{d.regime}` | {_interval_cells(d.interval)} |"
        )
    return lines + [""] + _few_objects_note([d.interval for d in found])


def _interval_cells(interval: Interval) -> str:
    """``Δ | 95% interval | objects | resolved`` table cells."""
    return (f"{interval.value:+.3f} | [{interval.low:+.3f}, {interval.high:+.3f}] | {interval.objects} | "
            f"{'yes' if interval.resolved else 'no'}")


def _few_objects_note(intervals: list[Interval]) -> list[str]:
    """A warning line when some interval rests on fewer than :data:`FEW_OBJECTS` objects per category."""
    few = sorted({i.objects // i.categories for i in intervals if i.objects < FEW_OBJECTS * i.categories})
    if not few:
        return []
    counts = ", ".join(str(n) for n in few)
    return [f"Some rows rest on {counts} object(s) per category, fewer than {FEW_OBJECTS}: a bootstrap of so "
            "few objects cannot see the spread they miss, so read those intervals as too narrow.", ""]


def _kind(seen: bool | None) -> str:
    return "all" if seen is None else ("seen" if seen else "unseen")
