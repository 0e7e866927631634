"""``3d43d reconstruct``: a mesh from your own posed images with a trained run.

    3d43d reconstruct --run runs/NAME IMG1.png IMG2.png ... --cameras cameras.json -o mesh.ply
        [--masks M1.png M2.png ...] [--background 1,1,1] [--extraction.threshold 0.2 ...]

The camera file is our ``cameras.json`` (docs/conventions.md), of which only this is read::

    {
      "frame": "opencv",                # optional; must be "opencv" (x right, y down, z forward)
      "coordinates": "normalized",      # optional; must be "normalized"
      "image_size": [W, H],             # optional: the size K refers to (default: each image's size)
      "views": [{"file": "img/000.png", # optional: matched to the images by file name
                 "K": [[fx, 0, cx], [0, fy, cy], [0, 0, 1]],   # pixels, pixel centres at i + 0.5
                 "T": [[r, r, r, t], [r, r, r, t], [r, r, r, t]]}, ...]   # world -> camera
    }

With ``--refine`` the predicted mesh is then refined against the images' silhouettes (and depth
with ``--depths D1.npz ...``, key ``depth``, z-depth) with Mitsuba's differentiable renderer
(render/inverse/refine.py; ``--refine.iterations``, ``--refine.lr``, ...), and ``--refine-poses`` also
corrects the cameras (written beside the mesh as ``<mesh>.cameras.json``). Masks for refinement
come from ``--masks``, the images' alpha channel, or ``--mask-background R,G,B`` (the colour behind
the object in the photos; ``--mask-background-tolerance`` how far a background pixel may be from it).

With ``--colour`` the mesh written gets vertex colours projected from the input images
(render/inverse/colours.py: a vertex takes colour only from the views that see it); the output
must then be .ply, .glb or .obj, and the images of one size.

``T`` maps the *normalized object frame* (the object centred at the origin, its largest
bounding-box edge 1, up = +y) to the camera. Views are matched to the images by file name when
every image's name appears among the views' ``file`` entries, otherwise by order. Images of any
size are resized to the run's input size with ``K`` scaled accordingly; they are read upright
(their EXIF orientation applied) by render/images.py, so ``K`` and ``image_size`` are of the
upright images. Background: with ``--masks`` (object bright: 0/255, 0/1, 16-bit) or an alpha
channel, the background is replaced by ``--background`` (the renderer's white by default);
otherwise the images are used as they are.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from core.configs import add_alias
from core.configs import add_arguments as add_config_arguments
from core.configs import apply_overrides, overrides_from_args
from core.atomic import write_json
from core.devices import resolve_device
from core.errors import InputError
from core.outputs import check_outputs
from render import cameras
from render.captures.frames import add_frame_argument, write_capture_cameras, write_mesh_in_frames
from render.images import (TURNED_HINT, add_keying_arguments, keying_from_args, parse_colour, read_mask, read_rgb,
                           warn_if_empty)
from render.inverse.cli_views import add_inputs_arguments, chosen_evidence
from render.inverse.colours import MESH_FORMATS, project_vertex_colours
from render.inverse.evidence import SWITCHES, Evidence, configure, richest
from render.inverse.observations import (MASK_HINT, ObservedViews, camera_arrays, check_camera_sees_object,
                                         check_cameras, depth_as, image_mask, read_camera_json, read_depth, read_images,
                                         views_json)
from render.inverse.refine import RefineConfig, refine_with_progress

if TYPE_CHECKING:  # torch (and the modules that import it) only inside the functions: --help and errors stay fast
    import torch

HELP = "reconstruct a mesh from your own posed images with a trained run"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from recon.extraction import ExtractionConfig

    parser.add_argument("--run", required=True, metavar="RUN_DIR", help="a training run folder")
    parser.add_argument("images", nargs="+", metavar="IMAGE", help="input images (PNG/JPEG, RGB or RGBA)")
    parser.add_argument("--cameras", required=True, metavar="JSON", help="camera file (format: see the module doc)")
    parser.add_argument("-o", "--output", required=True, metavar="MESH", help="output mesh (.ply, .glb, .obj, .off, .stl)")
    parser.add_argument("--masks", nargs="+", metavar="MASK",
                        help="object masks, one per image (object bright: 0/255 or 0/1)")
    parser.add_argument("--background", default="1,1,1", metavar="R,G,B",
                        help="colour in [0, 1] put behind the masked object (default: white, as rendered)")
    parser.add_argument("--checkpoint", choices=("best", "last"), default="best", help="checkpoint (default: best)")
    parser.add_argument("--device", default="auto", help="torch device, or auto (default)")
    parser.add_argument("--refine", action="store_true",
                        help="refine the mesh against the images with Mitsuba's differentiable renderer (what it "
                             "reads: --inputs)")
    parser.add_argument("--refine-poses", action="store_true", help="with --refine: also correct the cameras (view 0 is the reference)")
    parser.add_argument("--colour", "--color", action="store_true",
                        help="colour the mesh's vertices from the input images (each from the views that see it); "
                             "output .ply, .glb or .obj")
    add_keying_arguments(parser, "for --refine without masks or alpha: the photos' background colour in [0, 1]")
    parser.add_argument("--depths", nargs="+", metavar="DEPTH",
                        help="for --refine: z-depth per image (.npz, key 'depth', 0 = none), e.g. from an RGB-D camera")
    add_config_arguments(parser, ExtractionConfig, prefix="extraction.")
    add_alias(parser, "--faces", "extraction.simplify_faces")
    add_inputs_arguments(parser)
    add_frame_argument(parser)
    add_config_arguments(parser, RefineConfig, prefix="refine.", skip=tuple(f"refine.{name}" for name in SWITCHES))


# ---------------------------------------------------------------------------------------------
# Inputs
# ---------------------------------------------------------------------------------------------


def read_camera_file(path: Path, images: list[Path]) -> tuple[np.ndarray, np.ndarray, tuple[int, int] | None]:
    """K (V, 3, 3), T (V, 3, 4) in image order, and the image size K refers to (or None)."""
    meta, views = read_camera_json(path)
    given = [p.name for p in images]
    if len(set(given)) != len(given):
        raise InputError(f"an image name is given twice: {' '.join(given)}")
    names = [Path(str(v.get("file", ""))).name if isinstance(v, dict) else "" for v in views]
    if all(p.name in names for p in images) and len(set(names)) == len(names):
        views = [views[names.index(p.name)] for p in images]
    elif len(views) != len(images):
        raise InputError(f"{len(images)} images but {len(views)} cameras", path)
    return camera_arrays(meta, views, path)


def read_input_image(path: Path, mask_path: Path | None, background: np.ndarray,
                     size: int) -> tuple[torch.Tensor, tuple[int, int], np.ndarray | None]:
    """(3, size, size) float in [0, 1], the original (W, H), and the object mask (H, W) it was masked
    by (the mask file, else the image's alpha; None: neither), the background replaced when masked."""
    from PIL import Image

    rgb, mask = read_rgb(path)
    height, width = rgb.shape[:2]
    if mask_path is not None:
        mask = read_mask(mask_path, path.name)
        if mask.shape != rgb.shape[:2]:
            raise InputError(f"mask is {mask.shape[1]}x{mask.shape[0]}, its image {width}x{height}", mask_path)
    elif mask is not None:
        warn_if_empty(mask, path.name, path)
    if mask is not None:
        rgb = mask[..., None] * rgb + (1.0 - mask[..., None]) * background
    resized = Image.fromarray((255 * rgb + 0.5).astype(np.uint8)).resize((size, size), Image.Resampling.BILINEAR)
    import torch

    return torch.from_numpy(np.asarray(resized, np.float32) / 255.0).permute(2, 0, 1), (width, height), mask


def load_inputs(args: argparse.Namespace, size: int, native: list | None = None) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """images (V, 3, size, size), K (V, 3, 3) at ``size``, T (V, 3, 4) from the command line.

    ``native``: when a list, receives (K at the image's own size, T, (W, H), the mask or None) per
    image (refinement).
    """
    images = [Path(p) for p in args.images]
    masks = [Path(p) for p in args.masks] if args.masks else [None] * len(images)
    if len(masks) != len(images):
        raise InputError(f"{len(images)} images but {len(masks)} masks")
    background = parse_colour(args.background, "--background").astype(np.float32)
    camera_file = Path(args.cameras)
    K, T, camera_size = read_camera_file(camera_file, images)
    tensors, Ks = [], []
    for image, mask, K_i, T_i in zip(images, masks, K, T):
        tensor, original, used_mask = read_input_image(image, mask, background, size)
        K_i = K_i.copy()
        if camera_size is not None and camera_size == original[::-1] != original:
            raise InputError(f"{image.name} is {original[0]}x{original[1]}, the cameras' image_size "
                             f"{camera_size[0]}x{camera_size[1]}: {TURNED_HINT}", camera_file)
        if camera_size is not None and camera_size != original:  # K given for another resolution
            K_i = cameras.resize_intrinsics(K_i, camera_size, original)
        check_camera_sees_object(K_i, T_i, original, image.name, camera_file)
        if native is not None:
            native.append((K_i, T_i, original, used_mask if args.refine or args.colour else None))  # masks kept only to refine or colour
        tensors.append(tensor)
        Ks.append(cameras.resize_intrinsics(K_i, original, (size, size)))
    import torch

    return torch.stack(tensors), torch.from_numpy(np.stack(Ks)).float(), torch.from_numpy(T).float()


# ---------------------------------------------------------------------------------------------
# Command
# ---------------------------------------------------------------------------------------------


def run(args: argparse.Namespace) -> int:
    from recon.extraction import ExtractionConfig
    from recon.predict import reconstruct
    from recon.runs import load_model

    output = Path(args.output)
    if output.suffix.lower() not in MESH_FORMATS:
        raise InputError(f"output must end in {', '.join(MESH_FORMATS)}", output)
    if args.colour and not MESH_FORMATS[output.suffix.lower()]:
        raise InputError(f"--colour needs an output that keeps vertex colours "
                         f"({', '.join(k for k, v in MESH_FORMATS.items() if v)})", output)
    overrides = {k.removeprefix("extraction."): v for k, v in overrides_from_args(args).items()
                 if k.startswith("extraction.")}
    config = apply_overrides(ExtractionConfig(), overrides, where="extraction")
    device = resolve_device(args.device, "--device")
    evidence = refine_evidence(args)
    refine_cfg = refine_config(args, evidence)
    corrected_cameras = {"the corrected cameras": cameras_path(output)} if refine_cfg.poses.enabled else {}
    check_outputs(files={"-o": output, **corrected_cameras})
    model, _, info = load_model(args.run, which=args.checkpoint, device=device)
    native: list = []
    images, K, T = load_inputs(args, int(info["image_size"]), native)
    # bad masks fail before the model runs; colours alone take the masks the images give
    observed = input_views(args, native, evidence if args.refine else Evidence.parse("rgb") if not args.masks
                           else richest(False)) if args.refine or args.colour else None
    start = time.perf_counter()
    result = reconstruct(model, images, K, T, config, device)
    seconds = time.perf_counter() - start
    if len(result.mesh.faces) == 0:
        print(f"the model predicts no surface at probability {config.threshold} (try a lower --extraction.threshold)")
        return 1
    vertices, faces, colors = result.mesh.vertices, result.mesh.faces, None
    if args.refine:
        vertices, faces, colors = refine_prediction(result.mesh, observed, refine_cfg, output, args)
    if args.colour and colors is None:
        colors, seen = project_vertex_colours(vertices, faces, observed)
        print(f"coloured the vertices from {len(observed)} views: {seen.mean():.0%} seen, the others from their "
              "nearest seen neighbour")
    written = write_mesh_in_frames(output, vertices, faces, colors if args.colour or args.refine else None,
                                   Path(args.cameras), args.frame)
    print(f"wrote {', '.join(map(str, written))}: {len(vertices):,d} vertices, {len(faces):,d} faces, "
          f"from {len(images)} views at {info['image_size']} px, {result.n_queries:,d} queries, {seconds:.1f} s")
    if config.simplify_faces and result.extracted_faces > len(result.mesh.faces):
        print(f"simplified from {result.extracted_faces:,d} marching-cubes faces to the budget of {config.simplify_faces:,d}")
    elif not config.simplify_faces and len(faces) > 20_000:
        print(f"a {info['image_size']}-px model rarely carries {len(faces):,d} faces of detail: "
              "--faces N simplifies the mesh to N faces")
    return 0


def refine_evidence(args: argparse.Namespace) -> Evidence:
    """What ``--refine`` reads of the input images: ``--inputs``, else exact masks (and ``--depths``)."""
    return chosen_evidence(args, poses=args.refine_poses) or richest(bool(args.depths), args.refine_poses)


def refine_config(args: argparse.Namespace, evidence: Evidence) -> RefineConfig:
    overrides = {k.removeprefix("refine."): v for k, v in overrides_from_args(args).items() if k.startswith("refine.")}
    if (args.refine_poses or args.depths or args.inputs or overrides) and not args.refine:
        raise InputError("--inputs, --refine-poses, --depths and --refine.* settings go with --refine")
    cfg = configure(apply_overrides(RefineConfig(), overrides, where="refine"), evidence)
    if args.refine:
        cfg.check_views(len(args.images))  # before the model runs
    return cfg


def input_views(args: argparse.Namespace, native: list, evidence: Evidence) -> ObservedViews:
    """The input images as evidence (``--refine``, ``--colour``) with their cameras at the images' own
    size: linear RGB; masks derived from the images (``rgb``: render/inverse/masks.py) or the mask
    file / alpha the input was masked by, else keyed with ``--mask-background``; ``--depths`` (with
    the noise model for ``sil+depth-noisy``)."""
    images = [Path(p) for p in args.images]
    if args.depths and len(args.depths) != len(images):
        raise InputError(f"{len(images)} images but {len(args.depths)} depth files")
    keying = keying_from_args(args)
    derive = evidence.masks == "images"
    if derive and args.masks:
        raise InputError("--inputs rgb derives the masks from the images: leave out --masks (or use --inputs sil)")
    read = read_images(images, None, "the first image", derive, keying, record=None)
    masks = read.masks if derive else np.stack([_given_mask(image, native[k][3], keying)
                                                for k, image in enumerate(images)])
    depths = [read_depth(Path(d), masks.shape[1:]) for d in args.depths or []]
    K = np.stack([n[0] for n in native])
    depth = depth_as(depths, len(images), evidence.depth, K, args.noise_seed, images[0],
                     "give --depths D1.npz ..., one per image")
    views = ObservedViews(K, np.stack([n[1] for n in native]), masks, depth, tuple(p.name for p in images),
                          rgb=read.rgb, background=read.background, mask_source=read.mask_source)
    check_cameras(views.K, views.T, views.size, args.cameras)
    return views


def _given_mask(image: Path, mask: np.ndarray | None, keying) -> np.ndarray:
    """The mask file or alpha the input image was masked by, else the ``--mask-background`` keying."""
    mask = mask if mask is not None else image_mask(image, image.name, keying)
    if mask is None:
        raise InputError(f"--refine needs masks: the image has no alpha channel (or an opaque one) ({MASK_HINT}; "
                         "or --inputs rgb to derive them)", image)
    return mask


def refine_prediction(mesh, views: ObservedViews, cfg: RefineConfig, output: Path, args: argparse.Namespace):
    """(vertices, faces, albedo (V, 3) sRGB or None) of the predicted mesh refined against ``views``
    (the guard may keep it as it is); prints what happened."""
    result = refine_with_progress(mesh.vertices, mesh.faces, views, cfg)
    after = result.after.mask_iou if result.after else float("nan")
    print(f"refinement: {result.outcome}; mask IoU {result.before.mask_iou:.3f} -> {after:.3f} "
          f"({result.iterations} iterations, {result.seconds:.1f} s)")
    if cfg.poses.enabled and result.accepted:
        path = cameras_path(output)
        write_json(path, views_json(views.with_cameras(result.T)))
        capture = write_capture_cameras(path, views.K, result.T, views.size, list(views.names), Path(args.cameras))
        print(f"wrote corrected cameras {path}" + (f" (capture frame: {capture})" if capture else ""))
    return result.vertices, result.faces, result.colors


def cameras_path(output: Path) -> Path:
    """Where ``--refine-poses`` writes the corrected cameras: beside the mesh, ``<mesh>.cameras.json``."""
    return output.with_name(output.stem + ".cameras.json")
