"""Study reports: paper-style tables, plots and a self-contained HTML page from ``results.json``.

``results.json`` (written by :mod:`pipelines.study`) holds every number of a study::

    {"study": name, "config": {...}, "dataset": {"id": ..., "root": ...},
     "runs": {model: {"run_dir": ..., "config_id": ..., "dataset_id": ...}},
     "metrics": ["iou", "chamfer_l1", "normal_consistency", "fscore"],
     "records": [{"model", "category", "object", "seen": bool, "views": n, "viewpoints": regime,
                  "iou", "chamfer_l1", "normal_consistency", "fscore", ..., "failed": bool}],
     "qualitative": [{"category", "object", "inputs": png, "meshes": {model: png}}]}

Everything here is recomputed from that file alone (``3d43d report STUDY_DIR``), so a report can
be rebuilt or restyled without re-running anything.  Chamfer-L1 is reported in OccNet's table unit
(one tenth of the maximal edge of the unit cube as 1); every table header says so.
"""

from __future__ import annotations

import base64
import html
import json
import math
import re
import statistics
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator

from core.atomic import write_text
from core.errors import InputError
from recon.config import MODEL_DISPLAY_NAMES

#: axis labels of the plotted metrics
METRIC_LABELS: dict[str, str] = {"iou": "IoU", "fscore": "F-score@1%"}

#: models in the paper's column order.
MODEL_ORDER = tuple(MODEL_DISPLAY_NAMES)


def load_results(study_dir: str | Path) -> dict[str, Any]:
    """Read ``STUDY_DIR/results.json``; InputError if missing or malformed."""
    path = Path(study_dir) / "results.json"
    if not path.is_file():
        raise InputError("no results.json here: run the study first (3d43d study FILE)", path.parent)
    try:
        results = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise InputError(f"not valid JSON: {exc}", path) from None
    for key in ("records", "runs"):
        if key not in results:
            raise InputError(f"missing key {key!r}", path)
    return results


def ordered_models(models: Iterable[str]) -> list[str]:
    """Models in the paper's column order, each followed by its refinement variants ("<model>+refine-<v>")."""
    from recon.refinement import base_label

    models = set(models)
    bases = {base_label(m) for m in models}
    order = [m for m in MODEL_ORDER if m in bases] + sorted(bases - set(MODEL_ORDER))
    return [x for base in order for x in [base] + sorted(m for m in models if m.startswith(base + "+refine-"))
            if x in models]


def model_label(model: str) -> str:
    """Display name: "3D43D", "3D43D + refine (sil+depth)"."""
    base, refined, variant = model.partition("+refine-")
    name = MODEL_DISPLAY_NAMES.get(base, base)
    return f"{name} + refine ({variant})" if refined else name


def _mean(values: list[float]) -> float:
    return sum(values) / len(values) if values else float("nan")


@dataclass(frozen=True)
class Cell:
    """One evaluation setting: a number of input views under one viewpoint regime."""

    views: int
    viewpoints: str

    @property
    def label(self) -> str:
        noun = "view" if self.views == 1 else "views"
        return f"{self.views} {noun}" + ("" if self.viewpoints == "default" else f", {self.viewpoints} viewpoints")


def cells(records: list[dict]) -> list[Cell]:
    found = {Cell(int(r["views"]), str(r.get("viewpoints", "default"))) for r in records}
    return sorted(found, key=lambda c: (c.viewpoints != "default", c.viewpoints, c.views))


def cell_values(records: list[dict], metric: str, cell: Cell, seen: bool | None = None) -> Iterator[tuple[dict, float]]:
    """``(record, value)`` of every record of one cell (optionally seen/unseen only) that has a
    value of ``metric`` (NaN and absent values are skipped)."""
    for r in records:
        if int(r["views"]) != cell.views or str(r.get("viewpoints", "default")) != cell.viewpoints:
            continue
        if seen is not None and bool(r.get("seen")) != seen:
            continue
        value = r.get(metric)
        if value is None or (isinstance(value, float) and math.isnan(value)):
            continue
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
        table[category][model] = _mean(values)
    return dict(table)


def paper_table(records: list[dict], cell: Cell, seen: bool | None) -> str:
    """A markdown table laid out like the paper's: categories as rows, metric groups × models.

    The mean row averages the per-category means (the paper's convention: every category counts
    once, whatever its number of objects); Chamfer-L1 is shown in OccNet's table unit.
    """
    from recon.tables import METRIC_GROUPS, MetricGroup
    from recon.tables import paper_table as format_table

    groups = METRIC_GROUPS + (MetricGroup("fscore", "F-score@1% ↑"),)
    models = ordered_models({r["model"] for r in records})
    values: dict[str, dict[str, dict[str, float]]] = {}
    for g in groups:
        per_category = category_means(records, g.key, cell, seen)
        values[g.key] = {m: {c: row[m] for c, row in per_category.items() if m in row} for m in models}
    categories = sorted({c for per_model in values.values() for by_cat in per_model.values() for c in by_cat})
    if not categories:
        return "_no results_\n"
    return format_table(values, [(c, c) for c in categories], [(m, model_label(m)) for m in models], groups)


