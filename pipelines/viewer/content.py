"""What one object shows, and the readers of an object folder (docs/conventions.md layout).

An :class:`ObjectContent` is plain data (cameras, meshes, point sets, metric tables), built by
the sources (:mod:`.sources`, :mod:`.evaluation`) and drawn by :mod:`.scene`, so the scene can
be checked without a browser and a source without a server.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from core.errors import InputError
from render import layout

#: Colours (8-bit sRGB) of the groups of the scene, one place for all.
COLORS = {
    "views": (40, 90, 230),  # the object's cameras
    "input views": (40, 90, 230),  # the true cameras of an evaluation's input views
    "given cameras": (230, 200, 0),  # the cameras a model was given (noisy-pose regimes), yellow
    "corrected cameras": (200, 40, 200),  # after pose refinement
    "mesh": (60, 190, 90),  # a mesh without colours of its own
    "ground truth": (60, 190, 90),
    "inside": (220, 40, 40),
    "outside": (60, 120, 220),
    "surface": (30, 30, 30),
}
#: Colours of the runs' predictions (the first run orange) and of the refinement variants (blues), in turn.
RUN_COLORS = ((235, 110, 30), (200, 60, 160), (160, 110, 40), (225, 190, 30))
VARIANT_COLORS = ((40, 170, 220), (60, 80, 200), (20, 140, 140))
#: Suffixes of mesh files the viewer opens on their own (with a cameras.json beside them).
MESH_SUFFIXES = (".ply", ".obj", ".stl", ".off", ".glb", ".gltf")


@dataclass
class Camera:
    """One camera drawn as a frustum (OpenCV, normalized frame)."""

    name: str
    """Node name (``view 003``)."""
    K: np.ndarray
    """(3, 3) pixel intrinsics."""
    T: np.ndarray
    """(3, 4) world-to-camera extrinsics."""
    size: tuple[int, int]
    """Image size (W, H)."""
    group: str = "views"
    """Toggle group and colour (:data:`COLORS`)."""
    files: dict[str, Path] = field(default_factory=dict)
    """Its image, mask and depth files (``img``, ``mask``, ``depth``) where they exist."""
    cell: str | None = None
    """Evaluation cell it belongs to (None: every cell)."""


@dataclass
class Layer:
    """A mesh or a point set."""

    name: str
    """Node name (also its label in the panel)."""
    group: str
    """Toggle group (``mesh``, ``ground truth``, a run label, ``occupancy points``, ...)."""
    vertices: np.ndarray
    """(N, 3) vertices or points, normalized frame."""
    faces: np.ndarray | None = None
    """(F, 3) faces; None for a point set."""
    colors: np.ndarray | None = None
    """(N, 3) uint8 per-vertex / per-point colours, or None for :attr:`color`."""
    color: tuple[int, int, int] = COLORS["mesh"]
    """One colour for all (when :attr:`colors` is None)."""
    visible: bool = True
    """Shown when the object is loaded."""
    cell: str | None = None
    """Evaluation cell it belongs to (None: every cell)."""
    note: str = ""
    """Said in the panel (e.g. that it was decimated)."""


@dataclass
class ObjectContent:
    """Everything the viewer shows of one object."""

    title: str
    """Heading of the panel (``chair/chair-00003``)."""
    cameras: list[Camera] = field(default_factory=list)
    layers: list[Layer] = field(default_factory=list)
    cells: list[str] = field(default_factory=list)
    """Evaluation cells (``1v-all``), in order; empty outside evaluations."""
    metrics: dict[str, list[tuple[str, dict[str, str]]]] = field(default_factory=dict)
    """Per cell: (row label, {column: value as objects.csv holds it})."""
    notes: list[str] = field(default_factory=list)
    """Sentences for the panel (what is missing, what was decimated)."""


def read_cameras(path: Path) -> dict[str, Any]:
    """A ``cameras.json`` (docs/conventions.md), checked by the project's camera-file reader
    (:func:`render.inverse.observations.read_camera_json`); InputError when missing or malformed."""
    from render.inverse.observations import camera_arrays, read_camera_json

    doc, views = read_camera_json(path)
    _, _, size = camera_arrays(doc, views, path)
    if size is None:
        raise InputError("cameras.json has no image_size [W, H]", path)
    doc["image_size"] = list(size)
    return doc


def object_cameras(folder: Path, doc: dict[str, Any], ids: list[int] | None = None, group: str = "views",
                   cell: str | None = None, T_override: np.ndarray | None = None) -> list[Camera]:
    """Cameras of views ``ids`` (all when None) of an object folder; ``T_override`` (len(ids), 3, 4)
    replaces their extrinsics (the given cameras of a noisy-pose cell)."""
    views = doc["views"]
    ids = list(range(len(views))) if ids is None else ids
    size = tuple(doc["image_size"])
    cams = []
    for j, k in enumerate(ids):
        v = views[k]
        paths = layout.view_paths(folder, k)
        paths["img"] = folder / v.get("file", paths["img"].relative_to(folder).as_posix())
        files = {kind: p for kind, p in paths.items() if kind != "normal" and p.is_file()}
        T = np.asarray(v["T"], float).reshape(3, 4) if T_override is None else np.asarray(T_override[j], float)
        prefix = "" if group == "views" else f"{group} "
        cams.append(Camera(f"{prefix}view {layout.view_name(k)}", np.asarray(v["K"], float).reshape(3, 3), T,
                           size, group, files, cell))
    return cams


def _srgb8(linear: np.ndarray) -> np.ndarray:
    from render.meshes import linear_to_srgb

    return np.round(linear_to_srgb(linear) * 255).astype(np.uint8)


def object_mesh(folder: Path, doc: dict[str, Any]) -> tuple[Layer | None, str]:
    """The object's mesh in the normalized frame, found from ``cameras.json``'s ``source`` (a
    mesh file, or ``procedural:<category>:<seed>``), with its own colours; (None, why) when none."""
    from render.meshes import prepare_mesh

    source = str(doc.get("source") or "")
    if source.startswith("procedural:"):
        from render.shapes import generate

        _, name, seed = source.split(":")
        mesh: Any = generate(name, int(seed))
    elif source and Path(source).is_file():
        mesh = Path(source)
    else:
        return None, f"no mesh: cameras.json's source {source!r} is not a readable file" if source else \
            "no mesh: cameras.json names no source"
    prepared = prepare_mesh(mesh, source=source)
    if not np.allclose(prepared.loc, doc.get("loc", prepared.loc), atol=1e-4) or \
            not np.isclose(prepared.scale, doc.get("scale", prepared.scale), rtol=1e-4):
        return None, f"no mesh: {source} is not the mesh these cameras were made of (another loc/scale)"
    return Layer("mesh", "mesh", prepared.vertices, prepared.faces.astype(np.int64),
                 colors=_srgb8(prepared.colors)), ""


def subsample(points: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """Indices of at most ``n`` of ``points``, drawn without replacement (a fixed seed)."""
    if len(points) <= n:
        return np.arange(len(points))
    return np.sort(np.random.default_rng(seed).choice(len(points), n, replace=False))


def point_layers(folder: Path, max_points: int) -> list[Layer]:
    """Occupancy points (inside / outside coloured) and surface samples of an object, where its
    ``points.npz`` / ``pointcloud.npz`` exist; hidden at first."""
    from render.groundtruth import read_points

    layers = []
    if (folder / "points.npz").is_file():
        found = read_points(folder / "points.npz")
        pts, occ = np.asarray(found["points"], np.float32), np.asarray(found["occupancies"], bool)
        keep = subsample(pts, max_points)
        colors = np.where(occ[keep, None], COLORS["inside"], COLORS["outside"]).astype(np.uint8)
        layers.append(Layer("occupancy points", "occupancy points", pts[keep], colors=colors, visible=False,
                            note=f"occupancy points: {len(keep):,d} of {len(pts):,d} (red inside, blue outside)"))
    if (folder / "pointcloud.npz").is_file():
        with np.load(folder / "pointcloud.npz") as data:
            pts = np.asarray(data["points"], np.float32)
        keep = subsample(pts, max_points)
        layers.append(Layer("surface samples", "surface samples", pts[keep], color=COLORS["surface"], visible=False,
                            note=f"surface samples: {len(keep):,d} of {len(pts):,d}"))
    return layers


def object_folder_content(folder: Path, max_points: int, title: str | None = None) -> ObjectContent:
    """An object folder of ``render`` / ``dataset make``: its cameras, mesh and point files."""
    doc = read_cameras(folder / "cameras.json")
    content = ObjectContent(title or folder.name, cameras=object_cameras(folder, doc))
    mesh, why = object_mesh(folder, doc)
    if mesh is not None:
        content.layers.append(mesh)
    else:
        content.notes.append(why)
    content.layers += point_layers(folder, max_points)
    return content


def mesh_file_content(path: Path, max_points: int) -> ObjectContent:
    """A single mesh file, with the cameras of a ``cameras.json`` beside it (same frame as the mesh)
    and the corrected cameras of pose refinement (``<stem>.cameras.json``, as ``3d43d refine`` writes)."""
    import trimesh

    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as exc:  # noqa: BLE001 - trimesh raises many kinds for unreadable files
        raise InputError(f"not a readable mesh ({type(exc).__name__}: {exc})", path) from None
    if not len(getattr(mesh, "faces", ())):
        raise InputError("mesh has no faces", path)
    vertices = np.asarray(mesh.vertices, np.float64)
    content = ObjectContent(path.name)
    cams = path.parent / "cameras.json"
    if cams.is_file():
        doc = read_cameras(cams)
        content.cameras = object_cameras(path.parent, doc)
        source = doc.get("source")
        if source and Path(source).is_file() and Path(source).resolve() == path.resolve():  # the original mesh
            vertices = (vertices - np.asarray(doc.get("loc", 0.0))) / float(doc.get("scale", 1.0))
    corrected = path.with_name(path.stem + ".cameras.json")  # `3d43d refine --refine-poses` writes them
    if corrected.is_file():
        content.cameras += object_cameras(path.parent, read_cameras(corrected), group="corrected cameras")
    elif not cams.is_file():
        content.notes.append(f"no cameras.json beside {path.name}: no cameras shown")
    content.layers.append(Layer(path.stem, "mesh", vertices.astype(np.float32), np.asarray(mesh.faces, np.int64),
                                colors=_mesh_colors(mesh)))
    return content


def _mesh_colors(mesh) -> np.ndarray | None:
    """Per-vertex sRGB colours of a trimesh that has vertex colours of its own, else None."""
    if getattr(mesh.visual, "kind", None) == "vertex":
        return np.asarray(mesh.visual.vertex_colors)[:, :3].astype(np.uint8)
    return None
