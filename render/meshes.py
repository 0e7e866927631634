"""Mesh input: find meshes (files, folders, ShapeNet v1/v2), load, validate, colour, normalize.

Everything a renderer needs ends up in a :class:`PreparedMesh`: normalized vertices (OccNet
normalization: ``loc`` = bounding-box centre, ``scale`` = largest bounding-box edge), triangles,
and one linear-RGB reflectance per vertex.  Colours come from, in order:

* per-face colours (``mesh.visual.face_colors``, e.g. procedural parts): the faces are unmerged
  so that each face keeps its own colour exactly;
* per-vertex colours;
* materials (OBJ ``.mtl`` is read by trimesh, one sub-mesh per material; GLB/GLTF PBR materials):
  the material's diffuse colour; an image texture with UVs is kept as a :class:`TextureMap` and
  looked up per pixel by the renderer (its vertex-sampled colours fill ``colors`` for everything
  else: ground truth, previews);
* otherwise the default colour.

Missing material or texture files (and misspelt ones: :mod:`render.materials`) are warnings: the
object renders with the material's ``Kd`` where known, else the default colour, and
:attr:`PreparedMesh.warnings` says what was missing; ``strict_materials`` makes them errors.
Bad input raises :class:`InputError` with one line naming the file and the problem.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from core.errors import InputError
from render.materials import forgiving_resolver, missing_references

#: Mesh file extensions read through trimesh.
MESH_SUFFIXES = (".obj", ".ply", ".stl", ".glb", ".gltf", ".off")
#: Category given to meshes that are not in a ShapeNet-style folder.
DEFAULT_CATEGORY = "meshes"


@dataclass(frozen=True)
class MeshSource:
    """One object to render: its file and its place in the output layout."""

    path: Path
    """The mesh file."""
    category: str
    """Output category folder (ShapeNet synset id, or :data:`DEFAULT_CATEGORY`)."""
    model_id: str
    """Output model id (ShapeNet model id, or the file stem)."""


#: Textures larger than this (either side) are downsampled when a mesh is prepared.
MAX_TEXTURE_SIZE = 2048


@dataclass(frozen=True)
class TextureMap:
    """An image texture on a contiguous part of a :class:`PreparedMesh` (one material)."""

    faces: tuple[int, int]
    """Range [start, stop) of the mesh's faces that carry it."""
    vertices: tuple[int, int]
    """Range [start, stop) of the mesh's vertices those faces use."""
    uv: np.ndarray
    """(stop - start, 2) float32 texture coordinates of those vertices, OpenGL convention (v up)."""
    image: np.ndarray
    """(H, W, 3) float32 linear-RGB reflectance (the sRGB file decoded), top row first."""


@dataclass(frozen=True)
class PreparedMesh:
    """A validated, coloured mesh in the normalized object frame."""

    vertices: np.ndarray
    """(V, 3) float32 normalized vertex positions (the object fits in [-0.5, 0.5]^3)."""
    faces: np.ndarray
    """(F, 3) uint32 triangle vertex indices."""
    colors: np.ndarray
    """(V, 3) float32 linear-RGB diffuse reflectance per vertex, in [0, 1]."""
    loc: np.ndarray
    """(3,) float64 bounding-box centre of the original mesh."""
    scale: float
    """Largest bounding-box edge of the original mesh."""
    source: str
    """Where the mesh came from (a path, or ``<trimesh>``)."""
    warnings: tuple[str, ...] = ()
    """What was missing and replaced (material or texture files), one line each."""
    textures: tuple[TextureMap, ...] = ()
    """Image textures looked up per pixel (faces not covered use ``colors``)."""

    def original_vertices(self) -> np.ndarray:
        """(V, 3) vertices in the original mesh coordinates: ``x_n * scale + loc``."""
        return self.vertices.astype(np.float64) * self.scale + self.loc


def srgb_to_linear(c: np.ndarray) -> np.ndarray:
    """sRGB-encoded values in [0, 1] (any shape) to linear RGB."""
    c = np.asarray(c, dtype=np.float64)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4)


def linear_to_srgb(linear: np.ndarray) -> np.ndarray:
    """Linear RGB (any shape) to sRGB in [0, 1], float32: the inverse of :func:`srgb_to_linear`
    (the renderer's 8-bit output is ``render.renderer.linear_to_srgb8``)."""
    c = np.clip(np.asarray(linear, np.float64), 0.0, 1.0)
    return np.where(c <= 0.0031308, 12.92 * c, 1.055 * np.power(c, 1 / 2.4) - 0.055).astype(np.float32)