def headline(records: list[dict], seen: bool | None = False, metric: str = "iou") -> dict[str, dict[str, float]]:
    """``{cell label: {model: mean over categories}}`` — the numbers the README quotes."""
    out: dict[str, dict[str, float]] = {}
    for cell in cells(records):
        table = category_means(records, metric, cell, seen)
        models = ordered_models({m for t in table.values() for m in t})
        out[cell.label] = {
            x: _mean([t[x] for t in table.values() if x in t]) for x in models
        }
    return out


def generalization_section(records: list[dict], metric: str = "iou") -> list[str]:
    """Markdown: each model's seen and unseen mean per cell and the share of it kept on unseen
    categories (none unless the study has both kinds)."""
    if {bool(r.get("seen")) for r in records} != {True, False}:
        return []
    seen, unseen = headline(records, True, metric), headline(records, False, metric)
    label = METRIC_LABELS.get(metric, metric)
    models = ordered_models({r["model"] for r in records})
    lines = [
        "## Seen vs unseen categories",
        "",
        f"Mean {label} over the seen categories (new objects of the training categories) and over the "
        "unseen ones, and the share kept (unseen ÷ seen). The two sets are different categories, so "
        "the share mixes generalization with how hard each set is; the paper's measure of that is one "
        "model trained on every category against one trained on a few (seen-categories and "
        "unseen-categories studies). Each cell: seen / unseen (kept).",
        "",
        "| input | " + " | ".join(model_label(m) for m in models) + " |",
        "|---|" + "---:|" * len(models),
    ]
    for cell in seen:
        row = []
        for model in models:
            a, b = seen[cell].get(model, float("nan")), unseen.get(cell, {}).get(model, float("nan"))
            kept = b / a if a > 0 else float("nan")
            row.append(f"{_fixed(a, 3)} / {_fixed(b, 3)} ({'—' if _nan(kept) else f'{kept:.0%}'})")
        lines.append(f"| {cell} | " + " | ".join(row) + " |")
    return lines + [""]


def _fixed(value: float, digits: int) -> str:
    return "—" if _nan(value) else f"{value:.{digits}f}"


def failure_counts(records: list[dict]) -> dict[str, int]:
    counts: dict[str, int] = defaultdict(int)
    for r in records:
        if r.get("failed"):
            counts[r["model"]] += 1
    return dict(counts)


def _nan(value: Any) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


# --------------------------------------------------------------------------------------------
# The report itself.
# --------------------------------------------------------------------------------------------


def _sections(records: list[dict]) -> list[tuple[str, Cell, bool | None]]:
    out = []
    for cell in cells(records):
        seen_values = {bool(r.get("seen")) for r in records}
        for seen in (True, False):
            if seen in seen_values:
                out.append((f"{'Seen' if seen else 'Unseen'} categories, {cell.label}", cell, seen))
    return out


