"""Procedural stand-ins for the 13 ShapeNet categories used by OccNet and 3D-R2N2.

``generate(category, seed)`` returns a watertight, manifold :class:`trimesh.Trimesh` with
per-face colours (``mesh.visual.face_colors``), up = +y and the front facing +z, in metre-like
units (airplanes: fuselage length 1).  It is not normalized: :mod:`render.groundtruth`
normalizes the OccNet way.  The same ``(category, seed)`` always gives the same mesh.

Each generator composes primitives (:mod:`render.shapes.primitives`) whose number, proportions
and arrangement are drawn from the seed, then unites them with manifold3d's boolean union.
"""

from __future__ import annotations

import zlib
from typing import Callable

import numpy as np
import trimesh

from core.errors import InputError
from render.shapes.aircraft import airplane
from render.shapes.electronics import display, lamp, loudspeaker, telephone
from render.shapes.furniture import cabinet, table
from render.shapes.primitives import Assembly
from render.shapes.rifle import rifle
from render.shapes.seating import bench, chair, sofa
from render.shapes.vehicles import car, vessel

#: Category name -> generator of its parts.
GENERATORS: dict[str, Callable[[np.random.Generator], Assembly]] = {
    "airplane": airplane, "bench": bench, "cabinet": cabinet, "car": car, "chair": chair,
    "display": display, "lamp": lamp, "loudspeaker": loudspeaker, "rifle": rifle, "sofa": sofa,
    "table": table, "telephone": telephone, "vessel": vessel,
}

#: The 13 categories, in OccNet's order (alphabetical by synset id equals alphabetical by name).
CATEGORIES: tuple[str, ...] = tuple(GENERATORS)

#: ShapeNetCore synset id of each category.
SYNSETS: dict[str, str] = {
    "airplane": "02691156", "bench": "02828884", "cabinet": "02933112", "car": "02958343",
    "chair": "03001627", "display": "03211117", "lamp": "03636649", "loudspeaker": "03691459",
    "rifle": "04090263", "sofa": "04256520", "table": "04379243", "telephone": "04401088",
    "vessel": "04530566",
}


def category_rng(category: str, seed: int) -> np.random.Generator:
    """The random generator of ``(category, seed)``: independent streams per category."""
    return np.random.default_rng([zlib.crc32(category.encode()), int(seed)])


def generate(category: str, seed: int) -> trimesh.Trimesh:
    """A watertight coloured mesh of ``category`` (one of :data:`CATEGORIES`) for ``seed`` >= 0."""
    if category not in GENERATORS:
        raise InputError(f"unknown category {category!r}; expected one of {', '.join(CATEGORIES)}")
    if int(seed) < 0:
        raise InputError(f"seed must be >= 0, got {seed}")
    mesh = GENERATORS[category](category_rng(category, seed)).to_trimesh()
    mesh.metadata.update({"category": category, "seed": int(seed)})
    return mesh


__all__ = ["CATEGORIES", "GENERATORS", "SYNSETS", "category_rng", "generate"]
