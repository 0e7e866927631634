"""``3d43d shapes``: look at and export the procedural ShapeNet-style categories.

    3d43d shapes gallery --out docs/img/gallery.png --seeds 6 --tile 96
    3d43d shapes export chair --seed 3 -o chair.ply
    3d43d shapes list
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core import configs
from core.errors import InputError

#: Mesh formats ``shapes export`` writes (trimesh's exporters, chosen by the suffix).
EXPORT_SUFFIXES = (".ply", ".obj", ".off", ".stl", ".glb")

HELP = "procedural categories: a gallery picture (rows = categories, columns = seeds), mesh export"


@dataclass(frozen=True)
class GalleryConfig:
    """What the gallery shows and how it is rendered."""

    categories: tuple[str, ...] = ("all",)
    """Rows: category names, or 'all' for the 13 categories."""
    seeds: int = 6
    """Columns: seeds first_seed, first_seed + 1, ..."""
    first_seed: int = 0
    """Seed of the first column."""
    tile: int = 96
    """Width and height of one tile in pixels."""
    spp: int = 32
    """Samples per pixel."""
    azimuth_deg: float = 35.0
    """Camera azimuth (0 = in front, on +z; towards +x)."""
    elevation_deg: float = 20.0
    """Camera elevation above the ground plane."""
    distance: float = 2.0
    """Camera distance from the object centre (normalized units)."""
    label_width: int = 90
    """Width of the column of category names on the left, pixels (0 = no labels)."""


def _categories(names: tuple[str, ...]) -> list[str]:
    from render.shapes import CATEGORIES

    if tuple(n.lower() for n in names) == ("all",):
        return list(CATEGORIES)
    bad = [n for n in names if n not in CATEGORIES]
    if bad:
        raise InputError(f"unknown categories {bad}; choose from all, {', '.join(CATEGORIES)}")
    return list(names)


def render_gallery(cfg: GalleryConfig, progress: bool = True) -> np.ndarray:
    """The gallery image (rows * tile, label_width + seeds * tile, 3) uint8, rendered with our renderer."""
    from PIL import Image, ImageDraw
    from tqdm import tqdm

    from render.renderer import RenderConfig, Renderer
    from render.shapes import generate
    from render.viewpoints import from_spherical

    rows = _categories(cfg.categories)
    if cfg.seeds < 1 or cfg.tile < 16:
        raise InputError(f"need seeds >= 1 and tile >= 16, got {cfg.seeds}, {cfg.tile}")
    renderer = Renderer(RenderConfig(width=cfg.tile, height=cfg.tile, spp=cfg.spp))
    view = from_spherical(np.array([cfg.azimuth_deg]), np.array([cfg.elevation_deg]), np.array([cfg.distance]))
    canvas = Image.new("RGB", (cfg.label_width + cfg.seeds * cfg.tile, len(rows) * cfg.tile), "white")
    draw = ImageDraw.Draw(canvas)
    bar = tqdm(total=len(rows) * cfg.seeds, unit="shape", desc="gallery", disable=not progress)
    for i, category in enumerate(rows):
        if cfg.label_width:
            draw.text((6, i * cfg.tile + cfg.tile // 2 - 6), category, fill=(0, 0, 0))
        for j in range(cfg.seeds):
            result = renderer.render(generate(category, cfg.first_seed + j), views=view, seed=j)
            canvas.paste(Image.fromarray(result.rgb[0][..., :3]), (cfg.label_width + j * cfg.tile, i * cfg.tile))
            bar.update(1)
    bar.close()
    return np.asarray(canvas)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="shapes_command", metavar="gallery|export|list", required=True)
    gallery = sub.add_parser("gallery", help="render a grid: rows = categories, columns = seeds")
    gallery.add_argument("--out", required=True, type=Path, help="output PNG")
    configs.add_arguments(gallery, GalleryConfig)
    export = sub.add_parser("export", help="write one generated mesh (with face colours) to a file")
    export.add_argument("category")
    export.add_argument("--seed", type=int, default=0)
    export.add_argument("-o", "--out", required=True, type=Path, help="mesh file (.ply, .obj, .glb, .stl, .off)")
    export.add_argument("--normalize", action="store_true", help="write it in the unit cube (OccNet normalization)")
    sub.add_parser("list", help="print the categories and their ShapeNet synset ids")


def run(args: argparse.Namespace) -> int:
    from render.shapes import CATEGORIES, SYNSETS, generate

    if args.shapes_command == "list":
        for name in CATEGORIES:
            print(f"{SYNSETS[name]}  {name}")
        return 0
    if args.shapes_command == "export":
        from core.atomic import atomic_path
        from render.groundtruth import normalize_mesh

        if args.out.suffix.lower() not in EXPORT_SUFFIXES:
            raise InputError(f"the output must end in one of {', '.join(EXPORT_SUFFIXES)} (the mesh format)", args.out)
        mesh = generate(args.category, args.seed)
        if args.normalize:
            mesh = normalize_mesh(mesh)[0]
        with atomic_path(args.out) as tmp:
            mesh.export(tmp)
        print(f"{args.category} seed {args.seed}: {len(mesh.vertices)} vertices, {len(mesh.faces)} faces -> {args.out}")
        return 0
    from PIL import Image

    from core.atomic import atomic_path

    cfg = configs.apply_overrides(GalleryConfig(), configs.overrides_from_args(args))
    image = render_gallery(cfg)
    with atomic_path(args.out) as tmp:
        Image.fromarray(image).save(tmp)
    print(f"gallery {image.shape[1]}x{image.shape[0]} -> {args.out}")
    return 0
