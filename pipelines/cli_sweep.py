"""``3d43d sweep SWEEP.toml``: a base study once per variant (one factor at a time), one table."""

from __future__ import annotations

import argparse
from pathlib import Path

from pipelines.cli_study import DEFAULT_CACHE, DEFAULT_OUT, command_line

HELP = "run a study once per variant (one factor at a time) and tabulate the headline; cached and resumable"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("sweep", type=Path, help="sweep file (TOML), e.g. studies/gap.toml")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="folder of study outputs (default: %(default)s)")
    parser.add_argument("--cache", type=Path, default=DEFAULT_CACHE,
                        help="folder of data sets and trained runs shared between studies (default: %(default)s)")
    parser.add_argument("--only", default="", metavar="A,B", help="run only these variants (comma-separated names)")
    parser.add_argument("--workers", type=int, default=2, help="processes for data-set building and evaluation (default: %(default)s)")
    parser.add_argument("--dry-run", action="store_true", help="print each variant's plan and what is cached, do nothing")
    parser.add_argument("--report-only", action="store_true",
                        help="run nothing: write the sweep's report from the variants already finished under --out "
                             "(reports made from today's inputs, e.g. committed ones under docs/results)")
    parser.add_argument("--quiet", action="store_true", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    from pipelines.study import describe_plan, plan_study
    from pipelines.sweep import load_sweep, run_sweep

    cfg, studies = load_sweep(args.sweep)
    only = tuple(n.strip() for n in args.only.split(",") if n.strip())
    if args.dry_run:
        for name, study in studies.items():
            if not only or name in only:
                print(f"variant {name}:")
                print(describe_plan(plan_study(study, args.out, args.cache)))
        return 0
    result = run_sweep(cfg, studies, args.out, args.cache, only=only, workers=args.workers,
                       progress=not args.quiet, command=command_line(args), report_only=args.report_only)
    done = len(result["summaries"])
    print(f"{done} of {len(studies)} variants done; report: {result['report']}")
    for name, error in result["errors"].items():
        print(f"variant {name} failed: {error}")
    return 1 if result["errors"] else 0
