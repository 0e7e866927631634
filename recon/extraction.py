"""Mesh extraction from an occupancy field: OccNet's MISE and a dense-grid extractor.

A *field* is a callable ``points (N, 3) float32 tensor, world frame -> logits (N,)``; probability
is ``sigmoid(logit)``. Both extractors evaluate the field on a regular grid of the padded unit cube
``[-(1 + padding)/2, (1 + padding)/2]^3`` with ``cells = resolution_0 * 2**upsampling_steps`` cells
per axis (``cells + 1`` grid points), run scikit-image's marching cubes at the logit of
``threshold`` and map vertices back to the cube exactly (:func:`grid_to_world`).

MISE (Mescheder et al. 2019, "Occupancy Networks", Sec. 3.3): evaluate the coarse grid; at each
level, subdivide the voxels whose corners are not all on the same side of the threshold, evaluate
only the grid points inside them and fill the other new points by trilinear interpolation of
their coarse voxel (which, all corners being on one side, cannot create a surface).
As in ``im2mesh``, the grid is padded by one layer of "outside" before marching cubes so every
surface is closed.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Callable, Literal

import numpy as np
import torch
import trimesh

from core.errors import InputError

#: points (N, 3) world frame -> occupancy logits (N,)
Field = Callable[[torch.Tensor], torch.Tensor]

#: logit used to pad the grid outside the cube ("surely empty"), as im2mesh's -1e6
_OUTSIDE_LOGIT = -1e6


@dataclass(frozen=True)
class ExtractionConfig:
    method: Literal["mise", "dense"] = "mise"
    """Extractor: OccNet's multi-resolution iso-surface extraction, or every grid point."""
    resolution_0: int = 32
    """Cells per axis of the initial (coarsest) grid."""
    upsampling_steps: int = 2
    """Number of 2x subdivisions; final cells per axis = resolution_0 * 2**upsampling_steps."""
    padding: float = 0.1
    """The grid spans the unit cube grown by this fraction: [-(1+padding)/2, (1+padding)/2]^3."""
    threshold: float = 0.2
    """Iso-level on the occupancy *probability* (OccNet's image setting: 0.2)."""
    batch_points: int = 100_000
    """Points per field call."""
    refinement_steps: int = 0
    """OccNet's mesh refinement (RMSprop on vertices, needs field gradients); 0 = off."""
    simplify_faces: int = 0
    """Quadric decimation to this many faces (fast-simplification); 0 = off."""

    def __post_init__(self) -> None:
        if self.resolution_0 < 1 or self.upsampling_steps < 0:
            raise InputError(
                f"extraction needs resolution_0 >= 1 and upsampling_steps >= 0, "
                f"got {self.resolution_0} and {self.upsampling_steps}"
            )
        if not 0.0 < self.threshold < 1.0:
            raise InputError(f"extraction.threshold is a probability in (0, 1), got {self.threshold}")
        if self.padding < 0 or self.batch_points < 1 or self.refinement_steps < 0 or self.simplify_faces < 0:
            raise InputError("extraction.padding, batch_points, refinement_steps, simplify_faces must be >= 0")

    @property
    def cells(self) -> int:
        """Cells per axis of the final grid."""
        return self.resolution_0 * 2**self.upsampling_steps

    @property
    def threshold_logit(self) -> float:
        """The iso-level in logit space, ``log(t / (1 - t))``."""
        return math.log(self.threshold) - math.log1p(-self.threshold)


@dataclass
class ExtractionResult:
    mesh: trimesh.Trimesh
    """The extracted mesh (world frame); no faces when the field has no surface in the cube."""
    n_queries: int
    """Number of points at which the field was evaluated."""
    logits: np.ndarray
    """(cells+1, cells+1, cells+1) float32 logits of the final grid (MISE: partly interpolated)."""
    extracted_faces: int = 0
    """Faces of the marching-cubes mesh before simplification (``simplify_faces``)."""


# ---------------------------------------------------------------------------------------------
# Grid <-> world coordinates
# ---------------------------------------------------------------------------------------------


def grid_to_world(indices: np.ndarray, cells: int, padding: float) -> np.ndarray:
    """Map (fractional) grid indices (N, 3) in ``[0, cells]`` to world points (N, 3).

    Index 0 maps to ``-(1 + padding)/2`` and index ``cells`` to ``+(1 + padding)/2``.
    """
    indices = np.asarray(indices, dtype=np.float64)
    if indices.ndim != 2 or indices.shape[1] != 3:
        raise ValueError(f"indices must have shape (N, 3), got {indices.shape}")
    return (1.0 + padding) * (indices / cells - 0.5)


