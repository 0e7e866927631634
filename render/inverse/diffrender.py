"""Differentiable rendering of one mesh seen by posed views: silhouettes and z-depth.

Built on Mitsuba 3.9's projective integrators (the only differentiable ones left in 3.9.1):

* **Silhouettes** come from ``direct_projective`` with ``sppc = 0`` and ``sppi = 0``: the mesh is
  an area emitter of radiance 1 with a black BSDF and there is no other light, so the image is the
  fraction of each pixel (box filter) the mesh covers, and only the visibility (boundary) term has
  a derivative.  One view per ``mi.render`` call: the batch sensor does not carry that term.
  Area emitters are one-sided, so the mesh must be oriented outwards (:func:`render.inverse.refine`
  orients it); a back face seen through a hole of an open mesh renders as background.
* **Depth** is the z of the first hit of one ray per pixel centre (``scene.ray_intersect``),
  differentiable inside the silhouette; never taken from the ``aov`` integrator, whose backward
  pass is broken in 3.9.1.
* **Casting** (:meth:`DiffRenderer.cast`): the same rays without derivatives give the binary
  pixel-centre mask and depth of the data sets' ``mask/`` and ``depth/`` files (the reprojection
  score, :mod:`render.inverse.score`).

Cameras are our OpenCV ``K``/``T`` (docs/conventions.md), converted once by
:func:`render.cameras.opencv_to_mitsuba`; the rays by :func:`render.cameras.pixel_rays`.  Mitsuba
sensors' ``to_world`` is not differentiable, so a camera correction is applied by moving the
vertices (:mod:`render.inverse.poses`).  Needs a JIT autodiff variant (``llvm_ad_rgb``, ``cuda_ad_rgb``).
"""

from __future__ import annotations

from types import ModuleType
from typing import Any

import numpy as np

from core.checks import check_shape
from core.errors import InputError
from render import cameras
from render import variant as variant_lib
from render.inverse.observations import ObservedViews
from render.renderer import placeholder_mesh

#: Name of the mesh inside the scene (its parameters are ``object.vertex_positions`` / ``object.faces``).
MESH_KEY = "object"
VERTEX_KEY = f"{MESH_KEY}.vertex_positions"
FACE_KEY = f"{MESH_KEY}.faces"
#: Near clip plane of the sensors (normalized units); rays for depth start at the camera centre.
NEAR_CLIP, FAR_CLIP = 1e-3, 1e3


def ad_module(variant: str = "") -> ModuleType:
    """The ``mitsuba`` module in an autodiff JIT variant; InputError (one line) for any other.

    ``variant``: empty keeps the project's choice (:mod:`render.variant`: ``llvm_ad_rgb`` when
    libLLVM >= 16 exists); ``cuda_ad_rgb`` where CUDA exists.
    """
    if variant and "_ad_" not in variant:
        raise InputError(f"differentiable rendering needs an autodiff variant (llvm_ad_rgb or cuda_ad_rgb), not {variant}")
    mi = variant_lib.mitsuba_module(variant or None)
    if "_ad_" not in mi.variant() or mi.variant().startswith("scalar"):
        raise InputError(
            f"differentiable rendering needs Mitsuba's llvm_ad_rgb (libLLVM >= 16: install libllvm19) or "
            f"cuda_ad_rgb variant; this process uses {mi.variant()}, which has no automatic differentiation")
    return mi


