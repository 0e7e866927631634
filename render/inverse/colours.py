"""Coloured meshes: vertex colours projected from posed images, and mesh files that keep them.

:func:`project_vertex_colours` is the classic visibility-aware texture projection of multi-view
reconstruction (as in "view-dependent texture mapping", Debevec, Taylor & Malik, SIGGRAPH 1996,
reduced to one colour per vertex):

1. every vertex is projected into every view (:func:`render.cameras.project`);
2. **visibility**: the mesh itself is cast at the view's pixel centres
   (:meth:`render.inverse.diffrender.DiffRenderer.cast`); of the four pixels around the projected
   vertex, those whose cast depth agrees with the vertex's z within a tolerance show the vertex's
   own surface, those that do not show an occluder (or nothing).  The tolerance is
   :data:`DEPTH_TOLERANCE` plus the depth change across one pixel on a surface seen at that
   slant (``footprint × tan θ``, at most :data:`MAX_SLOPE_TOLERANCE`);
3. the colour of a view is the **bilinear** interpolation of ``views.rgb`` (linear RGB) over the
   pixels that show the vertex, each weighted also by the view's object mask (so a prediction
   that overhangs the real silhouette does not take the background's colour) and by
   :data:`EDGE_WEIGHT` where the pixel lies on an edge of the cast depth (a neighbour shows
   nothing, or a depth jump: an image's pixel there blends the surface with what is beside it);
4. views are blended in linear RGB with weight ``cos θ`` × that support (θ between the vertex
   normal and the direction to the camera: frontal views count most, grazing ones and those
   that see the vertex only on an edge little), then encoded to sRGB;
5. vertices no view sees take the colour of the nearest vertex that a view sees off an edge (the
   inside of a cavity, the underside), and so do vertices seen on edges only (beside an occluder,
   on a rim) that have such a vertex within :data:`EDGE_REACH` or 1.5 mean edges of the mesh;
   farther ones (a part too thin to have pixels off its edges) keep their blend; mid-grey when no
   vertex is seen.

:func:`write_mesh` writes a mesh with or without vertex colours, atomically: PLY and GLB (glTF
``COLOR_0``) and OBJ (the common ``v x y z r g b`` extension) keep the colours; OFF and STL have no
colour as trimesh writes them and are written without.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from core.atomic import atomic_path
from core.checks import check_shape
from core.errors import InputError
from render import cameras
from render.inverse.preparation import mean_edge
from render.renderer import linear_to_srgb8

if TYPE_CHECKING:
    from render.inverse.diffrender import DiffRenderer
    from render.inverse.observations import ObservedViews

#: Depth agreement (normalized units, the object is 1 across) for a pixel to show a vertex's surface.
DEPTH_TOLERANCE = 0.02
#: Cap of the slant-dependent part of the tolerance (normalized units).
MAX_SLOPE_TOLERANCE = 0.05
#: Weight of a pixel on an edge of the cast depth (its colour blends the surface with what is behind).
EDGE_WEIGHT = 0.05
#: How far (normalized units, about 1.5 pixels at 64² and the usual distances) a vertex seen on edges
#: only takes the colour of the nearest vertex seen off an edge instead of its blend.
EDGE_REACH = 0.05
#: Colour of every vertex when no view sees any (sRGB).
UNSEEN_GREY = 0.5
#: Mesh formats :func:`write_mesh` writes, and whether each keeps vertex colours.
MESH_FORMATS = {".ply": True, ".glb": True, ".obj": True, ".off": False, ".stl": False}


def project_vertex_colours(vertices: np.ndarray, faces: np.ndarray, views: "ObservedViews",
                           renderer: "DiffRenderer | None" = None) -> tuple[np.ndarray, np.ndarray]:
    """Colours of a mesh's vertices from the images of ``views`` (see the module docstring).

    ``vertices`` (V, 3), ``faces`` (F, 3) in the views' normalized frame; ``views.rgb`` (N, H, W, 3)
    linear. Returns ``(colors (V, 3) float32 sRGB in [0, 1] (8-bit steps), seen (V,) bool)``: ``seen``
    marks the vertices some view saw. ``renderer`` (a DiffRenderer to reuse) is left holding this
    mesh and these views.
    """
    import trimesh

    vertices = check_shape("vertices", np.asarray(vertices, np.float64), "V 3")
    faces = check_shape("faces", np.asarray(faces, np.int64), "F 3")
    if views.rgb is None:
        raise InputError("colouring a mesh needs the views' images (views.rgb), and these views have none")
    if renderer is None:
        from render.inverse.diffrender import DiffRenderer

        renderer = DiffRenderer()
    renderer.set_mesh(vertices, faces)
    renderer.set_views(views.K, views.T, views.size)
    normals = trimesh.Trimesh(vertices, faces, process=False).vertex_normals
    total = np.zeros((len(vertices), 3))
    weight = np.zeros(len(vertices))
    clear = np.zeros(len(vertices), bool)
    for k in range(len(views)):
        colour, w, off_edge = _view_colours(vertices, normals, views, k, renderer.cast(k)[1])
        total += w[:, None] * colour
        weight += w
        clear |= off_edge
    seen = weight > 0
    linear = np.where(seen[:, None], total / np.maximum(weight, 1e-12)[:, None], 0.0)
    colors = linear_to_srgb8(linear).astype(np.float32) / 255.0
    reach = max(EDGE_REACH, 1.5 * mean_edge(vertices, faces))
    return _fill_from_clear_vertices(vertices, colors, seen, clear, reach), seen


def _view_colours(vertices: np.ndarray, normals: np.ndarray, views: "ObservedViews", k: int,
                  depth: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(linear colour (V, 3), weight (V,), seen off an edge (V,) bool) of every vertex in view ``k``
    whose cast z-depth is ``depth`` (H, W); weight 0 where the view does not see the vertex."""
    width, height = views.size
    K, T = views.K[k], views.T[k]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv, z = cameras.project(vertices, K, T)
    uv = np.where((z > 0)[:, None] & np.isfinite(uv), uv, -2.0)  # behind the camera: off the image
    to_camera = cameras.camera_center(T)[None] - vertices
    cosine = np.abs(np.einsum("ij,ij->i", normals, to_camera)) / np.maximum(np.linalg.norm(to_camera, axis=1), 1e-12)
    footprint = z / K[0, 0]  # one pixel's size at the vertex's depth
    slant = np.sqrt(np.clip(1.0 - cosine ** 2, 0.0, 1.0)) / np.maximum(cosine, 1e-3)
    tolerance = DEPTH_TOLERANCE + np.minimum(footprint * slant, MAX_SLOPE_TOLERANCE)
    edges = _depth_edges(depth)
    pixel_weight = views.masks[k] * np.where(edges, EDGE_WEIGHT, 1.0)
    x, y = uv[:, 0] - 0.5, uv[:, 1] - 0.5  # pixel-centre coordinates: centre (i, j) at (i + 0.5, j + 0.5)
    x0, y0 = np.floor(x).astype(np.int64), np.floor(y).astype(np.int64)
    colour = np.zeros((len(vertices), 3))
    weight = np.zeros(len(vertices))
    off_edge = np.zeros(len(vertices), bool)
    for dx in (0, 1):
        for dy in (0, 1):
            i, j = x0 + dx, y0 + dy
            bilinear = (1.0 - np.abs(x - i)) * (1.0 - np.abs(y - j))
            inside = (i >= 0) & (i < width) & (j >= 0) & (j < height) & (z > 0)
            i, j = np.clip(i, 0, width - 1), np.clip(j, 0, height - 1)
            shows = inside & (depth[j, i] > 0) & (np.abs(depth[j, i] - z) <= tolerance)
            w = np.where(shows, bilinear * pixel_weight[j, i], 0.0)
            colour += w[:, None] * views.rgb[k][j, i]
            weight += w
            off_edge |= (w > 0) & ~edges[j, i]
    covered = weight > 1e-6
    colour = np.where(covered[:, None], colour / np.maximum(weight, 1e-12)[:, None], 0.0)
    return colour, np.where(covered, cosine * weight, 0.0), off_edge & covered


