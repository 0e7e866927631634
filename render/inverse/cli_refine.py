"""``3d43d refine``: refine a mesh (and camera poses) against posed views with Mitsuba.

    3d43d refine MESH --views OBJECT_FOLDER_OR_CAMERAS_JSON -o REFINED.ply [--json REPORT]
        [--refine-poses] [--cameras-out CAMERAS.json] [--iterations 100 --lr 0.05 ...]

``MESH`` is in the frame of the cameras: the normalized object frame of docs/conventions.md, as
every mesh ``3d43d reconstruct`` / ``evaluate --save-meshes`` writes.  ``--views`` is an object
folder (``cameras.json``, ``mask/``, ``depth/`` when present) or a camera file whose views name
their images; masks then come from ``--masks``, a view's ``mask_path``, the images' alpha, or
``--mask-background R,G,B`` (render/inverse/observations.py).  No ground truth is needed.

``refine`` writes the mesh the guard kept (the refined one when the reprojection score improved
and it stayed in the padded cube, else the input) and a JSON report; with ``--refine-poses`` also
the corrected cameras (``cameras.json`` and nerfstudio's ``transforms.json`` beside it).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from core import configs
from core.atomic import write_json
from core.errors import InputError
from core.outputs import check_outputs
from render.captures.frames import add_frame_argument, mesh_to_normalized, write_capture_cameras, write_mesh_in_frames
from render.inverse.cli_views import add_view_arguments, load_views
from render.inverse.colours import MESH_FORMATS
from render.inverse.evidence import POSES_SUFFIX, SWITCHES, Evidence, configure
from render.inverse.observations import ObservedViews, read_camera_json, views_json
from render.inverse.preparation import read_mesh
from render.inverse.refine import RefineConfig, RefineResult, refine_with_progress
from render.inverse.score import format_value
from render.writer import transforms_doc

HELP = "refine a mesh (and camera poses) against posed views with Mitsuba's differentiable renderer"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_view_arguments(parser)
    parser.add_argument("-o", "--output", required=True, type=Path, metavar="REFINED",
                        help=f"output mesh ({', '.join(MESH_FORMATS)})")
    parser.add_argument("--refine-poses", action="store_true", help="also correct the camera poses (view 0 is the reference)")
    parser.add_argument("--cameras-out", type=Path, metavar="JSON",
                        help="corrected cameras (default with --refine-poses: REFINED's name + .cameras.json)")
    parser.add_argument("--config", type=Path, help="TOML file of refinement settings (flags override it)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_frame_argument(parser, reads_mesh=True)
    configs.add_arguments(parser, RefineConfig, skip=SWITCHES)


def refine_config(args: argparse.Namespace, evidence: Evidence) -> RefineConfig:
    """The settings of ``--config`` and the flags, with the switches of ``evidence`` (render/inverse/evidence.py)."""
    cfg = RefineConfig()
    if args.config:
        cfg = configs.load_config_file(RefineConfig, args.config)
    return configure(configs.apply_overrides(cfg, configs.overrides_from_args(args)), evidence)


def run(args: argparse.Namespace) -> int:
    if args.output.suffix.lower() not in MESH_FORMATS:
        raise InputError(f"output must end in {', '.join(MESH_FORMATS)}", args.output)
    poses = args.refine_poses or (args.inputs or "").endswith(POSES_SUFFIX)
    check_outputs(files={"-o": args.output, "--json": args.json, **camera_outputs(args, poses)})
    vertices, faces = read_mesh(args.mesh)
    vertices = mesh_to_normalized(vertices, args.views, args.frame)
    views, evidence = load_views(args, poses=args.refine_poses)
    cfg = refine_config(args, evidence)
    result = refine_with_progress(vertices, faces, views, cfg, progress=not args.no_progress)
    write_refined(result, args, views, cfg, evidence)
    before, after = result.before, result.after
    print(f"inputs {evidence.name}: {result.outcome}")
    print(f"mask IoU {before.mask_iou:.4f} -> {format_value(after.mask_iou if after else float('nan'))}, "
          f"depth MAE {format_value(before.depth_mae)} -> {format_value(after.depth_mae if after else float('nan'))}; "
          f"{result.iterations} iterations, {result.rollbacks} rollbacks, {result.prepared_vertices:,d} vertices, "
          f"{result.seconds:.1f} s")
    print(f"wrote {args.output}" + (f", {args.json}" if args.json else ""))
    return 1 if result.reason.startswith("NaN") else 0


def camera_outputs(args: argparse.Namespace, poses: bool) -> dict[str, Path]:
    """The corrected camera files pose refinement writes (none without it), by what names them:
    ``--cameras-out`` (default: REFINED's name + ``.cameras.json``) and nerfstudio's transforms beside it."""
    if not poses:
        return {}
    cameras = args.cameras_out or args.output.with_name(args.output.stem + ".cameras.json")
    transforms = cameras.with_name(cameras.name.replace("cameras.json", "transforms.json")
                                   if "cameras.json" in cameras.name else cameras.stem + ".transforms.json")
    return {"--cameras-out": cameras, "the transforms.json beside --cameras-out": transforms}


def write_refined(result: RefineResult, args: argparse.Namespace, views: ObservedViews, cfg: RefineConfig,
                  evidence: Evidence) -> None:
    """The kept mesh, the report and (with pose refinement) the corrected cameras, each atomically."""
    write_mesh_in_frames(args.output, result.vertices, result.faces, result.colors, args.views, args.frame)
    if args.json:
        write_json(args.json, {"mesh": str(args.mesh), "views": str(args.views), "output": str(args.output),
                               "inputs": evidence.name, "config": configs.to_dict(cfg), **result.as_dict()})
    if cfg.poses.enabled:
        corrected = views.with_cameras(result.T)
        source = args.views / "cameras.json" if args.views.is_dir() else args.views
        doc = views_json(corrected, read_camera_json(source)[0])
        cameras_out, transforms_out = camera_outputs(args, True).values()
        write_json(cameras_out, doc)
        files = [str(v.get("file", f"img/{k:03d}.png")) for k, v in enumerate(doc["views"])]
        write_json(transforms_out, transforms_doc(corrected.K, corrected.T, corrected.size, files))
        capture = write_capture_cameras(cameras_out, corrected.K, corrected.T, corrected.size, files, args.views)
        print(f"wrote corrected cameras {cameras_out}" + (f" (capture frame: {capture})" if capture else ""))
