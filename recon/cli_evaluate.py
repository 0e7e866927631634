"""``3d43d evaluate``: OccNet's metrics of one or more trained runs on a data-set split.

    3d43d evaluate --run runs/NAME [--run runs/OTHER ...] --data ROOT --split test \
        --views 1,2,3,5 --out DIR [--categories a,b] [--viewpoints all,elevation:0:20] [--save-meshes]

Writes DIR/objects.csv, DIR/table.md and DIR/summary.json (see recon/evaluate.py); resumes
object by object when run again with the same settings. Mesh extraction and metric settings are
flags too (``--extraction.threshold 0.3``, ``--metrics.n_surface_points 100000``, ...).

The recon modules are imported inside the functions: ``3d43d --help`` imports every command
module for its help line, and they bring torch.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from core.batch import add_executor_arguments, executor_from_args
from core.configs import add_arguments as add_config_arguments
from core.configs import apply_overrides, overrides_from_args

HELP = "evaluate trained runs with OccNet's metrics (IoU, Chamfer-L1, normal consistency, F-score)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from recon.evaluate import EvaluationConfig

    parser.add_argument("--run", action="append", required=True, metavar="RUN_DIR",
                        help="a training run folder; repeat for side-by-side columns")
    parser.add_argument("--data", required=True, metavar="ROOT", help="data-set folder")
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder")
    parser.add_argument("--split", help="split file to evaluate (default: test)")
    parser.add_argument("--views", metavar="N,N,...", help="input view counts (default: 1,2,3,5)")
    parser.add_argument("--categories", metavar="A,B,...", help="category folders or names (default: all)")
    parser.add_argument("--viewpoints", metavar="R,R,...",
                        help="viewpoint regimes: all, elevation:LO:HI, within:DEG (default: all)")
    parser.add_argument("--save-meshes", action="store_true", help="also write the predicted meshes (PLY)")
    parser.add_argument("--seed", type=int, help="seed of the view choice shared by every model (default: 0)")
    parser.add_argument("--checkpoint", choices=("best", "last"), help="checkpoint of each run (default: best)")
    parser.add_argument("--device", help="torch device, or auto (default)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_executor_arguments(parser, "evaluated", default_workers=2, workers_help=(
        "local: processes on the CPU, sharing its threads (1: this process; a GPU always uses one); "
        "ray: actors (default: 2)"))
    add_config_arguments(parser, EvaluationConfig, skip=(
        "split", "categories", "views", "viewpoints", "seed", "checkpoint", "device", "save_meshes"))


def config_from_args(args: argparse.Namespace):
    from recon.evaluate import EvaluationConfig

    overrides = overrides_from_args(args)
    for name in ("split", "views", "categories", "viewpoints", "seed", "checkpoint", "device"):
        if getattr(args, name) is not None:
            overrides[name] = getattr(args, name)
    if args.save_meshes:
        overrides["save_meshes"] = True
    return apply_overrides(EvaluationConfig(), overrides)


def run(args: argparse.Namespace) -> int:
    from recon.evaluate import evaluate_runs
    from recon.metrics import CHAMFER_L1_TABLE_SCALE
    from recon.records import Cell

    config = config_from_args(args)
    from core.outputs import check_outputs
    check_outputs(folders={"--out": args.out}, inputs={"--data": args.data})
    summary = evaluate_runs(args.run, args.data, args.out, config, progress=not args.no_progress,
                            executor=executor_from_args(args))
    failed = 0
    for label, cells in summary["results"].items():
        for count in config.views:
            for regime in config.viewpoints:
                cell = cells[Cell(count, regime).summary_key]
                failed += cell["failed"]
                mean = cell["mean"]
                print(f"{label}  {count} views  {regime:>12}:  IoU {mean['iou']:.3f}  "
                      f"Chamfer-L1 {CHAMFER_L1_TABLE_SCALE * mean['chamfer_l1']:.3f} (1 = max edge/10)  NC {mean['normal_consistency']:.3f}  "
                      f"empty {cell['empty']}  failed {cell['failed']}  of {cell['objects']}")
    print(f"wrote {Path(args.out) / 'table.md'}, objects.csv, summary.json "
          f"({summary['reused_objects']} objects reused from an earlier call)")
    return 1 if failed else 0
