"""``3d43d dataset make|check|info``: build, verify and summarize data sets (OccNet layout).

    3d43d dataset make --out ROOT --categories all --per-category 40 --views 24 --res 64 --sampler r2n2 --workers 2
    3d43d dataset make --out ROOT --shapenet /data/ShapeNetCore.v2 --per-category 0
    3d43d dataset make --out ROOT --meshes my_meshes/
    3d43d dataset check ROOT
    3d43d dataset info ROOT

Every DatasetConfig field is also a flag (``--ground_truth.surface_sigma 0.02``,
``--render.pixel_filter gaussian``, ``--render.views.elevation_range -10,60``); the common ones
have short names (:data:`SHORT_FLAGS`; ``--res N`` sets width and height); ``--config`` reads a
TOML file of them first.

The data-set modules are imported inside the functions: ``3d43d --help`` imports every command
module for its help line, and they bring numpy, trimesh and the renderer.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from core import configs
from core.atomic import write_json
from core.batch import add_executor_arguments, executor_from_args
from core.errors import InputError
from core.outputs import check_outputs

HELP = "build (make), verify (check) and summarize (info) data sets of renders + occupancy ground truth"

#: short flags of ``dataset make`` and the DatasetConfig fields they set
SHORT_FLAGS = {"--per-category": "per_category", "--first-seed": "first_seed", "--views": "render.views.count",
               "--sampler": "render.views.kind", "--distance": "render.views.distance",
               "--r2n2_framing": "render.views.r2n2_framing", "--spp": "render.spp", "--scene": "render.scene"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from pipelines.dataset import DatasetConfig

    sub = parser.add_subparsers(dest="dataset_command", metavar="make|check|info", required=True)
    make = sub.add_parser("make", help="build or resume a data set", description=__doc__,
                          formatter_class=argparse.RawDescriptionHelpFormatter)
    make.add_argument("--out", required=True, type=Path, help="data set root")
    make.add_argument("--config", type=Path, help="TOML file of DatasetConfig settings (flags override it)")
    add_executor_arguments(make, "built")
    make.add_argument("--shapenet", metavar="PATH", help="ShapeNetCore v1/v2 root (sets source=shapenet, path=PATH)")
    make.add_argument("--meshes", metavar="DIR", help="a folder of meshes as one category (sets source=meshes, path=DIR)")
    configs.add_arguments(make, DatasetConfig)
    for alias, field in SHORT_FLAGS.items():
        configs.add_alias(make, alias, field)
    configs.add_switch_alias(make, "--strict-materials", "render.strict_materials")
    make.add_argument("--res", "--resolution", type=int, metavar="N", dest="square_resolution",
                      action=configs.StoreOnce, default=argparse.SUPPRESS, help="square images: sets render.width and render.height to N (default 64)")
    check = sub.add_parser("check", help="verify every object of a data set; exit 1 on problems")
    check.add_argument("root", type=Path)
    check.add_argument("--json", type=Path, help="also write the problems per object to this JSON file")
    info = sub.add_parser("info", help="counts per category and split, image size, views, disk size")
    info.add_argument("root", type=Path)


def resolve_config(args: argparse.Namespace):
    """Defaults, then ``--config`` TOML, then flags, then ``--shapenet`` / ``--meshes``."""
    from pipelines.dataset import DatasetConfig, with_source

    cfg = DatasetConfig()
    if args.config:
        cfg = configs.load_config_file(DatasetConfig, args.config)
    overrides = configs.overrides_from_args(args)
    if getattr(args, "square_resolution", None) is not None:
        given = [k for k in ("render.width", "render.height") if k in overrides]
        if given:
            raise InputError(f"--res sets render.width and render.height; give it or --{' / --'.join(given)}, not both")
        overrides["render.width"] = overrides["render.height"] = args.square_resolution
    cfg = configs.apply_overrides(cfg, overrides)
    return with_source(cfg, args.shapenet, args.meshes)


def run(args: argparse.Namespace) -> int:
    if args.dataset_command == "make":
        from pipelines.dataset import make_dataset

        cfg, executor = resolve_config(args), executor_from_args(args)
        check_outputs(datasets={"--out": args.out})
        summary = make_dataset(cfg, args.out, executor=executor)
        s = summary["seconds"]
        print(f"built {summary['built']}, skipped {summary['skipped']} (already done), failed {summary['failed']}; "
              f"{summary['objects']} objects in {args.out} (id {summary['id']})")
        if summary["built"]:
            per = {k: v / summary["built"] for k, v in s.items()}
            print("seconds per object: " + ", ".join(f"{k} {v:.2f}" for k, v in per.items()))
        if summary["warned"]:
            print(f"{summary['warned']} objects built with warnings (fallback materials for missing .mtl or texture files, face budget; "
                  f"see {Path(args.out) / 'warnings.json'}; --strict-materials fails them instead)")
        if summary["failed"]:
            print(f"see {Path(args.out) / 'failures.json'}")
        return 1 if summary["failed"] else 0
    if args.dataset_command == "check":
        from pipelines.dataset_check import check_dataset

        check_outputs(files={"--json": args.json})
        report = check_dataset(args.root)
        for name, problems in report.items():
            for problem in problems:
                print(f"{name}: {problem}")
        if args.json:
            write_json(args.json, report)
        bad = sum(1 for k in report if k != "ROOT")
        print(f"{'FAILED' if report else 'ok'}: {bad} objects with problems"
              + (", data-set files with problems" if "ROOT" in report else ""))
        return 1 if report else 0
    from pipelines.dataset_check import dataset_info, format_info

    info = dataset_info(args.root)
    print(format_info(info))
    if info.get("incomplete"):
        print(f"incomplete: {info['incomplete']} (dataset make resumes it)")
        return 1
    return 0
