"""``3d43d score`` and ``3d43d refine``: check and refine a mesh against posed views with Mitsuba.

    3d43d score MESH --views OBJECT_FOLDER_OR_CAMERAS_JSON [--json OUT]
    3d43d refine MESH --views OBJECT_FOLDER_OR_CAMERAS_JSON -o REFINED.ply [--json REPORT]
        [--refine-poses] [--cameras-out CAMERAS.json] [--iterations 100 --lr 0.05 ...]

``MESH`` is in the frame of the cameras: the normalized object frame of docs/conventions.md, as
every mesh ``3d43d reconstruct`` / ``evaluate --save-meshes`` writes.  ``--views`` is an object
folder (``cameras.json``, ``mask/``, ``depth/`` when present) or a camera file whose views name
their images; masks then come from ``--masks``, a view's ``mask_path``, the images' alpha, or
``--mask-background R,G,B`` (render/observations.py).  No ground truth is needed.

``refine`` writes the mesh the guard kept (the refined one when the reprojection score improved
and it stayed in the padded cube, else the input) and a JSON report; with ``--refine-poses`` also
the corrected cameras (``cameras.json`` and nerfstudio's ``transforms.json`` beside it).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from core import configs
from core.errors import InputError

SCORE_HELP = "score a mesh against posed views (mask IoU, depth error) with no ground truth"
REFINE_HELP = "refine a mesh (and camera poses) against posed views with Mitsuba's differentiable renderer"
MESH_SUFFIXES = (".ply", ".obj", ".off", ".stl", ".glb")


def add_view_arguments(parser: argparse.ArgumentParser) -> None:
    """Flags shared by score and refine: the mesh, its views, and where masks come from."""
    parser.add_argument("mesh", type=Path, metavar="MESH", help="mesh in the cameras' (normalized object) frame")
    parser.add_argument("--views", required=True, type=Path, metavar="FOLDER_OR_JSON",
                        help="object folder (cameras.json + mask/ [+ depth/]) or a cameras.json naming its images")
    parser.add_argument("--masks", nargs="+", metavar="MASK", help="mask images, one per view of a camera file (255 = object)")
    parser.add_argument("--mask-background", metavar="R,G,B",
                        help="background colour in [0, 1] of images without alpha: other pixels are the object")
    parser.add_argument("--no-depth", action="store_true", help="ignore the views' depth even when they have it")
    parser.add_argument("--json", type=Path, metavar="OUT", help="write the per-view scores / the report as JSON here")


def parse_colour(text: str | None, flag: str) -> np.ndarray | None:
    if text is None:
        return None
    try:
        colour = np.array([float(c) for c in text.split(",")], np.float64)
    except ValueError:
        colour = np.zeros(0)
    if colour.shape != (3,) or not ((0 <= colour) & (colour <= 1)).all():
        raise InputError(f"{flag} must be R,G,B in [0, 1], got {text!r}")
    return colour


def load_mesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3), faces (F, 3)) of a mesh file; InputError for unreadable, empty or non-finite."""
    import trimesh

    from render.refine import check_mesh

    if not path.is_file():
        raise InputError("no such mesh file", path)
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # noqa: BLE001 - trimesh raises many kinds
        raise InputError(f"unreadable mesh: {exc}".splitlines()[0], path) from None
    vertices, faces = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64).reshape(-1, 3)
    check_mesh(vertices, faces, str(path))
    return vertices, faces


def load_views(args: argparse.Namespace):
    from render.observations import read_views

    return read_views(args.views, args.masks, parse_colour(args.mask_background, "--mask-background"),
                      depth=not args.no_depth)


def _fmt(x: float, digits: int = 4) -> str:
    return "—" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{digits}f}"


def print_score(score, file=None) -> None:
    file = file or sys.stdout
    print(f"{'view':<16} {'mask IoU':>9} {'depth MAE':>10}", file=file)
    for v in score.views:
        print(f"{v.name:<16} {v.mask_iou:>9.4f} {_fmt(v.depth_mae):>10}", file=file)
    print(f"{'mean':<16} {score.mask_iou:>9.4f} {_fmt(score.depth_mae):>10}", file=file)


# ---------------------------------------------------------------------------------------------
# score
# ---------------------------------------------------------------------------------------------


def add_score_arguments(parser: argparse.ArgumentParser) -> None:
    add_view_arguments(parser)
    parser.add_argument("--variant", default="", help="Mitsuba variant: llvm_ad_rgb (default here) or cuda_ad_rgb")


def run_score(args: argparse.Namespace) -> int:
    from core.atomic import write_json
    from render.diffrender import DiffRenderer
    from render.score import score_mesh

    vertices, faces = load_mesh(args.mesh)
    views = load_views(args)
    score = score_mesh(DiffRenderer(args.variant), vertices, faces, views)
    print_score(score)
    if args.json:
        write_json(args.json, {"mesh": str(args.mesh), "views": str(args.views), **score.as_dict()})
        print(f"wrote {args.json}")
    return 0