def occnet_normalization(vertices: np.ndarray) -> tuple[np.ndarray, float]:
    """OccNet normalization of ``vertices`` (V, 3): ``(loc (3,), scale)`` = bbox centre, largest edge."""
    vertices = np.asarray(vertices, dtype=np.float64)
    if vertices.ndim != 2 or vertices.shape[1] != 3:
        raise ValueError(f"vertices must have shape (V, 3), got {vertices.shape}")
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    return (lo + hi) / 2.0, float((hi - lo).max())


# ---------------------------------------------------------------------------------------------
# Finding meshes.
# ---------------------------------------------------------------------------------------------


def _source_of(path: Path) -> MeshSource:
    if path.name == "model.obj" and path.parent.parent != path.parent:  # ShapeNet v1
        return MeshSource(path, path.parent.parent.name or DEFAULT_CATEGORY, path.parent.name)
    if path.name == "model_normalized.obj" and path.parent.name == "models":  # ShapeNet v2
        model = path.parent.parent
        return MeshSource(path, model.parent.name or DEFAULT_CATEGORY, model.name)
    return MeshSource(path, DEFAULT_CATEGORY, path.stem)


def find_meshes(inputs: list[str | Path]) -> list[MeshSource]:
    """Mesh files named by ``inputs`` (files or folders, searched recursively), sorted, deduplicated.

    ShapeNet v1 (``<synset>/<id>/model.obj``) and v2 (``<synset>/<id>/models/model_normalized.obj``)
    folders give ``category = synset`` and ``model_id = id``; other files ``category = "meshes"``
    and ``model_id = stem``.  Two inputs with the same (category, model_id) raise InputError.
    """
    found: dict[tuple[str, str], MeshSource] = {}
    for item in inputs:
        item = Path(item)
        if item.is_file():
            paths = [item]
        elif item.is_dir():
            paths = sorted(p for p in item.rglob("*") if p.suffix.lower() in MESH_SUFFIXES and p.is_file())
            shapenet = [p for p in paths if p.name in ("model.obj", "model_normalized.obj")]
            paths = shapenet or paths  # inside ShapeNet folders, ignore stray part files
        else:
            raise InputError("no such file or folder", item)
        for path in paths:
            src = _source_of(path.resolve())
            key = (src.category, src.model_id)
            if key in found and found[key].path != src.path:
                raise InputError(f"two inputs map to {src.category}/{src.model_id}: {found[key].path}", path)
            found[key] = src
    return sorted(found.values(), key=lambda s: (s.category, s.model_id))


# ---------------------------------------------------------------------------------------------
# Loading and validation.
# ---------------------------------------------------------------------------------------------


def load_mesh(path: str | Path, strict_materials: bool = False) -> tuple[list, list[str]]:
    """Read a mesh file into a list of ``trimesh.Trimesh`` (one per material, transforms applied)
    and the warnings about missing material and texture files (errors when ``strict_materials``)."""
    import trimesh

    path = Path(path)
    if not path.is_file():
        raise InputError("no such mesh file", path)
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise InputError(f"unsupported mesh format {path.suffix!r} (use {', '.join(MESH_SUFFIXES)})", path)
    missing = missing_references(path)
    for ref in missing:
        if ref.kind == "buffer" or strict_materials:
            hint = "" if ref.kind == "buffer" else " (without --strict-materials it renders with a fallback colour)"
            raise InputError(ref.message() + hint, path)
    warnings = [ref.message() for ref in missing]
    try:
        loaded = trimesh.load(path, process=False, resolver=forgiving_resolver(path))
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise InputError(unreadable(path, exc), path) from None
    if isinstance(loaded, trimesh.Scene):
        parts = [g for g in loaded.dump(concatenate=False) if isinstance(g, trimesh.Trimesh)]
    elif isinstance(loaded, trimesh.Trimesh):
        parts = [loaded]
    elif type(loaded).__name__ in ("PointCloud", "Path2D", "Path3D"):
        raise InputError(f"mesh has no faces (trimesh read a {type(loaded).__name__})", path)
    else:
        raise InputError(f"not a triangle mesh (trimesh read a {type(loaded).__name__})", path)
    if any(ref.kind == "material" for ref in missing):  # trimesh invents a grey material: use ours
        for part in parts:
            part.visual = trimesh.visual.ColorVisuals(part)
    return parts, warnings