def build_report(study_dir: str | Path, paper_tables: tuple[str, ...] | None = None) -> dict[str, Path]:
    """Write ``report.md``, ``report.html`` and ``plots/*.png`` from ``results.json``.

    ``paper_tables``: the paper's tables to set beside the study's numbers (None: those the study
    config names, :attr:`pipelines.study_config.StudyConfig.paper_tables`).
    """
    from pipelines.differences import differences_section, regime_section
    from pipelines.paper import paper_section, resolve_paper_tables
    from pipelines.plots import write_plots

    study_dir = Path(study_dir)
    results = load_results(study_dir)
    if paper_tables is None:
        paper_tables = tuple(results.get("config", {}).get("paper_tables", ()))
    resolve_paper_tables(paper_tables)  # an unknown name fails before anything is written
    records = results["records"]
    if not records:
        raise InputError("results.json has no records", study_dir / "results.json")
    plots = write_plots(records, study_dir)

    md = [f"# Study `{results.get('study', study_dir.name)}`", ""]
    ds = results.get("dataset", {})
    md += [
        f"Data set `{ds.get('id', '?')}` ({ds.get('description', '')}); models: "
        + ", ".join(model_label(m) for m in ordered_models(results["runs"]))
        + f"; generated {results.get('generated', '')}.",
        "",
        "Chamfer-L1 is in OccNet's table unit (×10: one tenth of the largest bounding-box edge as 1); "
        "F-score at 1% of the unit cube. Means average the per-category means. Bold: best of the group. "
        "Empty or failed predictions count with OccNet's worst-case values.",
        "",
    ]
    md += provenance_lines(results.get("provenance"))
    failures = failure_counts(records)
    if failures:
        md += ["Failed/empty predictions (counted with OccNet's worst-case values): "
               + ", ".join(f"{model_label(m)}: {n}" for m, n in failures.items()), ""]
    for title, cell, seen in _sections(records):
        md += [f"## {title}", "", paper_table(records, cell, seen)]
    md += paper_section(records, paper_tables)
    md += generalization_section(records)
    md += differences_section(records)
    md += regime_section(records, results.get("config", {}).get("evaluation", {}).get("viewpoints"))
    md += reprojection_section(records)
    md += timing_section(records)
    md += ["## Plots", ""]
    for title, path in plots:
        md += [f"### {title}", "", f"![{title}]({path.relative_to(study_dir).as_posix()})", ""]
    quali = results.get("qualitative", [])
    if quali:
        md += ["## Qualitative results", "",
               "Each figure: the input views (top row), then each model's mesh rendered by our renderer from 5 orbit views.", ""]
        for q in quali:
            rel = Path(q["figure"]).as_posix()
            md += [f"### {q['category']} / {q['object']} ({'seen' if q.get('seen') else 'unseen'})", "", f"![{q['object']}]({rel})", ""]
    md_text = "\n".join(md)
    write_text(study_dir / "report.md", md_text)
    write_text(study_dir / "report.html", markdown_to_html(md_text, study_dir, title=f"Study {results.get('study', '')}"))
    return {"md": study_dir / "report.md", "html": study_dir / "report.html"}


def provenance_lines(provenance: dict[str, Any] | None) -> list[str]:
    """Machine, code commit, command and wall time per stage, as report lines (none for old results)."""
    if not provenance:
        return []
    from pipelines.provenance import machine_line

    lines = [f"{machine_line({**provenance['machine'], 'commit': provenance.get('commit')})}. "
             f"Command: `{provenance.get('command') or '?'}`.", ""]
    stages = provenance.get("stages") or []
    if stages:
        lines += ["Wall time per stage (a stage cached from an earlier run shows when it finished, and with which "
                  "code when its record says; older records do not): "
                  + "; ".join(_stage_time(s) for s in stages if s.get("seconds") is not None) + ".", ""]
    return lines


def _present(values: list[Any]) -> list[float]:
    """The values that are there (not None, not NaN), as floats."""
    return [float(v) for v in values if not _nan(v)]


def _stage_time(stage: dict[str, Any]) -> str:
    when = stage["finished"][:16] + (f", code {stage['code']}" if stage.get("code") else "")
    return f"{stage['kind']} {stage['name']} {stage['seconds'] / 60:.1f} min ({when})"


