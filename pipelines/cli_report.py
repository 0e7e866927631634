"""``3d43d report STUDY_DIR``: rebuild a study's report from its results.json, computing nothing."""

from __future__ import annotations

import argparse
from pathlib import Path

from core.errors import InputError

HELP = "rebuild report.md / report.html of a finished study from its results.json"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("study_dirs", type=Path, nargs="+", metavar="STUDY_DIR",
                        help="the study's output folder (holds results.json); several with --summary")
    parser.add_argument("--summary", action="store_true",
                        help="print one markdown table of the studies' means beside the paper's (each study's "
                             "paper_tables) instead of rebuilding reports")
    parser.add_argument("--paper", metavar="TABLE,...", default=None,
                        help="the paper's tables to set beside the study's numbers (table-2, table-3, table-4, "
                             "table-4-1v, table-4-5v, table-5; default: those the study file names)")


def run(args: argparse.Namespace) -> int:
    from pipelines.report import build_report, headline, load_results

    tables = None if args.paper is None else tuple(t for t in args.paper.split(",") if t)
    if args.summary:
        from pipelines.paper import summary_lines

        print("\n".join(summary_lines([(d.name, load_results(d)) for d in args.study_dirs], paper_tables=tables)))
        return 0
    if len(args.study_dirs) > 1:
        raise InputError("one STUDY_DIR at a time, unless --summary")
    study_dir = args.study_dirs[0]
    paths = build_report(study_dir, paper_tables=tables)
    results = load_results(study_dir)
    print(headline_text(headline(results["records"], seen=None)))
    print(f"report: {paths['md']}\n        {paths['html']}")
    return 0


def headline_text(table: dict[str, dict[str, float]], metric: str = "IoU") -> str:
    """A small terminal table: rows = evaluation cells, columns = models."""
    from pipelines.report import model_label, ordered_models

    models = ordered_models({m for row in table.values() for m in row})
    width = max([len(k) for k in table] + [10])
    cols = [max(8, len(model_label(m))) for m in models]
    lines = [f"{'mean ' + metric:<{width}}  " + "  ".join(f"{model_label(m):>{c}}" for m, c in zip(models, cols))]
    for label, row in table.items():
        lines.append(f"{label:<{width}}  " + "  ".join(f"{row.get(m, float('nan')):{c}.3f}" for m, c in zip(models, cols)))
    return "\n".join(lines)
