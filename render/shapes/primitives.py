"""Solid primitives and a coloured assembly whose boolean union is a watertight, manifold mesh.

Every primitive returns a :class:`manifold3d.Manifold` (a closed, oriented solid) in object
units, with up = +y and the front of an object facing +z (ShapeNet's frame).  Category
generators place primitives, hand them with a colour to an :class:`Assembly`, and
:meth:`Assembly.to_trimesh` unites them with manifold3d's exact boolean union; each face of the
result keeps the colour of the part it came from (``mesh.visual.face_colors``).

Points are ``(3,)`` sequences ``(x, y, z)``; polygons are ``(N, 2)`` arrays, counter-clockwise.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

import manifold3d
import numpy as np
import trimesh

Manifold = manifold3d.Manifold
CrossSection = manifold3d.CrossSection

Vec3 = Sequence[float]

#: Colour families (linear-ish sRGB in [0, 1]) that generators draw part colours from.
COLOUR_FAMILIES: dict[str, tuple[tuple[float, float, float], ...]] = {
    "wood": ((0.55, 0.37, 0.22), (0.71, 0.53, 0.33), (0.40, 0.26, 0.16), (0.80, 0.67, 0.48)),
    "metal": ((0.62, 0.63, 0.66), (0.35, 0.36, 0.38), (0.80, 0.80, 0.78), (0.55, 0.50, 0.42)),
    "dark": ((0.08, 0.08, 0.09), (0.15, 0.15, 0.17), (0.20, 0.18, 0.16)),
    "fabric": ((0.60, 0.22, 0.20), (0.25, 0.35, 0.55), (0.35, 0.50, 0.35), (0.55, 0.55, 0.52),
               (0.70, 0.60, 0.45), (0.30, 0.30, 0.33), (0.62, 0.45, 0.55)),
    "paint": ((0.75, 0.10, 0.10), (0.10, 0.25, 0.60), (0.90, 0.90, 0.88), (0.12, 0.12, 0.14),
              (0.55, 0.58, 0.60), (0.85, 0.65, 0.10), (0.20, 0.45, 0.30), (0.45, 0.10, 0.15)),
    "plastic": ((0.92, 0.92, 0.90), (0.10, 0.10, 0.11), (0.80, 0.20, 0.18), (0.25, 0.45, 0.75),
                (0.55, 0.55, 0.57)),
    "glass": ((0.10, 0.14, 0.20), (0.18, 0.25, 0.32)),
    "light": ((0.98, 0.95, 0.80), (0.95, 0.90, 0.70)),
    "shade": ((0.95, 0.92, 0.85), (0.85, 0.75, 0.55), (0.30, 0.40, 0.35), (0.80, 0.30, 0.20),
              (0.15, 0.15, 0.15)),
    "red": ((0.85, 0.08, 0.06),),
}


def pick_colour(rng: np.random.Generator, family: str, jitter: float = 0.04) -> tuple[int, int, int, int]:
    """A colour of ``family`` with a small random jitter, as RGBA uint8."""
    if family not in COLOUR_FAMILIES:
        raise ValueError(f"unknown colour family {family!r}; expected one of {sorted(COLOUR_FAMILIES)}")
    options = COLOUR_FAMILIES[family]
    base = np.asarray(options[int(rng.integers(len(options)))])
    rgb = np.clip(base + rng.uniform(-jitter, jitter, 3), 0.0, 1.0)
    r, g, b = (int(round(255 * c)) for c in rgb)
    return (r, g, b, 255)


# ------------------------------------------------------------------------------------------------
# Placement helpers
# ------------------------------------------------------------------------------------------------


def rotation_z_to(direction: Vec3) -> np.ndarray:
    """The (3, 3) rotation that maps +z onto the unit vector along ``direction``."""
    d = np.asarray(direction, dtype=np.float64)
    n = np.linalg.norm(d)
    if n <= 0:
        raise ValueError("direction must be non-zero")
    d = d / n
    z = np.array([0.0, 0.0, 1.0])
    v = np.cross(z, d)
    c = float(np.dot(z, d))
    if np.linalg.norm(v) < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    vx = np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])
    return np.eye(3) + vx + vx @ vx * (1.0 / (1.0 + c))


def affine(solid: Manifold, rotation: np.ndarray | None = None, translation: Vec3 = (0, 0, 0)) -> Manifold:
    """Apply ``x -> rotation @ x + translation`` to ``solid`` (rotation (3, 3), translation (3,))."""
    m = np.zeros((3, 4))
    m[:, :3] = np.eye(3) if rotation is None else np.asarray(rotation, dtype=np.float64)
    m[:, 3] = np.asarray(translation, dtype=np.float64)
    return solid.transform(m)


def _segment(p0: Vec3, p1: Vec3) -> tuple[np.ndarray, np.ndarray, float]:
    a = np.asarray(p0, dtype=np.float64)
    b = np.asarray(p1, dtype=np.float64)
    length = float(np.linalg.norm(b - a))
    if length <= 0:
        raise ValueError(f"segment end points coincide: {a.tolist()}")
    return a, b, length


# ------------------------------------------------------------------------------------------------
# Primitives
# ------------------------------------------------------------------------------------------------


def box(size: Vec3, centre: Vec3 = (0, 0, 0)) -> Manifold:
    """Axis-aligned box of edge lengths ``size`` (3,) centred at ``centre``."""
    if min(size) <= 0:
        raise ValueError(f"box size must be positive, got {tuple(size)}")
    return Manifold.cube(tuple(float(s) for s in size), True).translate(tuple(float(c) for c in centre))


def bevelled_box(size: Vec3, radius: float, centre: Vec3 = (0, 0, 0), segments: int = 8) -> Manifold:
    """Box of edge lengths ``size`` whose edges are rounded with ``radius`` (hull of 8 spheres)."""
    sx, sy, sz = (float(s) for s in size)
    r = min(float(radius), 0.499 * min(sx, sy, sz))
    if r <= 1e-6:
        return box(size, centre)
    ball = Manifold.sphere(r, segments)
    hx, hy, hz = sx / 2 - r, sy / 2 - r, sz / 2 - r
    corners = [ball.translate((x, y, z)) for x in (-hx, hx) for y in (-hy, hy) for z in (-hz, hz)]
    return Manifold.batch_hull(corners).translate(tuple(float(c) for c in centre))


def cone(p0: Vec3, p1: Vec3, r0: float, r1: float, segments: int = 24) -> Manifold:
    """Truncated cone from ``p0`` (radius ``r0``) to ``p1`` (radius ``r1``; 0 gives a point)."""
    a, b, length = _segment(p0, p1)
    solid = Manifold.cylinder(length, float(r0), float(r1), segments, False)
    return affine(solid, rotation_z_to(b - a), a)


def cylinder(p0: Vec3, p1: Vec3, radius: float, segments: int = 24) -> Manifold:
    """Cylinder of ``radius`` whose axis runs from ``p0`` to ``p1``."""
    return cone(p0, p1, radius, radius, segments)


def sphere(centre: Vec3, radius: float, segments: int = 24) -> Manifold:
    """Sphere of ``radius`` at ``centre``."""
    return Manifold.sphere(float(radius), segments).translate(tuple(float(c) for c in centre))


def ellipsoid(centre: Vec3, radii: Vec3, segments: int = 24) -> Manifold:
    """Axis-aligned ellipsoid with semi-axes ``radii`` (3,) at ``centre``."""
    return Manifold.sphere(1.0, segments).scale(tuple(float(r) for r in radii)).translate(
        tuple(float(c) for c in centre))


def capsule(p0: Vec3, p1: Vec3, radius: float, segments: int = 16) -> Manifold:
    """Cylinder with hemispherical caps (hull of two spheres) from ``p0`` to ``p1``."""
    a, b, _ = _segment(p0, p1)
    return Manifold.batch_hull([sphere(a, radius, segments), sphere(b, radius, segments)])


def torus(major: float, minor: float, centre: Vec3 = (0, 0, 0), axis: Vec3 = (0, 1, 0),
          segments: int = 32, ring_segments: int = 12) -> Manifold:
    """Torus of ring radius ``major`` and tube radius ``minor`` around ``axis`` through ``centre``."""
    if not 0 < minor < major:
        raise ValueError(f"torus needs 0 < minor < major, got minor={minor}, major={major}")
    t = np.linspace(0, 2 * np.pi, ring_segments, endpoint=False)
    circle = np.stack([major + minor * np.cos(t), minor * np.sin(t)], axis=1)
    solid = Manifold.revolve(CrossSection([circle]), segments)  # axis +z
    return affine(solid, rotation_z_to(axis), centre)


def lathe(profile: np.ndarray, base: Vec3 = (0, 0, 0), axis: Vec3 = (0, 1, 0), segments: int = 32) -> Manifold:
    """Solid of revolution of a closed ``profile`` (N, 2) of (radius >= 0, height) around ``axis``."""
    profile = np.asarray(profile, dtype=np.float64)
    if profile.ndim != 2 or profile.shape[1] != 2 or len(profile) < 3:
        raise ValueError(f"profile must be (N>=3, 2), got {profile.shape}")
    solid = Manifold.revolve(CrossSection([profile]), segments)  # profile y -> +z
    return affine(solid, rotation_z_to(axis), base)


_PLANES = {"xy": (0, 1, 2), "yz": (1, 2, 0), "zy": (2, 1, 0), "xz": (0, 2, 1)}


def extrusion(polygon: np.ndarray, depth: float, plane: str = "zy", offset: float = 0.0) -> Manifold:
    """Prism of a ``polygon`` (N, 2) drawn in ``plane``, extruded symmetrically by ``depth``.

    ``plane`` names the world axes of the polygon's two coordinates: ``"zy"`` draws a side
    profile (z forward, y up) extruded along x; ``"xz"`` a plan view extruded along y;
    ``"xy"`` a front view extruded along z.  ``offset`` shifts the prism along the extrusion axis.
    """
    if plane not in _PLANES:
        raise ValueError(f"plane must be one of {sorted(_PLANES)}, got {plane!r}")
    polygon = np.asarray(polygon, dtype=np.float64)
    if polygon.ndim != 2 or polygon.shape[1] != 2 or len(polygon) < 3:
        raise ValueError(f"polygon must be (N>=3, 2), got {polygon.shape}")
    section = CrossSection([polygon])
    if section.area() <= 0:  # clockwise input: flip it
        section = CrossSection([polygon[::-1]])
    solid = Manifold.extrude(section, float(depth)).translate((0.0, 0.0, -depth / 2 + offset))
    u, v, w = _PLANES[plane]
    rotation = np.zeros((3, 3))
    rotation[u, 0] = rotation[v, 1] = rotation[w, 2] = 1.0
    if np.linalg.det(rotation) < 0:  # keep the solid's orientation: mirror the extrusion axis
        rotation[w, 2] = -1.0
    return affine(solid, rotation)


def sweep(path: np.ndarray, radius: float, segments: int = 12) -> Manifold:
    """Tube of ``radius`` along a polyline ``path`` (N, 3), with rounded joints and ends."""
    path = np.asarray(path, dtype=np.float64)
    if path.ndim != 2 or path.shape[1] != 3 or len(path) < 2:
        raise ValueError(f"path must be (N>=2, 3), got {path.shape}")
    pieces = [capsule(a, b, radius, segments) for a, b in zip(path[:-1], path[1:])
              if np.linalg.norm(b - a) > 1e-9]
    return Manifold.batch_boolean(pieces, manifold3d.OpType.Add)


def arc(centre: Vec3, radius: float, start_deg: float, end_deg: float, plane: str = "zy", n: int = 12) -> np.ndarray:
    """Points (n, 3) on a circular arc in ``plane`` (see :func:`extrusion`) around ``centre``."""
    if plane not in _PLANES:
        raise ValueError(f"plane must be one of {sorted(_PLANES)}, got {plane!r}")
    t = np.radians(np.linspace(start_deg, end_deg, n))
    u, v, _ = _PLANES[plane]
    pts = np.tile(np.asarray(centre, dtype=np.float64), (n, 1))
    pts[:, u] += radius * np.cos(t)
    pts[:, v] += radius * np.sin(t)
    return pts


def hull(*solids: Manifold) -> Manifold:
    """Convex hull of ``solids`` (lofts between cross-sections, tapered bodies)."""
    return Manifold.batch_hull(list(solids))


def mirror_x(solid: Manifold) -> Manifold:
    """``solid`` mirrored through the plane x = 0."""
    return solid.mirror((1.0, 0.0, 0.0))


# ------------------------------------------------------------------------------------------------
# Assembly
# ------------------------------------------------------------------------------------------------


@dataclass
class Assembly:
    """Coloured parts of one object; :meth:`to_trimesh` unites them into one watertight mesh."""

    parts: list[tuple[Manifold, tuple[int, int, int, int]]] = field(default_factory=list)

    def add(self, solid: Manifold, colour: tuple[int, int, int, int]) -> None:
        """Add a part (a closed solid) with an RGBA uint8 colour."""
        if solid.is_empty():
            raise ValueError("cannot add an empty solid")
        self.parts.append((solid, colour))

    def add_mirrored(self, solid: Manifold, colour: tuple[int, int, int, int]) -> None:
        """Add ``solid`` and its mirror image through x = 0 (left/right pairs)."""
        self.add(solid, colour)
        self.add(mirror_x(solid), colour)

    def to_trimesh(self) -> trimesh.Trimesh:
        """Boolean union of all parts as a watertight mesh with per-face colours."""
        if not self.parts:
            raise ValueError("assembly has no parts")
        originals = [part.as_original() for part, _ in self.parts]
        colour_of = {solid.original_id(): colour for solid, (_, colour) in zip(originals, self.parts)}
        union = Manifold.batch_boolean(originals, manifold3d.OpType.Add)
        scale = max(np.ptp(np.asarray(union.bounding_box()).reshape(2, 3), axis=0).max(), 1e-12)
        mesh = union.simplify(1e-6 * scale).to_mesh()  # drops the zero-area slivers of coplanar cuts
        vertices = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
        faces = np.asarray(mesh.tri_verts, dtype=np.int64)
        colours = np.zeros((len(faces), 4), dtype=np.uint8)
        run_index = np.asarray(mesh.run_index, dtype=np.int64)
        for k, original in enumerate(np.asarray(mesh.run_original_id)):
            colours[run_index[k] // 3: run_index[k + 1] // 3] = colour_of.get(int(original), (128, 128, 128, 255))
        result = trimesh.Trimesh(vertices, faces, face_colors=colours, process=False)
        return _without_slivers(result)


def _without_slivers(mesh: trimesh.Trimesh) -> trimesh.Trimesh:
    """``mesh`` without the zero-area triangles that exactly coplanar cuts can leave, if it stays closed."""
    keep = mesh.area_faces > 0
    if keep.all():
        return mesh
    cleaned = mesh.copy()
    cleaned.update_faces(keep)
    cleaned.merge_vertices()
    cleaned.remove_unreferenced_vertices()
    return cleaned if cleaned.is_watertight and cleaned.is_winding_consistent else mesh
