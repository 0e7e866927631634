"""``3d43d score MESH --views ...``: the reprojection score of a mesh against posed views.

    3d43d score MESH --views OBJECT_FOLDER_OR_CAMERAS_JSON [--json OUT]

``MESH`` is in the frame of the cameras (the normalized object frame of docs/conventions.md);
``--views`` as for ``3d43d refine`` (render/inverse/cli_refine.py). No ground truth is needed: the score
is the mask IoU and depth error of the mesh cast into every view (render/inverse/score.py).
"""

from __future__ import annotations

import argparse

from core.atomic import write_json
from core.outputs import check_outputs
from render.inverse.cli_views import add_view_arguments, load_views
from render.inverse.diffrender import DiffRenderer
from render.inverse.preparation import read_mesh
from render.inverse.score import score_mesh, score_table

HELP = "score a mesh against posed views (mask IoU, depth error) with no ground truth"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_view_arguments(parser)
    parser.add_argument("--variant", default="", help="Mitsuba variant: llvm_ad_rgb (default here) or cuda_ad_rgb")


def run(args: argparse.Namespace) -> int:
    check_outputs(files={"--json": args.json})
    vertices, faces = read_mesh(args.mesh)
    views, evidence = load_views(args)
    score = score_mesh(DiffRenderer(args.variant), vertices, faces, views)
    print(f"inputs {evidence.name} (masks: {views.mask_source})")
    print(score_table(score))
    if args.json:
        write_json(args.json, {"mesh": str(args.mesh), "views": str(args.views), "inputs": evidence.name,
                               "mask_source": views.mask_source, **score.as_dict()})
        print(f"wrote {args.json}")
    return 0
