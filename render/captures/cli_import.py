"""``3d43d import``: a capture made elsewhere as an object folder (docs/captures.md).

    3d43d import colmap SPARSE_DIR --images DIR [--masks DIR] --out OBJECT_DIR
    3d43d import nerfstudio transforms.json [--masks DIR] --out OBJECT_DIR
    3d43d import nerf-synthetic transforms_train.json [--masks DIR] --out OBJECT_DIR
        [--up x,y,z] [--center x,y,z] [--scale S] [--bbox x0,y0,z0,x1,y1,z1]

Masks: ``--masks DIR`` holds a PNG per image named like it (``a.jpg`` -> ``a.png`` or ``a.jpg.png``,
255 = object), else the images' alpha. The object folder (render/captures/importer.py) works with
``3d43d score``, ``refine`` and ``reconstruct``; those write meshes back in the capture's frame
(``--frame``, render/captures/frames.py).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from core import configs
from core.errors import InputError
from core.outputs import check_outputs
from render.captures.normalization import NormalizationConfig

HELP = "import a COLMAP model, nerfstudio transforms.json or NeRF-synthetic capture as an object folder"
#: format -> (what the positional argument is, its help)
FORMATS = {
    "colmap": ("SPARSE_DIR", "a COLMAP sparse model folder (cameras, images, points3D as .bin or .txt)"),
    "nerfstudio": ("TRANSFORMS", "a nerfstudio transforms.json"),
    "nerf-synthetic": ("TRANSFORMS", "a NeRF-synthetic transforms_{train,val,test}.json"),
}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="format", metavar="FORMAT", required=True)
    for name, (metavar, help_text) in FORMATS.items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.add_argument("source", type=Path, metavar=metavar, help=help_text)
        if name == "colmap":
            p.add_argument("--images", required=True, type=Path, metavar="DIR",
                           help="the folder the model's image names are relative to")
        p.add_argument("--masks", type=Path, metavar="DIR",
                       help="object masks, a PNG per image named like it (255 = object); default: the images' alpha")
        p.add_argument("--out", required=True, type=Path, metavar="OBJECT_DIR", help="the object folder to write")
        p.add_argument("--no-progress", action="store_true", help="no progress bar")
        configs.add_arguments(p, NormalizationConfig)


def run(args: argparse.Namespace) -> int:
    from render.captures.importer import import_capture

    check_outputs(folders={"--out": args.out})
    cfg = configs.apply_overrides(NormalizationConfig(), configs.overrides_from_args(args), where="normalization")
    if args.format == "colmap":
        from render.captures.colmap import read_colmap

        capture = read_colmap(args.source, args.images)
    else:
        from render.captures.transforms import read_transforms

        capture = read_transforms(args.source, args.format)
    source_folders = {args.source.resolve(), *(p.parent.resolve() for p in capture.images)}
    if args.out.resolve() in source_folders:
        raise InputError("--out would replace the capture's own folder: choose a new folder", args.out)
    imported = import_capture(capture, args.out, args.masks, cfg, progress=not args.no_progress)
    print(imported.summary())
    print(f"check it: 3d43d score MESH --views {args.out}  (MESH in the normalized frame; docs/captures.md)")
    return 0

