"""The start mesh of a refinement: checked, cleaned, brought to the vertex budget, oriented outwards.

A learned model's mesh is a poor optimization variable as it comes: marching cubes leaves tiny
fragments (Large Steps does not damp a small component's translation: they get flung away), far
more vertices than the views can constrain, and faces of either orientation (the silhouette
renderer's area emitter is one-sided).  A coarse start (a convex hull, a primitive, a low-poly
mesh) has the opposite problem: refinement only moves vertices, so a 90-vertex hull cannot take
the shape of a bunny however good the evidence.  :func:`prepare_start_mesh` fixes all of these:
it drops fragments, simplifies a fine mesh to the budget (fast-simplification's quadric
decimation) or remeshes a coarse one *up* to it, and orients the result outwards.

:func:`remesh` is Botsch & Kobbelt's isotropic remeshing ("A Remeshing Approach to
Multiresolution Modeling", SGP 2004; gpytoolbox's ``remesh_botsch``: edge splits, collapses,
flips and tangential smoothing, projected back onto the input surface), used both to bring a
coarse start up to the budget and between rounds of refinement, so that triangles stay well
shaped as the surface moves (at the edge length that keeps the vertex count as the area
changes).  The edge length for a vertex count comes from the surface area (:func:`budget_edge`).  Meshes gpytoolbox cannot remesh (non-manifold edges) are subdivided
instead (:func:`subdivide_to_budget`) when coarse, and kept as they are between rounds.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from core.errors import InputError
from render.meshes import has_area, unreadable

if TYPE_CHECKING:
    from render.inverse.refine import RefineConfig

#: A start mesh with fewer vertices than this fraction of ``vertex_budget`` (500 of the default 5000:
#: convex hulls, primitives, low-poly models) is remeshed up to the budget.  Finer ones keep their
#: resolution: a 642-vertex icosphere refined from 5 silhouettes in 100 iterations reaches IoU >= 0.95
#: with its 642 vertices but 0.92 remeshed to 5000 (Large Steps' fixed λ smooths less on a finer mesh).
COARSE_FRACTION = 0.1
#: Botsch–Kobbelt iterations that bring a coarse start to the budget's edge length (5 leave a
#: 30-vertex hull's long edges half split: 3x the budget on thin shapes; 10 converge within ~10%).
UPSAMPLE_ITERATIONS = 10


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
    """Drop small components, bring the mesh to about ``config.vertex_budget`` vertices (simplify a
    fine one; remesh one under ``COARSE_FRACTION`` of the budget up to it), orient outwards:
    (V', 3) float32, (F', 3) uint32."""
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
    elif len(mesh.vertices) < COARSE_FRACTION * config.vertex_budget:
        mesh = trimesh.Trimesh(*upsample_to_budget(mesh.vertices, mesh.faces, config.vertex_budget), process=True)
    mesh.update_faces(mesh.nondegenerate_faces())
    mesh.remove_unreferenced_vertices()
    trimesh.repair.fix_normals(mesh, multibody=True)
    return np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.uint32)


def budget_edge(vertices: np.ndarray, faces: np.ndarray, budget: int) -> float:
    """The edge length h at which an isotropic mesh of this surface has about ``budget`` vertices.

    Equilateral triangles of side h cover an area A with F = 4A / (√3 h²) faces, and a closed
    triangle mesh has V ≈ F / 2 vertices, so h = √(2A / (√3 V)).
    """
    corners = np.asarray(vertices, np.float64)[np.asarray(faces, np.int64)]
    area = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1).sum()
    return float(np.sqrt(2.0 * area / (np.sqrt(3.0) * budget)))


def upsample_to_budget(vertices: np.ndarray, faces: np.ndarray, budget: int) -> tuple[np.ndarray, np.ndarray]:
    """A coarse mesh brought up to about ``budget`` vertices: remeshed to :func:`budget_edge` keeping its
    creases (dihedral angles above 45°: a box stays a box, an exact start stays itself), once more
    with a longer edge when the creases' short edges overshoot the budget by half; subdivided
    (:func:`subdivide_to_budget`) when gpytoolbox cannot remesh it."""
    edge = budget_edge(vertices, faces, budget)
    remeshed = _remesh_botsch(vertices, faces, edge, UPSAMPLE_ITERATIONS, creases=True)
    if remeshed is not None and len(remeshed[0]) > 1.5 * budget:
        remeshed = _remesh_botsch(vertices, faces, edge * np.sqrt(len(remeshed[0]) / budget), UPSAMPLE_ITERATIONS,
                                  creases=True)
    return remeshed if remeshed is not None else subdivide_to_budget(vertices, faces, budget)


def subdivide_to_budget(vertices: np.ndarray, faces: np.ndarray, budget: int) -> tuple[np.ndarray, np.ndarray]:
    """Midpoint subdivision (each triangle into four, the surface unchanged) while the result stays
    within 1.5x ``budget`` vertices (a closed mesh's count grows about fourfold per round)."""
    import trimesh

    vertices, faces = np.asarray(vertices, np.float64), np.asarray(faces, np.int64)
    while 4 * len(vertices) <= 1.5 * budget:
        vertices, faces = trimesh.remesh.subdivide(vertices, faces)
    return vertices, faces


def _remesh_botsch(vertices: np.ndarray, faces: np.ndarray, edge: float, iterations: int,
                   creases: bool = False) -> tuple[np.ndarray, np.ndarray] | None:
    """gpytoolbox's Botsch–Kobbelt remeshing (``creases``: edges of dihedral angle above 45° kept as
    features), or None where it refuses the mesh (non-manifold edges) or returns no finite surface."""
    import gpytoolbox

    try:
        with np.errstate(divide="ignore", invalid="ignore"):  # its crease detection divides by zero-area normals
            V, F = gpytoolbox.remesh_botsch(np.asarray(vertices, np.float64), np.asarray(faces, np.int32),
                                            i=iterations, h=float(edge), detect_feature_edges=creases)
    except ValueError:  # "Input mesh is non-manifold."
        return None
    if len(F) == 0 or not np.isfinite(V).all():
        return None
    return V, F


def remesh(vertices: np.ndarray, faces: np.ndarray, edge: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Botsch–Kobbelt isotropic remeshing (gpytoolbox) to edge length ``edge`` (0: the edge that keeps
    the vertex count for the mesh's current area, :func:`budget_edge`), creases kept, oriented
    outwards; a mesh it cannot remesh (non-manifold edges) is returned as it is."""
    import trimesh

    edge = edge or budget_edge(vertices, faces, len(vertices))
    remeshed = _remesh_botsch(vertices, faces, edge, iterations=5, creases=True)
    if remeshed is None:
        return np.asarray(vertices, np.float32), np.asarray(faces, np.uint32)
    mesh = trimesh.Trimesh(*remeshed, process=True)
    trimesh.repair.fix_normals(mesh, multibody=True)
    return np.asarray(mesh.vertices, np.float32), np.asarray(mesh.faces, np.uint32)


def mean_edge(vertices: np.ndarray, faces: np.ndarray) -> float:
    edges = vertices[faces[:, [1, 2, 0]]] - vertices[faces]
    return float(np.linalg.norm(edges, axis=-1).mean())