def reprojection_section(records: list[dict]) -> list[str]:
    """Markdown: how well the reprojection score predicts 3D IoU, and what refinement did."""
    scored = [r for r in records if not _nan(r.get("reproj_iou"))]
    if not scored:
        return []
    lines = ["## Reprojection score and refinement", "",
             "`reproj IoU`: mask IoU of the mesh against its own input views (no ground truth). ρ: Spearman rank "
             "correlation across objects between the reprojection IoU and the 3D IoU (1: the score orders objects "
             "exactly as the ground truth does). `kept`: refined meshes the guard kept (score improved, inside the cube). "
             "Pose errors (mean over the views, against the true cameras): the rotation, the camera centre's "
             "distance from the true one as a percentage of its distance to the object, and the reprojection error: "
             "how far (pixels of the input views) ground-truth surface points land from where the true camera puts "
             "them; a pose-refined row gives them after refinement, the others as given.",
             "", "| cell | model | objects | 3D IoU | F-score | reproj IoU | ρ(reproj IoU, 3D IoU) | kept | rotation error ° "
             "| centre error % | reprojection error px |", "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for cell in cells(scored):
        in_cell = [r for r in scored if int(r["views"]) == cell.views and str(r.get("viewpoints", "default")) == cell.viewpoints]
        for model in ordered_models({r["model"] for r in in_cell}):
            rs = [r for r in in_cell if r["model"] == model]
            kept = [r for r in rs if "refine_accepted" in r]
            rotation, centre, pixels = (_present([r.get(before) if _nan(r.get(after)) else r.get(after) for r in rs])
                                        for before, after in (("pose_error_deg", "pose_error_after_deg"),
                                                              ("centre_error", "centre_error_after"),
                                                              ("pose_error_px", "pose_error_px_after")))
            lines.append(
                f"| {cell.label} | {model_label(model)} | {len(rs)} | {_mean([float(r['iou']) for r in rs]):.3f} | "
                f"{_mean([float(r['fscore']) for r in rs]):.3f} | {_mean([float(r['reproj_iou']) for r in rs]):.3f} | "
                f"{_rho([float(r['reproj_iou']) for r in rs], [float(r['iou']) for r in rs])} | "
                + (f"{sum(bool(r['refine_accepted']) for r in kept)}/{len(kept)}" if kept else "—") + " | "
                + (f"{_mean(rotation):.2f}" if rotation else "—") + " | "
                + (f"{100 * _mean(centre):.2f}" if centre else "—") + " | "
                + (f"{_mean(pixels):.2f}" if pixels else "—") + " |")
    return lines + [""]


def timing_section(records: list[dict]) -> list[str]:
    """Markdown: median seconds per object of prediction, metrics and refinement (none for
    results written before records carried them)."""
    from recon.metrics import TIMING_COLUMNS

    timed = [r for r in records if not r.get("failed") and not _nan(r.get("predict_s"))]
    if not timed:
        return []
    lines = ["## Time per object", "",
             "Median wall-clock seconds one object took in its evaluation worker, under whatever else ran "
             "(the study's other workers included): the prediction with mesh extraction, the metrics, and "
             "one refinement. A refined column's prediction is its base model's. Failed objects are left out.",
             "", "| cell | model | objects | prediction s | metrics s | refinement s |", "|---|---|---:|---:|---:|---:|"]
    for cell in cells(timed):
        in_cell = [r for r, _ in cell_values(timed, "predict_s", cell)]
        for model in ordered_models({r["model"] for r in in_cell}):
            rs = [r for r in in_cell if r["model"] == model]
            lines.append(f"| {cell.label} | {model_label(model)} | {len(rs)} | "
                         + " | ".join(_fixed(_median([r.get(k) for r in rs]), 1) for k in TIMING_COLUMNS)
                         + " |")
    return lines + [""]


def _median(values: list[Any]) -> float:
    finite = _present(values)
    return statistics.median(finite) if finite else float("nan")


def _rho(x: list[float], y: list[float]) -> str:
    from recon.refinement import spearman

    value = spearman(x, y)
    return "—" if _nan(value) else f"{value:.2f}"


def slug(text: str) -> str:
    """``text`` as a file-name part (runs of other characters become ``-``)."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "-", text).strip("-") or "default"


def _inline(text: str) -> str:
    text = html.escape(text)
    text = re.sub(r"\*\*(.+?)\*\*", r"<b>\1</b>", text)
    return re.sub(r"`(.+?)`", r"<code>\1</code>", text)


def markdown_to_html(md_text: str, base: Path, title: str) -> str:
    """Render the small markdown subset the report uses; images are embedded as base64."""
    out = [f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>",
           "<style>body{font-family:sans-serif;max-width:1200px;margin:2em auto;padding:0 1em}"
           "table{border-collapse:collapse;font-size:12px;margin-bottom:1.5em}td,th{border:1px solid #ccc;padding:2px 6px;text-align:right}"
           "td:first-child,th:first-child{text-align:left}img{max-width:100%}</style></head><body>"]
    table: list[list[str]] = []

    def flush_table() -> None:
        if not table:
            return
        out.append("<table><tr>" + "".join(f"<th>{_inline(c)}</th>" for c in table[0]) + "</tr>")
        for row in table[2:]:
            out.append("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in row) + "</tr>")
        out.append("</table>")
        table.clear()

    for line in md_text.splitlines():
        if line.startswith("|"):
            table.append([c.strip() for c in line.strip().strip("|").split("|")])
            continue
        flush_table()
        image = re.fullmatch(r"!\[(.*)\]\((.+)\)", line.strip())
        if image:
            path = base / image.group(2)
            if path.is_file():
                data = base64.b64encode(path.read_bytes()).decode()
                out.append(f"<p><img alt='{html.escape(image.group(1))}' src='data:image/png;base64,{data}'></p>")
            else:
                out.append(f"<p><i>missing image {html.escape(image.group(2))}</i></p>")
        elif line.startswith("#"):
            level = len(line) - len(line.lstrip("#"))
            out.append(f"<h{level}>{_inline(line[level:].strip())}</h{level}>")
        elif line.strip():
            out.append(f"<p>{_inline(line)}</p>")
    flush_table()
    out.append("</body></html>")
    return "\n".join(out)
