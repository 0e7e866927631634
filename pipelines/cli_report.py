"""``3d43d report STUDY_DIR``: rebuild a study's report from its results.json, computing nothing."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from core.errors import InputError

HELP = "rebuild report.md / report.html of a finished study from its results.json"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("study_dirs", type=Path, nargs="+", metavar="STUDY_DIR",
                        help="the study's output folder (holds results.json); several with --summary or --differences")
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--summary", action="store_true",
                        help="print one markdown table of the studies' means beside the paper's (each study's "
                             "paper_tables) instead of rebuilding reports")
    mode.add_argument("--differences", action="store_true",
                        help="print each study's paired model differences (P+C − P, 3D43D − P+C, ...) instead of "
                             "rebuilding reports; with several STUDY_DIRs (the same study trained with other "
                             "seeds) also those of each object's mean over them")
    parser.add_argument("--without", metavar="CATEGORY,...", default="",
                        help="with --differences: leave these categories out (does one category carry a step?)")
    parser.add_argument("--metric", default="iou",
                        help="with --differences: the metric compared (a results.json record key: iou, fscore, "
                             "chamfer_l1, normal_consistency, ...)")
    parser.add_argument("--paper", metavar="TABLE,...", default=None,
                        help="the paper's tables to set beside the study's numbers (table-2, table-3, table-4, "
                             "table-4-1v, table-4-5v, table-5; default: those the study file names)")


def run(args: argparse.Namespace) -> int:
    from pipelines.records import headline, load_results
    from pipelines.report import build_report

    if not args.differences and (args.without or args.metric != "iou"):
        raise InputError("--without and --metric go with --differences")
    if args.differences and args.paper is not None:
        raise InputError("--paper goes with --summary or a single study's report, not --differences")
    tables = None if args.paper is None else tuple(t for t in args.paper.split(",") if t)
    if args.summary:
        from pipelines.paper import summary_lines

        studies = [(d, load_results(d)) for d in args.study_dirs]
        if tables is None:
            for d, results in studies:
                if not results.get("config", {}).get("paper_tables"):
                    print(f"warning: {d}: the study names no paper tables (paper_tables), so the summary leaves it "
                          "out; --paper TABLE,... sets tables for every study", file=sys.stderr)
        print("\n".join(summary_lines([(d.name, results) for d, results in studies], paper_tables=tables)))
        return 0
    if args.differences:
        print("\n".join(differences_lines(args.study_dirs, args.without, args.metric)))
        return 0
    if len(args.study_dirs) > 1:
        raise InputError("one STUDY_DIR at a time, unless --summary or --differences")
    study_dir = args.study_dirs[0]
    paths = build_report(study_dir, paper_tables=tables)
    results = load_results(study_dir)
    print(headline_text(headline(results["records"], seen=None)))
    print(f"report: {paths['md']}\n        {paths['html']}")
    return 0


def differences_lines(study_dirs: list[Path], without: str = "", metric: str = "iou") -> list[str]:
    """Markdown: every study's paired model differences, then (several studies) those of the
    per-object mean over them, optionally without some categories."""
    from pipelines.differences import differences_section, pooled_records, without_categories
    from pipelines.records import load_results

    dropped = [c for c in without.split(",") if c]
    runs = []
    for study_dir in study_dirs:
        records = load_results(study_dir)["records"]
        if not any(metric in r for r in records):
            raise InputError(f"{study_dir / 'results.json'}: no record has the metric {metric!r}")
        try:
            runs.append(without_categories(records, dropped) if dropped else records)
        except InputError as error:
            raise InputError(f"{study_dir / 'results.json'}: {error}") from None
    note = f" without {', '.join(dropped)}" if dropped else ""
    groups = [(f"`{d}`{note}", records) for d, records in zip(study_dirs, runs)]
    if len(runs) > 1:
        groups.append((f"each object's mean over the {len(runs)} studies{note}", pooled_records(runs, metric)))
    lines: list[str] = []
    for title, records in groups:
        section = differences_section(records, metric)
        if not section:
            raise InputError(f"{title}: fewer than two models to compare")
        lines += [f"# {title}", ""] + section
    return lines


def headline_text(table: dict[str, dict[str, float]], metric: str = "IoU") -> str:
    """A small terminal table: rows = evaluation cells, columns = models; "—" where a model has no
    row in a cell (e.g. a refinement of chosen view counts only)."""
    from pipelines.records import model_label, ordered_models

    models = ordered_models({m for row in table.values() for m in row})
    width = max([len(k) for k in table] + [10])
    cols = [max(8, len(model_label(m))) for m in models]
    lines = [f"{'mean ' + metric:<{width}}  " + "  ".join(f"{model_label(m):>{c}}" for m, c in zip(models, cols))]
    for label, row in table.items():
        lines.append(f"{label:<{width}}  " + "  ".join(f"{row[m]:{c}.3f}" if m in row else f"{'—':>{c}}"
                                                       for m, c in zip(models, cols)))
    return "\n".join(lines)
