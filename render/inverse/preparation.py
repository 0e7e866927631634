"""The start mesh of a refinement: checked, cleaned, brought to the vertex budget, oriented outwards.

A learned model's mesh is a poor optimization variable as it comes: marching cubes leaves tiny
fragments (Large Steps does not damp a small component's translation: they get flung away), far
more vertices than the views can constrain, and faces of either orientation (the silhouette
renderer's area emitter is one-sided).  :func:`prepare_start_mesh` fixes all three; :func:`remesh` is
the isotropic remeshing (gpytoolbox's Botsch–Kobbelt) refinement runs between rounds.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from core.errors import InputError
from render.meshes import has_area, unreadable

if TYPE_CHECKING:
    from render.inverse.refine import RefineConfig




def check_mesh(vertices: np.ndarray, faces: np.ndarray, where: str | None = None) -> None:
    """InputError for an empty, non-finite or zero-area mesh (Mitsuba cannot sample one)."""
    if len(faces) == 0 or len(vertices) == 0:
        raise InputError("the mesh is empty (no faces): nothing to refine or score", where)
    if not np.isfinite(vertices).all():
        raise InputError("the mesh has non-finite vertex coordinates", where)
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise InputError("the mesh has faces that index missing vertices", where)
    if not has_area(vertices, faces):
        raise InputError("the mesh has zero area (every triangle is degenerate): nothing to refine or score", where)


def read_mesh(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(vertices (V, 3), faces (F, 3)) of a mesh file to score or refine; InputError for a missing,
    unreadable, empty or non-finite one."""
    import trimesh  # here, not at the top: the refine and score commands' --help stay fast

    if not path.is_file():
        raise InputError("no such mesh file", path)
    try:
        mesh = trimesh.load(path, force="mesh", process=False)
    except Exception as exc:  # noqa: BLE001 - trimesh raises many kinds
        raise InputError(unreadable(path, exc), path) from None
    vertices, faces = np.asarray(mesh.vertices, np.float64), np.asarray(mesh.faces, np.int64).reshape(-1, 3)
    check_mesh(vertices, faces, str(path))
    return vertices, faces


def prepare_start_mesh(vertices: np.ndarray, faces: np.ndarray, config: "RefineConfig") -> tuple[np.ndarray, np.ndarray]:
    """Drop small components, simplify to the vertex budget, orient outwards: (V', 3), (F', 3)."""
    import trimesh

    mesh = trimesh.Trimesh(np.asarray(vertices, np.float64), np.asarray(faces, np.int64), process=True)
    parts = mesh.split(only_watertight=False)
    if len(parts) > 1:
        kept = [p for p in parts if len(p.faces) >= config.min_component_faces]
        mesh = trimesh.util.concatenate(kept or [max(parts, key=lambda p: len(p.faces))])
    if len(mesh.vertices) > config.vertex_budget:
        import fast_simplification

        reduction = 1.0 - config.vertex_budget / len(mesh.vertices)
        points, tris = fast_simplification.simplify(mesh.vertices.astype(np.float32), mesh.faces.astype(np.int32),
                                                    target_reduction=reduction)
        mesh = trimesh.Trimesh(points, tris, process=True)
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    trimesh.repair.fix_normals(mesh, multibody=True)
    return np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.uint32)


def remesh(vertices: np.ndarray, faces: np.ndarray, edge: float) -> tuple[np.ndarray, np.ndarray]:
    """Botsch–Kobbelt isotropic remeshing (gpytoolbox) to edge length ``edge``, oriented outwards."""
    import gpytoolbox
    import trimesh

    V, F = gpytoolbox.remesh_botsch(vertices.astype(np.float64), faces.astype(np.int32), i=5, h=float(edge))
    mesh = trimesh.Trimesh(V, F, process=True)
    trimesh.repair.fix_normals(mesh, multibody=True)
    return np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.uint32)


def mean_edge(vertices: np.ndarray, faces: np.ndarray) -> float:
    edges = vertices[faces[:, [1, 2, 0]]] - vertices[faces]
    return float(np.linalg.norm(edges, axis=-1).mean())