def world_to_grid(points: np.ndarray, cells: int, padding: float) -> np.ndarray:
    """Inverse of :func:`grid_to_world`: world points (N, 3) -> fractional grid indices (N, 3)."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points must have shape (N, 3), got {points.shape}")
    return (points / (1.0 + padding) + 0.5) * cells


def grid_indices(cells: int, stride: int = 1) -> np.ndarray:
    """All grid indices (M, 3) int64 of a ``(cells+1)^3`` grid taken every ``stride``, C order."""
    axis = np.arange(0, cells + 1, stride)
    return np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)


# ---------------------------------------------------------------------------------------------
# Field evaluation, marching cubes
# ---------------------------------------------------------------------------------------------


def evaluate_field(field: Field, points: np.ndarray, batch_points: int) -> np.ndarray:
    """Evaluate ``field`` on world points (N, 3) in batches, without gradients -> logits (N,)."""
    out = np.empty(len(points), dtype=np.float32)
    with torch.no_grad():
        for start in range(0, len(points), batch_points):
            chunk = torch.from_numpy(np.ascontiguousarray(points[start : start + batch_points], np.float32))
            logits = field(chunk)
            if logits.shape != (len(chunk),):
                raise ValueError(f"field must return logits of shape ({len(chunk)},), got {tuple(logits.shape)}")
            out[start : start + len(chunk)] = logits.detach().cpu().numpy()
    return out


def empty_mesh() -> trimesh.Trimesh:
    """A mesh with no vertices and no faces."""
    return trimesh.Trimesh(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), process=False)


def marching_cubes_grid(logits: np.ndarray, level: float, padding: float) -> trimesh.Trimesh:
    """Iso-surface of a ``(n+1)^3`` logit grid over the padded cube, world-frame vertices.

    The grid is padded with one layer of "outside" so the surface is closed; faces are oriented
    with outward normals (inside = higher logits). No surface -> :func:`empty_mesh`.
    """
    from skimage.measure import marching_cubes

    if logits.ndim != 3 or len(set(logits.shape)) != 1:
        raise ValueError(f"logits must be a cubic grid (n+1, n+1, n+1), got {logits.shape}")
    cells = logits.shape[0] - 1
    padded = np.pad(logits.astype(np.float32), 1, mode="constant", constant_values=_OUTSIDE_LOGIT)
    if not padded.max() > level:
        return empty_mesh()
    vertices, faces, _, _ = marching_cubes(padded, level=level, gradient_direction="ascent")
    vertices = grid_to_world(vertices - 1.0, cells, padding)
    return trimesh.Trimesh(vertices, faces.astype(np.int64), process=False)


# ---------------------------------------------------------------------------------------------
# Dense grid and MISE
# ---------------------------------------------------------------------------------------------


def dense_logits(field: Field, config: ExtractionConfig) -> tuple[np.ndarray, int]:
    """Field logits on every point of the final grid -> ((cells+1)^3 grid, number of queries)."""
    cells = config.cells
    points = grid_to_world(grid_indices(cells), cells, config.padding)
    values = evaluate_field(field, points, config.batch_points)
    return values.reshape((cells + 1,) * 3), len(points)


def upsample_grid(grid: np.ndarray) -> np.ndarray:
    """Trilinear 2x upsampling of a vertex grid: (n+1)^3 -> (2n+1)^3, original points kept."""
    for axis in range(3):
        grid = np.moveaxis(grid, axis, 0)
        out = np.empty((2 * grid.shape[0] - 1,) + grid.shape[1:], dtype=grid.dtype)
        out[0::2] = grid
        out[1::2] = 0.5 * (grid[:-1] + grid[1:])
        grid = np.moveaxis(out, 0, axis)
    return grid


def surface_cells(grid: np.ndarray, level: float) -> np.ndarray:
    """Cells (n, n, n) bool whose 8 corners of the (n+1)^3 vertex grid lie on both sides of level."""
    inside = grid > level
    any_in = np.zeros(tuple(s - 1 for s in grid.shape), dtype=bool)
    all_in = np.ones_like(any_in)
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                corner = inside[dx : dx + any_in.shape[0], dy : dy + any_in.shape[1], dz : dz + any_in.shape[2]]
                any_in |= corner
                all_in &= corner
    return any_in & ~all_in


def _points_of_cells(cells_mask: np.ndarray) -> np.ndarray:
    """Vertex mask (2n+1)^3 of the finer grid: all 27 fine points of each marked coarse cell."""
    n = cells_mask.shape[0]
    mask = np.zeros((2 * n + 1,) * 3, dtype=bool)
    for ox in range(3):
        for oy in range(3):
            for oz in range(3):
                mask[ox : ox + 2 * n : 2, oy : oy + 2 * n : 2, oz : oz + 2 * n : 2] |= cells_mask
    return mask


def mise_logits(field: Field, config: ExtractionConfig) -> tuple[np.ndarray, int]:
    """OccNet's multi-resolution iso-surface extraction -> ((cells+1)^3 logit grid, queries).

    Points that MISE never evaluates hold trilinear interpolations of their coarse voxel.
    """
    level = config.threshold_logit
    cells = config.resolution_0
    points = grid_to_world(grid_indices(cells), cells, config.padding)
    grid = evaluate_field(field, points, config.batch_points).reshape((cells + 1,) * 3)
    n_queries = len(points)
    for _ in range(config.upsampling_steps):
        active = surface_cells(grid, level)
        known = np.zeros((2 * cells + 1,) * 3, dtype=bool)
        known[::2, ::2, ::2] = True
        grid = upsample_grid(grid)
        cells *= 2
        query = _points_of_cells(active) & ~known
        index = np.argwhere(query)
        if len(index):
            values = evaluate_field(field, grid_to_world(index, cells, config.padding), config.batch_points)
            grid[query] = values  # argwhere and boolean indexing share C order
            n_queries += len(index)
    return grid, n_queries


# ---------------------------------------------------------------------------------------------
# Refinement, simplification, entry point
# ---------------------------------------------------------------------------------------------


def refine_mesh(
    mesh: trimesh.Trimesh, field: Field, threshold: float, steps: int, seed: int = 0
) -> trimesh.Trimesh:
    """OccNet's refinement: move vertices so random face points sit on the iso-level.

    Loss per step = mean (p(x) - threshold)^2 over one random point per face (Dirichlet(1/2)
    barycentrics) + 0.01 * |n_face - n_field|^2, with ``n_field = -grad p / |grad p|``;
    RMSprop, learning rate 1e-4, as ``im2mesh``. Needs a differentiable ``field``.
    """
    if steps == 0 or len(mesh.faces) == 0:
        return mesh
    rng = np.random.default_rng(seed)
    vertices = torch.nn.Parameter(torch.as_tensor(mesh.vertices, dtype=torch.float32).clone())
    faces = torch.as_tensor(mesh.faces, dtype=torch.int64)
    optimizer = torch.optim.RMSprop([vertices], lr=1e-4)
    for _ in range(steps):
        optimizer.zero_grad()
        corners = vertices[faces]  # (F, 3, 3)
        weights = torch.as_tensor(rng.dirichlet((0.5, 0.5, 0.5), size=len(faces)), dtype=torch.float32)
        face_points = (corners * weights[:, :, None]).sum(dim=1)
        face_normals = torch.linalg.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 1])
        face_normals = face_normals / (face_normals.norm(dim=1, keepdim=True) + 1e-10)
        probability = torch.sigmoid(field(face_points))
        target = -torch.autograd.grad(probability.sum(), face_points, create_graph=True)[0]
        target = target / (target.norm(dim=1, keepdim=True) + 1e-10)
        loss = (probability - threshold).pow(2).mean() + 0.01 * (face_normals - target).pow(2).sum(dim=1).mean()
        loss.backward()
        optimizer.step()
    return trimesh.Trimesh(vertices.detach().numpy().astype(np.float64), mesh.faces, process=False)


def simplify_mesh(mesh: trimesh.Trimesh, faces: int) -> trimesh.Trimesh:
    """Quadric decimation to about ``faces`` faces (no-op when the mesh is already smaller)."""
    if faces == 0 or len(mesh.faces) <= faces:
        return mesh
    return mesh.simplify_quadric_decimation(face_count=faces)


def extract_mesh(field: Field, config: ExtractionConfig | None = None) -> ExtractionResult:
    """Extract the ``threshold`` iso-surface of ``field`` with ``config.method``.

    Returns the mesh (world frame, outward faces), the number of field queries and the grid.
    """
    config = config or ExtractionConfig()
    grid, n_queries = (mise_logits if config.method == "mise" else dense_logits)(field, config)
    mesh = marching_cubes_grid(grid, config.threshold_logit, config.padding)
    if config.refinement_steps:
        with torch.enable_grad():
            mesh = refine_mesh(mesh, field, config.threshold, config.refinement_steps)
    extracted = len(mesh.faces)
    mesh = simplify_mesh(mesh, config.simplify_faces)
    return ExtractionResult(mesh=mesh, n_queries=n_queries, logits=grid, extracted_faces=extracted)


def dense_config(config: ExtractionConfig) -> ExtractionConfig:
    """The dense-grid extractor at the same final resolution as ``config``."""
    return dataclasses.replace(config, method="dense")
