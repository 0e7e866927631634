"""Study reports: paper-style tables, plots and a self-contained HTML page from ``results.json``.

Everything here is recomputed from that file alone (``3d43d report STUDY_DIR``; its layout and
the aggregates: :mod:`pipelines.records`), so a report can be rebuilt or restyled without
re-running anything.  Chamfer-L1 is reported in OccNet's table unit (one tenth of the maximal
edge of the unit cube as 1); every table header says so.  :func:`build_report` writes the report
in named steps: the header, the per-cell tables, the sections of :mod:`pipelines.paper`,
:mod:`pipelines.differences` and this module, the plots (:mod:`pipelines.plots`) and the
qualitative figures; :mod:`pipelines.markdown` turns it into HTML.
"""

from __future__ import annotations

import statistics
from collections import defaultdict
from pathlib import Path
from typing import Any

from core.atomic import write_text
from core.errors import InputError
from pipelines.differences import differences_section, regime_section
from pipelines.markdown import markdown_to_html
from pipelines.paper import paper_section, resolve_paper_tables
from pipelines.plots import write_plots
from pipelines.provenance import machine_line
from pipelines.records import (
    METRIC_LABELS,
    cell_values,
    category_means,
    cells,
    headline,
    in_cell,
    is_missing,
    load_results,
    mean,
    model_label,
    model_sees,
    ordered_models,
)
from recon.metrics import TIMING_COLUMNS
from recon.records import Cell
from recon.refinement import spearman
from recon.tables import METRIC_GROUPS, MetricGroup
from recon.tables import paper_table as format_table


def paper_table(records: list[dict], cell: Cell, seen: bool | None) -> str:
    """A markdown table laid out like the paper's: categories as rows, metric groups × models.

    The mean row averages the per-category means (the paper's convention: every category counts
    once, whatever its number of objects); Chamfer-L1 is shown in OccNet's table unit.
    """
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
            row.append(f"{_fixed(a, 3)} / {_fixed(b, 3)} ({'—' if is_missing(kept) else f'{kept:.0%}'})")
        lines.append(f"| {cell} | " + " | ".join(row) + " |")
    return lines + [""]


def _fixed(value: float, digits: int) -> str:
    return "—" if is_missing(value) else f"{value:.{digits}f}"


def failure_counts(records: list[dict]) -> dict[str, int]:
    counts: dict[str, int] = defaultdict(int)
    for r in records:
        if r.get("failed"):
            counts[r["model"]] += 1
    return dict(counts)


# --------------------------------------------------------------------------------------------
# The report itself.
# --------------------------------------------------------------------------------------------


def _sections(records: list[dict]) -> list[tuple[str, Cell, bool | None]]:
    """``(title, cell, seen)`` of every per-cell table, in report order."""
    out = []
    seen_values = {bool(r.get("seen")) for r in records}
    for cell in cells(records):
        for seen in (True, False):
            if seen in seen_values:
                out.append((f"{'Seen' if seen else 'Unseen'} categories, {cell.label}", cell, seen))
    return out


def build_report(study_dir: str | Path, paper_tables: tuple[str, ...] | None = None) -> dict[str, Path]:
    """Write ``report.md``, ``report.html`` and ``plots/*.png`` from ``results.json``.

    ``paper_tables``: the paper's tables to set beside the study's numbers (None: those the study
    config names, :attr:`pipelines.study_config.StudyConfig.paper_tables`).
    """
    study_dir = Path(study_dir)
    results = load_results(study_dir)
    if paper_tables is None:
        paper_tables = tuple(results.get("config", {}).get("paper_tables", ()))
    resolve_paper_tables(paper_tables)  # an unknown name fails before anything is written
    records = results["records"]
    if not records:
        raise InputError("results.json has no records", study_dir / "results.json")
    plots = write_plots(records, study_dir)
    md = (header_lines(results, study_dir.name)
          + cell_tables(records)
          + paper_section(records, paper_tables)
          + generalization_section(records)
          + differences_section(records)
          + regime_section(records, results.get("config", {}).get("evaluation", {}).get("viewpoints"))
          + reprojection_section(records)
          + timing_section(records)
          + plot_lines(plots, study_dir)
          + qualitative_lines(results.get("qualitative", [])))
    md_text = "\n".join(md)
    write_text(study_dir / "report.md", md_text)
    write_text(study_dir / "report.html", markdown_to_html(md_text, study_dir, title=f"Study {results.get('study', '')}"))
    return {"md": study_dir / "report.md", "html": study_dir / "report.html"}


def header_lines(results: dict[str, Any], folder_name: str) -> list[str]:
    """The title, the data set and models, the units, the provenance and the failure counts."""
    ds = results.get("dataset", {})
    md = [f"# Study `{results.get('study', folder_name)}`", "",
          f"Data set `{ds.get('id', '?')}` ({ds.get('description', '')}); models: "
          + ", ".join(model_label(m) for m in ordered_models(results["runs"]))
          + f"; generated {results.get('generated', '')}.",
          "",
          "Chamfer-L1 is in OccNet's table unit (×10: one tenth of the largest bounding-box edge as 1); "
          "F-score at 1% of the unit cube. Means average the per-category means. Bold: best of the group. "
          "Empty or failed predictions count with OccNet's worst-case values.",
          ""]
    md += provenance_lines(results.get("provenance"))
    failures = failure_counts(results["records"])
    if failures:
        md += ["Failed/empty predictions (counted with OccNet's worst-case values): "
               + ", ".join(f"{model_label(m)}: {n}" for m, n in failures.items()), ""]
    return md