def unreadable(path: Path, exc: Exception) -> str:
    """What is wrong with a mesh file trimesh failed to read with ``exc``: for an OBJ, the first line
    that is not valid (:func:`obj_problem`), else trimesh's error."""
    found = obj_problem(path) if path.suffix.lower() == ".obj" else None
    return found or f"cannot read mesh: {type(exc).__name__}: {exc}".splitlines()[0]


def obj_problem(path: Path) -> str | None:
    """The first invalid line of an OBJ file, said in words (a vertex coordinate that is no finite
    number, a face index that names no vertex read so far), or None."""
    import math

    vertices = 0
    with open(path, encoding="utf-8", errors="replace") as f:
        for number, line in enumerate(f, start=1):
            tokens = line.split()
            if not tokens:
                continue
            if tokens[0] == "v":
                for token in tokens[1:4]:
                    try:
                        ok = math.isfinite(float(token))
                    except ValueError:
                        ok = False
                    if not ok:
                        return f"line {number}: vertex coordinate {token!r} is not a finite number"
                vertices += 1
            elif tokens[0] == "f":
                for token in tokens[1:]:
                    index = token.split("/", 1)[0]
                    try:
                        k = int(index)
                    except ValueError:
                        return f"line {number}: face index {index!r} is not an integer"
                    if not (1 <= k <= vertices or -vertices <= k <= -1):
                        return (f"line {number}: face index {k} names no vertex (the file has {vertices} vertices "
                                "up to this line; OBJ indices start at 1)")
    return None


def has_area(vertices: np.ndarray, faces: np.ndarray) -> bool:
    """Whether the triangles ``faces`` (F, 3) of ``vertices`` (V, 3) have a surface area above
    rounding (relative to the mesh's size)."""
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    _, scale = occnet_normalization(vertices)
    return bool(scale > 0 and area > 1e-12 * scale ** 2)


def _texture_of(part) -> tuple[np.ndarray, np.ndarray] | None:
    """(uv (V, 2) float32, linear image (H, W, 3) float32) of a part with an image texture, else None."""
    visual = part.visual
    if getattr(visual, "kind", None) != "texture" or visual.uv is None or len(visual.uv) != len(part.vertices):
        return None
    material = visual.material
    image = getattr(material, "image", None) or getattr(material, "baseColorTexture", None)
    if image is None:
        return None
    from PIL import Image

    rgb = image.convert("RGB")
    if max(rgb.size) > MAX_TEXTURE_SIZE:
        factor = MAX_TEXTURE_SIZE / max(rgb.size)
        rgb = rgb.resize((max(1, round(rgb.size[0] * factor)), max(1, round(rgb.size[1] * factor))),
                         Image.Resampling.LANCZOS)
    linear = srgb_to_linear(np.asarray(rgb, np.float64) / 255.0)
    factor = getattr(material, "baseColorFactor", None)  # GLTF: texture x factor
    if factor is not None:
        linear = linear * np.asarray(factor, np.float64)[:3] / (255.0 if np.max(factor) > 1 else 1.0)
    return np.asarray(visual.uv, np.float32), np.clip(linear, 0.0, 1.0).astype(np.float32)


