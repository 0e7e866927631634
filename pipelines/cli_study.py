"""``3d43d study STUDY.toml``: data set → training → evaluation grid → report, cached by stage."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from core.batch import KINDS

HELP = "run a study (data set, training of each model, evaluation grid, report); cached and resumable"

DEFAULT_OUT = Path("runs/studies")
DEFAULT_CACHE = Path("runs/cache")


def add_study_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags shared by ``study`` and ``demo``."""
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="folder of study outputs (default: %(default)s)")
    parser.add_argument("--cache", type=Path, default=DEFAULT_CACHE,
                        help="folder of data sets and trained runs shared between studies (default: %(default)s)")
    parser.add_argument("--workers", type=int, default=2, help="processes for data-set building and evaluation (default: %(default)s)")
    parser.add_argument("--dry-run", action="store_true", help="print the plan and what is cached, do nothing")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a study setting, e.g. --set evaluation.max_objects=3 (value parsed as JSON when it can be)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")
    parser.add_argument("--executor", choices=KINDS, default=None,
                        help="where data sets are built and objects evaluated (default: the study's [executor], local)")
    parser.add_argument("--until", choices=("dataset", "train", "all"), default="all",
                        help="stop after this stage kind (default: all; e.g. train here, evaluate elsewhere)")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("study", type=Path, help="study file (TOML), e.g. studies/unseen-categories.toml")
    add_study_arguments(parser)


def parse_overrides(items: list[str]) -> dict[str, Any]:
    from core.errors import InputError

    out: dict[str, Any] = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise InputError(f"--set expects KEY=VALUE, got {item!r}")
        try:
            out[key.strip()] = json.loads(value)
        except json.JSONDecodeError:
            out[key.strip()] = value
    return out


def command_line(args: argparse.Namespace | None = None) -> str:
    """The command as the user typed it (program name shortened to ``3d43d``)."""
    import shlex
    import sys

    words = getattr(args, "command_words", None) or sys.argv[1:]
    return " ".join(["3d43d"] + [shlex.quote(str(a)) for a in words])


def summary_text(records: list[dict[str, Any]]) -> str:
    """The end-of-study summary: mean IoU per cell and model, for unseen and for seen categories,
    each only when the study evaluated such objects (a seen-categories study has no unseen table)."""
    from pipelines.cli_report import headline_text
    from pipelines.records import headline

    parts = []
    for seen, title in ((False, "Unseen categories"), (True, "Seen categories")):
        if any(bool(r["seen"]) == seen for r in records):
            parts.append(f"{title} (mean over categories):\n" + headline_text(headline(records, seen=seen)))
    return "\n".join(parts)


def run_study_file(path: Path, args: argparse.Namespace) -> int:
    from pipelines.study import describe_plan, plan_study, run_study
    from pipelines.study_config import load_study

    overrides = parse_overrides(args.overrides)
    if getattr(args, "executor", None):
        overrides["executor.kind"] = args.executor
    cfg = load_study(path, overrides)
    plan = plan_study(cfg, args.out, args.cache)
    print(describe_plan(plan))
    if args.dry_run:
        return 0
    results = run_study(plan, workers=args.workers, progress=not args.quiet, until=args.until,
                        command=command_line(args))
    if "stopped_after" in results:
        done = results.get("runs") or results.get("datasets")
        print(f"stopped after the {results['stopped_after']} stages as asked (--until): {done}")
        return 0
    print()
    print(summary_text(results["records"]))
    failed = sum(r["failed"] for r in results["records"])
    if failed:
        print(f"{failed} predictions were empty or failed (counted with OccNet's worst-case values)")
    print(f"report: {results['report']['md']}\n        {results['report']['html']}")
    return 0


def run(args: argparse.Namespace) -> int:
    return run_study_file(args.study, args)