def _depth_edges(depth: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels of a z-depth map (0 = nothing) on an edge: one of the 8 neighbours shows
    nothing (or lies off the image), or a pair of opposite neighbours leaves the plane through the
    pixel by more than :data:`MAX_SLOPE_TOLERANCE` (a depth jump; a slanted plane has none)."""
    height, width = depth.shape
    padded = np.pad(depth, 1)

    def neighbour(dy: int, dx: int) -> np.ndarray:
        return padded[1 + dy: 1 + dy + height, 1 + dx: 1 + dx + width]

    edge = depth <= 0
    for dy, dx in ((0, 1), (1, 0), (1, 1), (1, -1)):
        a, b = neighbour(dy, dx), neighbour(-dy, -dx)
        edge |= (a <= 0) | (b <= 0) | (np.abs(a + b - 2.0 * depth) > MAX_SLOPE_TOLERANCE)
    return edge


def _fill_from_clear_vertices(vertices: np.ndarray, colors: np.ndarray, seen: np.ndarray,
                              clear: np.ndarray, reach: float) -> np.ndarray:
    """``colors`` with step 5 of the module docstring applied: unseen vertices, and those seen on
    edges only within ``reach`` of a ``clear`` one (seen off an edge), take the colour of the
    nearest clear vertex (of the nearest seen one when none is clear; grey when none is seen)."""
    if not seen.any():
        return np.full_like(colors, UNSEEN_GREY)
    donors = clear if clear.any() else seen
    if donors.all():
        return colors
    from scipy.spatial import cKDTree

    distance, nearest = cKDTree(vertices[donors]).query(vertices[~donors])
    takes = ~seen[~donors] | (distance <= reach)
    filled = colors.copy()
    filled[np.flatnonzero(~donors)[takes]] = colors[donors][nearest[takes]]
    return filled


def write_mesh(path: str | Path, vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None = None) -> None:
    """Write a mesh (V, 3), (F, 3) with optional vertex ``colors`` (V, 3) sRGB in [0, 1], atomically.

    The format is the suffix of ``path``: .ply, .glb, .obj keep the colours; .off, .stl are written
    without (:data:`MESH_FORMATS`); any other suffix is an InputError.
    """
    import trimesh

    path = Path(path)
    if path.suffix.lower() not in MESH_FORMATS:
        raise InputError(f"a mesh file must end in {', '.join(MESH_FORMATS)}, not {path.suffix or 'nothing'!r}", path)
    sizes: dict[str, int] = {}
    vertices = check_shape("vertices", np.asarray(vertices, np.float64), "V 3", sizes)
    faces = check_shape("faces", np.asarray(faces, np.int64), "F 3")
    visual = {}
    if colors is not None:
        colors = check_shape("colors", np.asarray(colors, np.float64), "V 3", sizes)
        rgba = np.concatenate([np.round(255.0 * np.clip(colors, 0.0, 1.0)), np.full((len(colors), 1), 255.0)], axis=1)
        visual["vertex_colors"] = rgba.astype(np.uint8)
    mesh = trimesh.Trimesh(vertices, faces, process=False, **visual)
    with atomic_path(path) as tmp:
        mesh.export(tmp)
