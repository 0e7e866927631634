"""A study's records (``results.json``) and the aggregates every report part reads from them.

``results.json`` (written by :mod:`pipelines.study`) holds every number of a study::

    {"study": name, "config": {...}, "dataset": {"id": ..., "root": ...},
     "runs": {model: {"run_dir": ..., "config_id": ..., "dataset_id": ...}},
     "metrics": ["iou", "chamfer_l1", "normal_consistency", "fscore"],
     "records": [{"model", "category", "object", "seen": bool, "views": n, "viewpoints": regime,
                  "iou", "chamfer_l1", "normal_consistency", "fscore", ..., "failed": bool}],
     "qualitative": [{"category", "object", "inputs": png, "meshes": {model: png}}]}

A record's cell is :meth:`recon.records.Cell.of` (records of older code without a regime, or
with ``default``, are in the ``all`` regime); a model with a refinement variant is labelled as
the evaluation labels it (:func:`recon.records.refined_label`). The report (:mod:`pipelines.report`),
its differences, plots and paper comparison, and the sweep all aggregate through this module.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any, Iterable, Iterator

from core.errors import InputError
from recon.config import MODEL_DISPLAY_NAMES
from recon.records import ALL_VIEWS, Cell, base_label, read_regime, refines, split_label

#: axis labels of the plotted metrics
METRIC_LABELS: dict[str, str] = {"iou": "IoU", "fscore": "F-score@1%"}

#: models in the paper's column order.
MODEL_ORDER = tuple(MODEL_DISPLAY_NAMES)


#: The keys of a record that say which object, model and cell it is (the others are its numbers).
RECORD_KEYS = ("model", "category", "object", "seen", "views", "viewpoints", "failed", "status", "refine_accepted",
               "refine_reason")
#: The keys every record needs (a report groups records by them).
REQUIRED_RECORD_KEYS = ("model", "category", "views")


def load_results(study_dir: str | Path) -> dict[str, Any]:
    """Read ``STUDY_DIR/results.json``; InputError if missing or malformed.

    A number given as ``null`` (the study writes NaN; a hand-edited or converted file may hold null)
    is read as NaN, a missing value, as every report part treats them."""
    path = Path(study_dir) / "results.json"
    if not path.is_file():
        raise InputError("no results.json here: run the study first (3d43d study FILE)", path.parent)
    try:
        results = json.loads(path.read_text(encoding="utf-8"))
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"not valid JSON: {exc}", path) from None
    if not isinstance(results, dict):
        raise InputError("expected a JSON object with 'records' and 'runs'", path)
    for key in ("records", "runs"):
        if key not in results:
            raise InputError(f"missing key {key!r}", path)
    if not isinstance(results["records"], list):
        raise InputError("'records' must be a list", path)
    results["records"] = [_checked_record(r, k, path) for k, r in enumerate(results["records"])]
    return results


def _checked_record(record: Any, index: int, path: Path) -> dict[str, Any]:
    """``record`` with its null numbers as NaN; InputError naming ``path`` and the record when it
    lacks a key the report groups by or holds a number that is not one."""
    if not isinstance(record, dict):
        raise InputError(f"record {index} is not an object", path)
    for key in REQUIRED_RECORD_KEYS:
        if record.get(key) is None:
            raise InputError(f"record {index} has no {key!r}", path)
    if isinstance(record["views"], bool) or not isinstance(record["views"], int):
        raise InputError(f"record {index}: 'views' must be a whole number, got {record['views']!r}", path)
    out = dict(record)
    for key, value in record.items():
        if key in RECORD_KEYS:
            continue
        if value is None:
            out[key] = float("nan")
        elif isinstance(value, bool) or not isinstance(value, (int, float)):
            raise InputError(f"record {index}: {key!r} must be a number or null, got {value!r}", path)
    return out


def ordered_models(models: Iterable[str]) -> list[str]:
    """Models in the paper's column order, each followed by its refinement variants ("<model>+refine-<v>")."""
    models = set(models)
    bases = {base_label(m) for m in models}
    order = [m for m in MODEL_ORDER if m in bases] + sorted(bases - set(MODEL_ORDER))
    return [x for base in order for x in [base] + sorted(m for m in models if refines(m, base)) if x in models]


def model_label(model: str) -> str:
    """Display name: "3D43D", "3D43D + refine (sil+depth)"."""
    base, variant = split_label(model)
    name = MODEL_DISPLAY_NAMES.get(base, base)
    return f"{name} + refine ({variant})" if variant else name


def model_sees(model: str) -> str:
    """What a column's reconstruction used of the input views: "RGB only" for a model (as the paper's),
    its evidence's description for a refinement ("RGB + exact masks + noisy depth")."""
    from render.inverse.evidence import MODEL_SEES, Evidence

    _, variant = split_label(model)
    return Evidence.parse(variant).sees if variant else MODEL_SEES


def mean(values: list[float]) -> float:
    """The plain mean (NaN of nothing)."""
    return sum(values) / len(values) if values else float("nan")


def is_missing(value: Any) -> bool:
    """None or NaN."""
    return value is None or (isinstance(value, float) and math.isnan(value))


def cells(records: list[dict]) -> list[Cell]:
    """The cells of the records in report order: the ``all`` regime first, then by regime and views."""
    found = {Cell.of(r) for r in records}
    return sorted(found, key=lambda c: (c.viewpoints != ALL_VIEWS, c.viewpoints, c.views))


def in_cell(records: list[dict], cell: Cell, seen: bool | None = None) -> Iterator[dict]:
    """The records of one cell (optionally seen/unseen only)."""
    for r in records:  # compared field by field: this runs for every record of every bootstrap input
        if (int(r["views"]) == cell.views and read_regime(r.get("viewpoints")) == cell.viewpoints
                and (seen is None or bool(r.get("seen")) == seen)):
            yield r


def cell_values(records: list[dict], metric: str, cell: Cell, seen: bool | None = None) -> Iterator[tuple[dict, float]]:
    """``(record, value)`` of every record of one cell (optionally seen/unseen only) that has a
    value of ``metric`` (NaN and absent values are skipped)."""
    for r in in_cell(records, cell, seen):
        value = r.get(metric)
        if not is_missing(value):
            yield r, float(value)


def category_means(
    records: list[dict], metric: str, cell: Cell, seen: bool | None = None
) -> dict[str, dict[str, float]]:
    """``{category: {model: mean metric}}`` over objects of one cell (optionally seen/unseen only)."""
    groups: dict[tuple[str, str], list[float]] = defaultdict(list)
    for r, value in cell_values(records, metric, cell, seen):
        groups[(r["category"], r["model"])].append(value)
    table: dict[str, dict[str, float]] = defaultdict(dict)
    for (category, model), values in groups.items():
        table[category][model] = mean(values)
    return dict(table)


def headline(records: list[dict], seen: bool | None = False, metric: str = "iou") -> dict[str, dict[str, float]]:
    """``{cell label: {model: mean over categories}}`` — the numbers the README quotes."""
    out: dict[str, dict[str, float]] = {}
    for cell in cells(records):
        table = category_means(records, metric, cell, seen)
        models = ordered_models({m for t in table.values() for m in t})
        out[cell.label] = {x: mean([t[x] for t in table.values() if x in t]) for x in models}
    return out