# ---------------------------------------------------------------------------------------------
# refine
# ---------------------------------------------------------------------------------------------


def add_refine_arguments(parser: argparse.ArgumentParser) -> None:
    from render.refine import RefineConfig

    add_view_arguments(parser)
    parser.add_argument("-o", "--output", required=True, type=Path, metavar="REFINED",
                        help=f"output mesh ({', '.join(MESH_SUFFIXES)})")
    parser.add_argument("--refine-poses", action="store_true", help="also correct the camera poses (view 0 is the reference)")
    parser.add_argument("--cameras-out", type=Path, metavar="JSON",
                        help="corrected cameras (default with --refine-poses: REFINED's name + .cameras.json)")
    parser.add_argument("--config", type=Path, help="TOML file of refinement settings (flags override it)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    configs.add_arguments(parser, RefineConfig)


def refine_config(args: argparse.Namespace):
    from render.refine import RefineConfig

    cfg = RefineConfig()
    if args.config:
        cfg = configs.load_config_file(RefineConfig, args.config)
    overrides = configs.overrides_from_args(args)
    if args.refine_poses:
        overrides["poses.enabled"] = True
    if args.no_depth:
        overrides["use_depth"] = False
    return configs.apply_overrides(cfg, overrides)


def refine_with_progress(vertices: np.ndarray, faces: np.ndarray, views, cfg, progress: bool = True):
    """:func:`render.refine.refine_mesh` with a progress bar over iterations showing the loss."""
    from tqdm import tqdm

    from render.refine import refine_mesh

    total = cfg.iterations + (cfg.poses.iterations_before if cfg.poses.enabled else 0)
    with tqdm(total=total, desc="refine", unit="it", disable=not progress) as bar:
        def on_iteration(i: int, loss: float) -> None:
            bar.set_postfix_str(f"loss {loss:.4f}")
            bar.update()

        return refine_mesh(vertices, faces, views, cfg, on_iteration=on_iteration)


def run_refine(args: argparse.Namespace) -> int:
    if args.output.suffix.lower() not in MESH_SUFFIXES:
        raise InputError(f"output must end in {', '.join(MESH_SUFFIXES)}", args.output)
    cfg = refine_config(args)
    vertices, faces = load_mesh(args.mesh)
    views = load_views(args)
    result = refine_with_progress(vertices, faces, views, cfg, progress=not args.no_progress)
    write_refined(result, args, views, cfg)
    before, after = result.before, result.after
    print(f"{'kept the refined mesh' if result.accepted else 'kept the input mesh'}: {result.reason}")
    print(f"mask IoU {before.mask_iou:.4f} -> {_fmt(after.mask_iou if after else float('nan'))}, "
          f"depth MAE {_fmt(before.depth_mae)} -> {_fmt(after.depth_mae if after else float('nan'))}; "
          f"{result.iterations} iterations, {result.rollbacks} rollbacks, {result.prepared_vertices:,d} vertices, "
          f"{result.seconds:.1f} s")
    print(f"wrote {args.output}" + (f", {args.json}" if args.json else ""))
    return 1 if result.reason.startswith("NaN") else 0


def write_refined(result, args: argparse.Namespace, views, cfg) -> None:
    """The kept mesh, the report and (with pose refinement) the corrected cameras, each atomically."""
    import trimesh

    from core.atomic import atomic_path, write_json
    from render.observations import read_camera_json, views_json
    from render.writer import transforms_doc

    with atomic_path(args.output) as tmp:
        trimesh.Trimesh(result.vertices, result.faces, process=False).export(tmp)
    if args.json:
        write_json(args.json, {"mesh": str(args.mesh), "views": str(args.views), "output": str(args.output),
                               "config": configs.to_dict(cfg), **result.as_dict()})
    if cfg.poses.enabled:
        corrected = views.with_cameras(result.T)
        source = args.views / "cameras.json" if args.views.is_dir() else args.views
        doc = views_json(corrected, read_camera_json(source)[0])
        cameras_out = args.cameras_out or args.output.with_name(args.output.stem + ".cameras.json")
        write_json(cameras_out, doc)
        files = [str(v.get("file", f"img/{k:03d}.png")) for k, v in enumerate(doc["views"])]
        write_json(cameras_out.with_name(cameras_out.name.replace("cameras.json", "transforms.json")
                                         if "cameras.json" in cameras_out.name else cameras_out.stem + ".transforms.json"),
                   transforms_doc(corrected.K, corrected.T, corrected.size, files))
        print(f"wrote corrected cameras {cameras_out}")


#: The ``3d43d refine`` command (pipelines/cli.py reads these three names).
HELP, add_arguments, run = REFINE_HELP, add_refine_arguments, run_refine
