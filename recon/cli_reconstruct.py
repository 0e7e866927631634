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

``T`` maps the *normalized object frame* (the object centred at the origin, its largest
bounding-box edge 1, up = +y) to the camera. Views are matched to the images by file name when
every image's name appears among the views' ``file`` entries, otherwise by order. Images of any
size are resized to the run's input size with ``K`` scaled accordingly. Background: with
``--masks`` (255 = object) or an alpha channel, the background is replaced by ``--background``
(the renderer's white by default); otherwise the images are used as they are.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch

from render.configs import add_arguments as add_config_arguments
from render.configs import apply_overrides, overrides_from_args
from render.errors import InputError

HELP = "reconstruct a mesh from your own posed images with a trained run"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from recon.extraction import ExtractionConfig

    parser.add_argument("--run", required=True, metavar="RUN_DIR", help="a training run folder")
    parser.add_argument("images", nargs="+", metavar="IMAGE", help="input images (PNG/JPEG, RGB or RGBA)")
    parser.add_argument("--cameras", required=True, metavar="JSON", help="camera file (format: see the module doc)")
    parser.add_argument("-o", "--output", required=True, metavar="MESH", help="output mesh (.ply, .obj, .off, .stl)")
    parser.add_argument("--masks", nargs="+", metavar="MASK", help="object masks, one per image (255 = object)")
    parser.add_argument("--background", default="1,1,1", metavar="R,G,B",
                        help="colour in [0, 1] put behind the masked object (default: white, as rendered)")
    parser.add_argument("--checkpoint", choices=("best", "last"), default="best", help="checkpoint (default: best)")
    parser.add_argument("--device", default="auto", help="torch device, or auto (default)")
    add_config_arguments(parser, ExtractionConfig, prefix="extraction.")


# ---------------------------------------------------------------------------------------------
# Inputs
# ---------------------------------------------------------------------------------------------


def _matrix(view: dict, key: str, shape: tuple[int, int], where: str, path: Path) -> np.ndarray:
    try:
        value = np.asarray(view[key], dtype=np.float64)
    except (KeyError, TypeError, ValueError):
        raise InputError(f"{where} has no numeric {key!r}", path) from None
    if value.shape != shape or not np.isfinite(value).all():
        raise InputError(f"{where}: {key} must be a finite {shape[0]}x{shape[1]} matrix, got shape {value.shape}", path)
    return value


def read_camera_file(path: Path, images: list[Path]) -> tuple[np.ndarray, np.ndarray, tuple[int, int] | None]:
    """K (V, 3, 3), T (V, 3, 4) in image order, and the image size K refers to (or None)."""
    try:
        meta = json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError("no such camera file", path) from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"not valid JSON: {exc}", path) from None
    if not isinstance(meta, dict) or not isinstance(meta.get("views"), list):
        raise InputError("expected an object with a 'views' list", path)
    for key, want in (("frame", "opencv"), ("coordinates", "normalized")):
        if meta.get(key, want) != want:
            raise InputError(f"{key} must be {want!r}, got {meta[key]!r}", path)
    views = meta["views"]
    given = [p.name for p in images]
    if len(set(given)) != len(given):
        raise InputError(f"an image name is given twice: {' '.join(given)}")
    names = [Path(str(v.get("file", ""))).name if isinstance(v, dict) else "" for v in views]
    if all(p.name in names for p in images) and len(set(names)) == len(names):
        views = [views[names.index(p.name)] for p in images]
    elif len(views) != len(images):
        raise InputError(f"{len(images)} images but {len(views)} cameras", path)
    K = np.stack([_matrix(v, "K", (3, 3), f"view {i}", path) for i, v in enumerate(views)])
    T = np.stack([_matrix(v, "T", (3, 4), f"view {i}", path) for i, v in enumerate(views)])
    size = meta.get("image_size")
    if size is not None and (not isinstance(size, list) or len(size) != 2 or min(size) <= 0):
        raise InputError(f"image_size must be [W, H], got {size!r}", path)
    return K, T, None if size is None else (int(size[0]), int(size[1]))


def check_camera_sees_object(K: np.ndarray, T: np.ndarray, size: tuple[int, int], name: str, path: Path) -> None:
    """InputError unless the unit cube at the origin is in front of the camera and in its image."""
    from render.cameras import project

    corners = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    uv, depth = project(np.vstack([np.zeros((1, 3)), corners]), K, T)
    if depth[0] <= 0:
        raise InputError(f"camera of {name} has the object (the origin) behind it; is T world->camera, OpenCV?", path)
    front = uv[depth > 0]
    (u0, v0), (u1, v1) = front.min(axis=0), front.max(axis=0)
    if u1 < 0 or v1 < 0 or u0 > size[0] or v0 > size[1]:
        raise InputError(f"camera of {name} does not see the object region (the unit cube at the origin "
                         f"projects to u {u0:.0f}..{u1:.0f}, v {v0:.0f}..{v1:.0f}, image {size[0]}x{size[1]})", path)