def cell_tables(records: list[dict]) -> list[str]:
    """A paper-style table per cell and seen/unseen kind."""
    md: list[str] = []
    for title, cell, seen in _sections(records):
        md += [f"## {title}", "", paper_table(records, cell, seen)]
    return md


def plot_lines(plots: list[tuple[str, Path]], study_dir: Path) -> list[str]:
    """The plots section: each plot under its title."""
    md = ["## Plots", ""]
    for title, path in plots:
        md += [f"### {title}", "", f"![{title}]({path.relative_to(study_dir).as_posix()})", ""]
    return md


def qualitative_lines(figures: list[dict[str, Any]]) -> list[str]:
    """The qualitative section: each figure under its object (none without figures)."""
    if not figures:
        return []
    md = ["## Qualitative results", "",
          "Each figure: the input views (top row), then each model's mesh rendered by our renderer from 5 orbit views.",
          "Each 3D scene (glTF binary, opens in any glTF viewer, no server): the ground truth (grey, or its own "
          "colours), then each model's mesh, left to right in the figure's row order.", ""]
    for q in figures:
        rel = Path(q["figure"]).as_posix()
        md += [f"### {q['category']} / {q['object']} ({'seen' if q.get('seen') else 'unseen'})", "", f"![{q['object']}]({rel})", ""]
        if q.get("scene"):
            md += [f"3D: [{Path(q['scene']).name}]({Path(q['scene']).as_posix()})", ""]
    return md


def provenance_lines(provenance: dict[str, Any] | None) -> list[str]:
    """Machine, code commit, command and wall time per stage, as report lines (none for old results)."""
    if not provenance:
        return []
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
    return [float(v) for v in values if not is_missing(v)]


def _stage_time(stage: dict[str, Any]) -> str:
    when = stage["finished"][:16] + (f", code {stage['code']}" if stage.get("code") else "")
    return f"{stage['kind']} {stage['name']} {stage['seconds'] / 60:.1f} min ({when})"


def reprojection_section(records: list[dict]) -> list[str]:
    """Markdown: how well the reprojection score predicts 3D IoU, and what refinement did."""
    scored = [r for r in records if not is_missing(r.get("reproj_iou"))]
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
              " `sees`: what the row's reconstruction used of the input views (the paper's models see RGB only; "
             "exact masks and depth are rendered with the data set, noisy depth has the sensor noise model of "
             "render/inverse/depth_noise.py).",
             "", "| cell | model | sees | objects | 3D IoU | F-score | reproj IoU | ρ(reproj IoU, 3D IoU) | kept "
             "| rotation error ° | centre error % | reprojection error px |",
             "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for cell in cells(scored):
        cell_records = list(in_cell(scored, cell))
        for model in ordered_models({r["model"] for r in cell_records}):
            rs = [r for r in cell_records if r["model"] == model]
            kept = [r for r in rs if "refine_accepted" in r]
            rotation, centre, pixels = (_present([r.get(before) if is_missing(r.get(after)) else r.get(after) for r in rs])
                                        for before, after in (("pose_error_deg", "pose_error_after_deg"),
                                                              ("centre_error", "centre_error_after"),
                                                              ("pose_error_px", "pose_error_px_after")))
            lines.append(
                f"| {cell.label} | {model_label(model)} | {model_sees(model)} | {len(rs)} | "
                f"{mean([float(r['iou']) for r in rs]):.3f} | "
                f"{mean([float(r['fscore']) for r in rs]):.3f} | {mean([float(r['reproj_iou']) for r in rs]):.3f} | "
                f"{_rho([float(r['reproj_iou']) for r in rs], [float(r['iou']) for r in rs])} | "
                + (f"{sum(bool(r['refine_accepted']) for r in kept)}/{len(kept)}" if kept else "—") + " | "
                + (f"{mean(rotation):.2f}" if rotation else "—") + " | "
                + (f"{100 * mean(centre):.2f}" if centre else "—") + " | "
                + (f"{mean(pixels):.2f}" if pixels else "—") + " |")
    return lines + [""]


def timing_section(records: list[dict]) -> list[str]:
    """Markdown: median seconds per object of prediction, metrics and refinement (none for
    results written before records carried them)."""
    timed = [r for r in records if not r.get("failed") and not is_missing(r.get("predict_s"))]
    if not timed:
        return []
    lines = ["## Time per object", "",
             "Median wall-clock seconds one object took in its evaluation worker, under whatever else ran "
             "(the study's other workers included): the prediction with mesh extraction, the metrics, and "
             "one refinement. A refined column's prediction is its base model's. Failed objects are left out.",
             "", "| cell | model | objects | prediction s | metrics s | refinement s |", "|---|---|---:|---:|---:|---:|"]
    for cell in cells(timed):
        cell_records = [r for r, _ in cell_values(timed, "predict_s", cell)]
        for model in ordered_models({r["model"] for r in cell_records}):
            rs = [r for r in cell_records if r["model"] == model]
            lines.append(f"| {cell.label} | {model_label(model)} | {len(rs)} | "
                         + " | ".join(_fixed(_median([r.get(k) for r in rs]), 1) for k in TIMING_COLUMNS)
                         + " |")
    return lines + [""]


def _median(values: list[Any]) -> float:
    finite = _present(values)
    return statistics.median(finite) if finite else float("nan")


def _rho(x: list[float], y: list[float]) -> str:
    value = spearman(x, y)
    return "—" if is_missing(value) else f"{value:.2f}"