class DiffRenderer:
    """One reusable Mitsuba scene holding one mesh, and a pool of sensors for posed views.

    Example::

        dr_renderer = DiffRenderer()
        dr_renderer.set_mesh(vertices, faces)             # (V, 3) float, (F, 3) int
        dr_renderer.set_views(K, T, (64, 64))            # (N, 3, 3), (N, 3, 4) OpenCV
        coverage = dr_renderer.silhouette(0, spp=4)      # mi.TensorXf (H, W), differentiable
        mask, depth = dr_renderer.cast(0)                 # numpy (H, W) bool, float32
    """

    def __init__(self, variant: str = "", threads: int = 0):
        self.mi = mi = ad_module(variant)
        import drjit as dr

        self.dr = dr
        variant_lib.set_thread_count(threads)
        # Simplified and marching-cubes meshes often have a few non-manifold vertices; Mitsuba warns
        # about each one when it builds the edges the projective integrator samples. Those edges are
        # still sampled, so the warnings only drown the progress bars.
        mi.set_log_level(mi.LogLevel.Error)
        props = mi.Properties()
        props["bsdf"] = mi.load_dict({"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.0}})
        props["emitter"] = mi.load_dict({"type": "area", "radiance": {"type": "rgb", "value": 1.0}})
        cube = placeholder_mesh()
        shape = mi.Mesh(MESH_KEY, len(cube.vertices), len(cube.faces), props=props)
        self.scene = mi.load_dict({"type": "scene", MESH_KEY: shape})
        self.params = mi.traverse(self.scene)
        self.params.keep([VERTEX_KEY, FACE_KEY])
        self.integrator = mi.load_dict({"type": "direct_projective", "sppc": 0, "sppi": 0})
        self._pool: dict[tuple[int, int], list[tuple[Any, Any]]] = {}  # (W, H) -> [(sensor, params)]
        self.set_mesh(cube.vertices, cube.faces)
        self.K = np.zeros((0, 3, 3))
        self.T = np.zeros((0, 3, 4))
        self.size = (0, 0)
        self._rays: list[tuple[Any, Any, Any]] = []

    # -- the mesh -----------------------------------------------------------------------------

    def set_mesh(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        """Put a mesh (vertices (V, 3), faces (F, 3), normalized frame) into the scene."""
        vertices = np.ascontiguousarray(vertices, np.float32)
        faces = np.ascontiguousarray(faces, np.uint32)
        check_shape("vertices", vertices, "V 3")
        check_shape("faces", faces, "F 3")
        self.params[FACE_KEY] = self.mi.UInt32(faces.ravel())
        self.params[VERTEX_KEY] = self.mi.Float(vertices.ravel())
        self.params.update()

    def set_vertices(self, positions: Any) -> None:
        """Replace the vertex positions: a ``mi.Point3f`` (may carry derivatives) or (V, 3) array."""
        if isinstance(positions, np.ndarray):
            self.params[VERTEX_KEY] = self.mi.Float(np.ascontiguousarray(positions, np.float32).ravel())
        else:
            self.params[VERTEX_KEY] = self.dr.ravel(positions)
        self.params.update()

    def vertices(self) -> np.ndarray:
        """(V, 3) float32 current vertex positions."""
        return np.asarray(self.dr.detach(self.params[VERTEX_KEY]), np.float32).reshape(-1, 3)

    # -- the views ----------------------------------------------------------------------------

    def set_views(self, K: np.ndarray, T: np.ndarray, size: tuple[int, int]) -> None:
        """Posed views ``K`` (N, 3, 3) and ``T`` (N, 3, 4) (OpenCV, normalized frame) of ``size`` (W, H).

        Mitsuba's perspective sensor has square pixels: ``fx != fy`` is an InputError.
        """
        K, T = np.asarray(K, np.float64), np.asarray(T, np.float64)
        views: dict[str, int] = {}
        check_shape("K", K, "N 3 3", views)
        check_shape("T", T, "N 3 4", views)
        width, height = int(size[0]), int(size[1])
        pool = self._pool.setdefault((width, height), [])
        while len(pool) < len(K):
            sensor = self.mi.load_dict(self._sensor_dict(width, height))
            pool.append((sensor, self.mi.traverse(sensor)))
        self._rays = []
        for k in range(len(K)):
            try:
                cam = cameras.opencv_to_mitsuba(K[k], T[k], width, height)
            except ValueError as exc:
                raise InputError(f"view {k}: {exc} (Mitsuba's perspective sensor has square pixels)") from None
            params = pool[k][1]
            params["to_world"] = type(params["to_world"])(cam.to_world.tolist())
            params["x_fov"] = cam.fov_deg
            params["principal_point_offset_x"] = cam.principal_point_offset_x
            params["principal_point_offset_y"] = cam.principal_point_offset_y
            params.update()
            self._rays.append(self._pixel_rays(K[k], T[k], width, height))
        self.K, self.T, self.size = K, T, (width, height)

    @staticmethod
    def _sensor_dict(width: int, height: int) -> dict[str, Any]:
        return {
            "type": "perspective", "fov": 45.0, "fov_axis": "x", "near_clip": NEAR_CLIP, "far_clip": FAR_CLIP,
            "film": {"type": "hdrfilm", "width": width, "height": height, "pixel_format": "rgb",
                     "rfilter": {"type": "box"}, "sample_border": True},
            "sampler": {"type": "independent", "sample_count": 1},
        }

    def _pixel_rays(self, K: np.ndarray, T: np.ndarray, width: int, height: int) -> tuple[Any, Any, Any]:
        """(ray, z of each unit direction in the camera frame) through every pixel centre, row-major."""
        mi = self.mi
        directions = cameras.pixel_rays(K, width, height).reshape(-1, 3)
        unit = directions / np.linalg.norm(directions, axis=1, keepdims=True)
        world = unit @ T[:, :3]  # R^T d
        centre = cameras.camera_center(T)
        origin = mi.Point3f(*(mi.Float(np.full(len(world), c, np.float32)) for c in centre))
        direction = mi.Vector3f(*(mi.Float(np.ascontiguousarray(world[:, i], np.float32)) for i in range(3)))
        return mi.Ray3f(origin, direction), mi.Float(np.ascontiguousarray(unit[:, 2], np.float32)), len(world)

    @property
    def num_views(self) -> int:
        return len(self._rays)

    def _check_view(self, k: int) -> None:
        if not 0 <= k < self.num_views:
            raise IndexError(f"view {k} of {self.num_views}; call set_views first")

    # -- rendering ----------------------------------------------------------------------------

    def silhouette(self, k: int, spp: int = 4, seed: int = 0) -> Any:
        """Coverage of view ``k``: ``mi.TensorXf`` (H, W) in [0, 1], differentiable w.r.t. the vertices.

        ``spp`` samples per pixel for the image and for the boundary term (Mitsuba's ``spp``
        argument sets ``sppp``; ``sppc``/``sppi`` stay 0).
        """
        self._check_view(k)
        sensor = self._pool[self.size][k][0]
        image = self.mi.render(self.scene, self.params, sensor=sensor, integrator=self.integrator,
                               spp=int(spp), seed=int(seed))
        return image[:, :, 0]

    def depth(self, k: int) -> tuple[Any, Any]:
        """z-depth of view ``k`` at the pixel centres: (``mi.Float`` (H*W,), hit ``mi.Bool``), row-major.

        Differentiable w.r.t. the vertex positions where a ray hits (0 elsewhere).
        """
        self._check_view(k)
        ray, dz, _ = self._rays[k]
        si = self.scene.ray_intersect(ray, self.mi.RayFlags.All, True)
        hit = si.is_valid()
        z = self.dr.select(hit, si.t * dz, 0.0)
        return z, hit

    def cast(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Binary pixel-centre mask (H, W) bool and z-depth (H, W) float32 of view ``k``, no derivatives."""
        with self.dr.suspend_grad():
            z, hit = self.depth(k)
            self.dr.eval(z, hit)  # two live scenes otherwise redefine each other's kernels
        width, height = self.size
        mask = np.asarray(hit, bool).reshape(height, width)
        depth = np.where(mask, np.asarray(z, np.float32).reshape(height, width), np.float32(0.0))
        return mask, depth.astype(np.float32)

    def observe(self, vertices: np.ndarray, faces: np.ndarray, K: np.ndarray, T: np.ndarray, size: tuple[int, int]):
        """What a data set would store of a mesh (V, 3), (F, 3) in the views K (N, 3, 3), T (N, 3, 4)
        at ``size`` (W, H): :class:`render.inverse.observations.ObservedViews` with pixel-centre masks and
        z-depth (views named ``000``, ``001``, ...). Leaves that mesh and those views set."""
        self.set_mesh(vertices, faces)
        self.set_views(K, T, size)
        masks, depths = zip(*(self.cast(k) for k in range(len(K))))
        return ObservedViews(np.asarray(K), np.asarray(T), np.stack(masks).astype(np.float32), np.stack(depths),
                             tuple(f"{k:03d}" for k in range(len(K))))
