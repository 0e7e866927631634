"""``3d43d report STUDY_DIR``: rebuild a study's report from its results.json, computing nothing."""

from __future__ import annotations

import argparse
from pathlib import Path

HELP = "rebuild report.md / report.html of a finished study from its results.json"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("study_dir", type=Path, help="the study's output folder (holds results.json)")
    parser.add_argument("--paper", metavar="TABLE,...", default=None,
                        help="the paper's tables to set beside the study's numbers (table-2, table-3, table-4, "
                             "table-4-1v, table-4-5v, table-5; default: those the study file names)")


def run(args: argparse.Namespace) -> int:
    from pipelines.report import build_report, headline, load_results

    tables = None if args.paper is None else tuple(t for t in args.paper.split(",") if t)
    paths = build_report(args.study_dir, paper_tables=tables)
    results = load_results(args.study_dir)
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