def read_input_image(path: Path, mask_path: Path | None, background: np.ndarray, size: int) -> tuple[torch.Tensor, tuple[int, int]]:
    """(3, size, size) float in [0, 1] and the original (W, H); the background replaced when masked."""
    from PIL import Image

    def load(p: Path, mode: str) -> Image.Image:
        try:
            with Image.open(p) as im:
                im.load()
                return im.convert(mode)
        except FileNotFoundError:
            raise InputError("no such image", p) from None
        except Exception as exc:  # noqa: BLE001 - PIL raises many kinds
            raise InputError(f"unreadable image: {exc}", p) from None

    rgba = load(path, "RGBA")
    rgb = np.asarray(rgba, np.float32)[..., :3] / 255.0
    alpha = np.asarray(rgba, np.float32)[..., 3:] / 255.0
    if mask_path is not None:
        mask = load(mask_path, "L")
        if mask.size != rgba.size:
            raise InputError(f"mask is {mask.size[0]}x{mask.size[1]}, its image {rgba.size[0]}x{rgba.size[1]}", mask_path)
        alpha = np.asarray(mask, np.float32)[..., None] / 255.0
    rgb = alpha * rgb + (1.0 - alpha) * background
    resized = Image.fromarray((255 * rgb + 0.5).astype(np.uint8)).resize((size, size), Image.Resampling.BILINEAR)
    return torch.from_numpy(np.asarray(resized, np.float32) / 255.0).permute(2, 0, 1), rgba.size


def load_inputs(args: argparse.Namespace, size: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """images (V, 3, size, size), K (V, 3, 3) at ``size``, T (V, 3, 4) from the command line."""
    images = [Path(p) for p in args.images]
    masks = [Path(p) for p in args.masks] if args.masks else [None] * len(images)
    if len(masks) != len(images):
        raise InputError(f"{len(images)} images but {len(masks)} masks")
    try:
        background = np.array([float(c) for c in args.background.split(",")], np.float32)
    except ValueError:
        background = np.zeros(0)
    if background.shape != (3,) or not ((0 <= background) & (background <= 1)).all():
        raise InputError(f"--background must be R,G,B in [0, 1], got {args.background!r}")
    cameras = Path(args.cameras)
    K, T, camera_size = read_camera_file(cameras, images)
    tensors, Ks = [], []
    for image, mask, K_i, T_i in zip(images, masks, K, T):
        tensor, original = read_input_image(image, mask, background, size)
        K_i = K_i.copy()
        if camera_size is not None and camera_size != original:  # K given for another resolution
            K_i = np.diag([original[0] / camera_size[0], original[1] / camera_size[1], 1.0]) @ K_i
        check_camera_sees_object(K_i, T_i, original, image.name, cameras)
        tensors.append(tensor)
        Ks.append(np.diag([size / original[0], size / original[1], 1.0]) @ K_i)
    return torch.stack(tensors), torch.from_numpy(np.stack(Ks)).float(), torch.from_numpy(T).float()


# ---------------------------------------------------------------------------------------------
# Command
# ---------------------------------------------------------------------------------------------


def run(args: argparse.Namespace) -> int:
    from recon.evaluate import reconstruct, resolve_device
    from recon.extraction import ExtractionConfig
    from recon.runs import load_model
    from render.atomic import atomic_path

    output = Path(args.output)
    if output.suffix.lower() not in (".ply", ".obj", ".off", ".stl"):
        raise InputError("output must end in .ply, .obj, .off or .stl", output)
    overrides = {k.removeprefix("extraction."): v for k, v in overrides_from_args(args).items()}
    config = apply_overrides(ExtractionConfig(), overrides, where="extraction")
    device = resolve_device(args.device)
    model, _, info = load_model(args.run, which=args.checkpoint, device=device)
    images, K, T = load_inputs(args, int(info["image_size"]))
    start = time.perf_counter()
    result = reconstruct(model, images, K, T, config, device)
    seconds = time.perf_counter() - start
    if len(result.mesh.faces) == 0:
        print(f"the model predicts no surface at probability {config.threshold} (try a lower --extraction.threshold)")
        return 1
    with atomic_path(output) as tmp:
        result.mesh.export(tmp)
    print(f"wrote {output}: {len(result.mesh.vertices):,d} vertices, {len(result.mesh.faces):,d} faces, "
          f"from {len(images)} views at {info['image_size']} px, {result.n_queries:,d} queries, {seconds:.1f} s")
    return 0