def _part_arrays(part, default_linear: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(vertices, faces, linear colours per vertex) of one trimesh part."""
    vertices = np.asarray(part.vertices, dtype=np.float64)
    faces = np.asarray(part.faces, dtype=np.int64).reshape(-1, 3)
    visual = part.visual
    kind = getattr(visual, "kind", None)
    if kind == "face":
        face_rgb = srgb_to_linear(np.asarray(visual.face_colors)[:, :3] / 255.0)
        return vertices[faces].reshape(-1, 3), np.arange(3 * len(faces)).reshape(-1, 3), np.repeat(face_rgb, 3, axis=0)
    if kind == "vertex":
        return vertices, faces, srgb_to_linear(np.asarray(visual.vertex_colors)[:, :3] / 255.0)
    if kind == "texture":
        material = visual.material
        image = getattr(material, "image", None) or getattr(material, "baseColorTexture", None)
        if image is not None and visual.uv is not None and len(visual.uv) == len(vertices):
            colors = np.asarray(visual.to_color().vertex_colors)[:, :3] / 255.0
            return vertices, faces, srgb_to_linear(colors)
        main = getattr(material, "main_color", None)
        if main is not None:
            rgb = srgb_to_linear(np.asarray(main)[:3] / 255.0)
            return vertices, faces, np.broadcast_to(rgb, vertices.shape)
    return vertices, faces, np.broadcast_to(default_linear, vertices.shape)


#: Faces above which preparing a mesh warns (rendering stays exact; ground truth and memory grow).
FACE_BUDGET = 2_000_000


def prepare_mesh(
    mesh, default_color: tuple[float, float, float] = (0.7, 0.7, 0.7), source: str | None = None,
    strict_materials: bool = False, face_budget: int = FACE_BUDGET,
) -> PreparedMesh:
    """Validate, colour and normalize ``mesh`` (a path, a ``trimesh.Trimesh`` or a list of them).

    ``default_color`` is sRGB in [0, 1], used where the mesh has no colours or materials.
    Raises InputError for empty meshes, non-finite vertices and zero surface area, and (with
    ``strict_materials``) for missing material or texture files.
    """
    import trimesh

    warnings: list[str] = []
    if isinstance(mesh, (str, Path)):
        source = str(mesh) if source is None else source
        parts, warnings = load_mesh(mesh, strict_materials)
    elif isinstance(mesh, trimesh.Trimesh):
        parts = [mesh]
    elif isinstance(mesh, trimesh.Scene):
        parts = [g for g in mesh.dump(concatenate=False) if isinstance(g, trimesh.Trimesh)]
    elif isinstance(mesh, (list, tuple)):
        parts = list(mesh)
    else:
        raise TypeError(f"mesh must be a path, trimesh.Trimesh/Scene or list of Trimesh, got {type(mesh).__name__}")
    source = source or "<trimesh>"
    default_linear = srgb_to_linear(np.asarray(default_color, dtype=np.float64))
    parts = [p for p in parts if len(p.faces)]
    arrays = [_part_arrays(p, default_linear) for p in parts]
    if not arrays:
        raise InputError("mesh has no faces", source)
    offsets = np.cumsum([0] + [len(v) for v, _, _ in arrays[:-1]])
    face_offsets = np.cumsum([0] + [len(f) for _, f, _ in arrays])
    textures = []
    for k, part in enumerate(parts):
        found = _texture_of(part)
        if found is not None and len(arrays[k][0]) == len(part.vertices):  # vertices kept as they are
            textures.append(TextureMap(faces=(int(face_offsets[k]), int(face_offsets[k + 1])),
                                       vertices=(int(offsets[k]), int(offsets[k] + len(arrays[k][0]))),
                                       uv=found[0], image=found[1]))
    vertices = np.concatenate([v for v, _, _ in arrays])
    faces = np.concatenate([f + o for (_, f, _), o in zip(arrays, offsets)])
    colors = np.concatenate([c for _, _, c in arrays])
    if len(vertices) == 0:
        raise InputError("mesh has no vertices", source)
    bad = ~np.isfinite(vertices).all(axis=1)
    if bad.any():
        line = obj_problem(Path(source)) if source.lower().endswith(".obj") and Path(source).is_file() else None
        raise InputError(f"mesh has {int(bad.sum())} vertices with NaN/inf coordinates" + (f" ({line})" if line else ""),
                         source)
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise InputError("mesh faces index missing vertices", source)
    if not has_area(vertices, faces):
        raise InputError("mesh has zero surface area", source)
    loc, scale = occnet_normalization(vertices)
    if face_budget and len(faces) > face_budget:
        warnings.append(f"{len(faces):,d} faces, above the face budget of {face_budget:,d}: rendered as it is, "
                        "but ground truth and memory grow with it (simplify it first if that matters)")
    return PreparedMesh(
        vertices=((vertices - loc) / scale).astype(np.float32),
        faces=faces.astype(np.uint32),
        colors=np.clip(colors, 0.0, 1.0).astype(np.float32),
        loc=loc,
        scale=scale,
        source=source,
        warnings=tuple(warnings),
        textures=tuple(textures),
    )
