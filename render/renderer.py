"""The renderer: per view RGB, mask, z-depth and world-frame normals, as numpy arrays.

Two Mitsuba passes per view share one scene:

* colour: ``spp`` random samples, a box pixel filter (``pixel_filter``), the template's integrator
  with emitters hidden, RGBA; composited over the background colour (or kept transparent);
* AOVs: one un-jittered sample at every pixel centre with a box filter (depth, geometric normal),
  so depth/mask/normals are exact at the pixel centre.  Mitsuba's ray starts on the near-clip
  plane, so its ``depth`` AOV is the distance ``t`` from there along the ray; the z-depth is
  ``z = t * d_z + near_clip`` with ``d_z`` the z of the unit ray direction in camera space.

The object's buffers are swapped through ``mi.traverse()`` between objects; the scene, sensors and
integrators are built once per :class:`Renderer`, so memory stays bounded.
"""

from __future__ import annotations

import logging
import zlib
from dataclasses import dataclass, field
from typing import Any, Callable, Literal

import numpy as np

from core.configs import require, to_dict
from core.errors import InputError
from render import cameras
from render import scene as scene_lib
from render import variant
from render.meshes import PreparedMesh, prepare_mesh, srgb_to_linear
from render.viewpoints import ViewpointConfig, Viewpoints, sample_viewpoints

log = logging.getLogger(__name__)

#: Near and far clip planes of every sensor (normalized units).
NEAR_CLIP, FAR_CLIP = 1e-2, 1e3
#: Largest image width or height: more is a typo, which would otherwise fail on every object.
MAX_SIDE = 16_384
#: Bytes of one object's render arrays per pixel of a view: RGB(A) uint8, mask, float32 z-depth and normal.
BYTES_PER_PIXEL = 4 + 1 + 4 + 12
#: Most memory the render arrays of one object may take (views x width x height x BYTES_PER_PIXEL).
MAX_OBJECT_BYTES = 4 * 2**30
#: Mitsuba traces a view's width x height x spp samples as one wavefront, which must hold fewer than 2^32.
MAX_WAVEFRONT = 2**32


@dataclass
class RenderSettings:
    """What the images of an object look like: everything that decides a rendered pixel except
    the seed (a data set nests these as ``render``; ``3d43d render`` takes a :class:`RenderConfig`)."""

    width: int = 64
    """Image width in pixels."""
    height: int = 64
    """Image height in pixels."""
    spp: int = 16
    """Samples per pixel of the colour pass (depth, mask and normals use one sample at the pixel centre)."""
    pixel_filter: Literal["box", "gaussian"] = "box"
    """Reconstruction filter of the colour pass: "box" (each sample counts in the pixel it falls
    in: renders repeat bit for bit) or "gaussian" (Mitsuba's default, softer edges; a sample
    counts in its neighbours too, and since several threads add into a pixel in a varying order,
    repeated renders differ in the last bits and, now and then, by one level of a PNG)."""
    fov_deg: float = 49.13
    """Horizontal field of view in degrees (49.13 = Blender's 35 mm default, as 3D-R2N2)."""
    scene: str = "studio"
    """Lighting template: a name in scenes/ (studio, uniform) or a path to a JSON template."""
    background: tuple[float, float, float] = (1.0, 1.0, 1.0)
    """Solid background colour, sRGB in [0, 1] (ignored when transparent)."""
    transparent: bool = False
    """Write RGBA images with a transparent background instead of a solid colour."""
    default_color: tuple[float, float, float] = (0.7, 0.7, 0.7)
    """Diffuse colour (sRGB in [0, 1]) of meshes without colours or materials."""
    strict_materials: bool = False
    """A missing .mtl or texture file fails the object (default: a warning, listed in
    warnings.json, and the material's Kd or the default colour)."""
    face_budget: int = 2_000_000
    """Meshes with more faces are rendered as they are, with a warning in warnings.json (0: no budget)."""
    views: ViewpointConfig = field(default_factory=ViewpointConfig)
    """Viewpoint sampler."""

    def __post_init__(self) -> None:
        """InputError for settings no render can use (sizes, spp, fov, colours); ``views`` checks its own."""
        require(self.width >= 1 and self.height >= 1, f"width and height must be >= 1, got {self.width}x{self.height}")
        require(self.spp >= 1, f"spp must be >= 1, got {self.spp}")
        require(max(self.width, self.height) <= MAX_SIDE,
                f"width and height must be <= {MAX_SIDE}, got {self.width}x{self.height}: wider than any camera's "
                "image (a typo such as 100000 would otherwise fail on every object)")
        pixels = self.width * self.height
        require(pixels * self.spp < MAX_WAVEFRONT,
                f"spp {self.spp} at {self.width}x{self.height} is {pixels * self.spp:,d} samples per view; Mitsuba "
                f"traces a view's samples in one pass of fewer than 2^32 ({MAX_WAVEFRONT:,d}): use fewer samples per pixel")
        if self.views.kind != "poses":  # a poses file's views are counted where it is read
            need = self.views.count * pixels * BYTES_PER_PIXEL
            require(need <= MAX_OBJECT_BYTES,
                    f"{self.views.count} views of {self.width}x{self.height} would hold {need / 2**30:.1f} GiB of images, "
                    f"masks, depth and normals per object in memory (at most {MAX_OBJECT_BYTES // 2**30} GiB): "
                    "render fewer views or smaller images")
        require(0.0 < self.fov_deg < 180.0, f"fov_deg must be in (0, 180), got {self.fov_deg}")
        for name in ("background", "default_color"):
            value = getattr(self, name)
            require(len(value) == 3 and all(0.0 <= c <= 1.0 for c in value),
                    f"{name} must be three numbers in [0, 1], got {list(value)}")


@dataclass
class RenderConfig(RenderSettings):
    """How objects are rendered: :class:`RenderSettings`, the base seed, and where it runs."""

    seed: int = 0
    """Base seed: viewpoints and render noise of each object derive from it (same seed, same images)."""
    variant: str = ""
    """Mitsuba variant; empty chooses llvm_ad_rgb when libLLVM >= 16 is found, else scalar_rgb."""
    threads: int = 0
    """Dr.Jit worker threads per process; 0 uses all cores (renders do not depend on it)."""
    formats: tuple[str, ...] = ("nerf-synthetic",)
    """Files for other tools written beside each object folder's own (docs/render.md, "Formats for
    other tools"): nerf-synthetic, nerfstudio, nerfstudio-mask, nerfstudio-ply, colmap, exr; an
    empty list writes none."""

    def __post_init__(self) -> None:
        """RenderSettings' checks, and InputError for an unknown format name (the known ones listed)."""
        super().__post_init__()
        from render.formats import format_problem

        problem = format_problem(self.formats)
        require(problem is None, problem or "")


@dataclass(frozen=True)
class RenderResult:
    """The N rendered views of one object (normalized object frame, OpenCV cameras)."""

    rgb: np.ndarray
    """(N, H, W, 3) uint8 sRGB over the background, or (N, H, W, 4) RGBA when transparent."""
    mask: np.ndarray
    """(N, H, W) bool: the object covers the pixel centre."""
    depth: np.ndarray
    """(N, H, W) float32 z-depth along the optical axis; 0 on background."""
    normal: np.ndarray
    """(N, H, W, 3) float32 unit world-frame normals facing the camera; 0 on background."""
    K: np.ndarray
    """(N, 3, 3) pixel intrinsics."""
    viewpoints: Viewpoints
    """Poses (``viewpoints.T`` (N, 3, 4) world-to-camera) and their spherical coordinates."""
    loc: np.ndarray
    """(3,) OccNet normalization centre of the original mesh."""
    scale: float
    """OccNet normalization scale of the original mesh."""
    seed: int
    """Seed of this object's viewpoints and render noise."""
    sampler: dict[str, Any]
    """The viewpoint sampler config (plain dict), or ``{"kind": "explicit"}`` for given views."""
    source: str
    """Where the mesh came from."""
    warnings: tuple[str, ...] = ()
    """Material or texture files that were missing and replaced by a fallback colour."""
    rgba: np.ndarray | None = None
    """(N, H, W, 4) uint8 straight-alpha sRGB over a transparent background, kept beside an opaque
    ``rgb`` when the config's formats write RGBA images; None otherwise (``rgb`` is then RGBA
    itself when transparent)."""

    @property
    def T(self) -> np.ndarray:
        """(N, 3, 4) world-to-camera extrinsics."""
        return self.viewpoints.T

    @property
    def image_size(self) -> tuple[int, int]:
        """(W, H)."""
        return int(self.depth.shape[2]), int(self.depth.shape[1])


def object_seed(base_seed: int, category: str, model_id: str) -> int:
    """The seed of object ``category/model_id`` in a run with ``base_seed`` (independent of order and workers)."""
    key = zlib.crc32(f"{category}/{model_id}".encode())
    return int(np.random.SeedSequence([base_seed & 0xFFFFFFFF, key]).generate_state(1)[0] >> 1)


def view_seed(seed: int, view: int) -> int:
    """A 32-bit render seed for view ``view`` of an object with seed ``seed``."""
    return int(np.random.SeedSequence([seed & 0xFFFFFFFF, view]).generate_state(1)[0])


def linear_to_srgb8(linear: np.ndarray) -> np.ndarray:
    """Linear values (any shape) to 8-bit sRGB."""
    c = np.clip(np.asarray(linear, np.float32), 0.0, 1.0)
    srgb = np.where(c <= 0.0031308, c * np.float32(12.92), np.float32(1.055) * np.power(c, np.float32(1 / 2.4)) - np.float32(0.055))
    return (srgb * np.float32(255.0) + np.float32(0.5)).astype(np.uint8)


def straight_rgba8(rgba: np.ndarray) -> np.ndarray:
    """Linear premultiplied RGBA (H, W, 4) to 8-bit straight-alpha sRGB RGBA (alpha is coverage, linear)."""
    alpha = rgba[..., 3:4]
    straight = rgba[..., :3] / np.maximum(alpha, 1e-6)
    alpha8 = np.round(np.clip(alpha, 0.0, 1.0) * 255.0).astype(np.uint8)
    return np.concatenate([linear_to_srgb8(straight), alpha8], axis=-1)


def depth_from_ray_distance(t: np.ndarray, dz: np.ndarray, near_clip: float) -> np.ndarray:
    """z-depth (H, W) float32 from Mitsuba's depth AOV ``t`` (H, W); 0 where ``t`` is 0 (background).

    Mitsuba's rays start on the near-clip plane, so ``t`` is the distance from there along the ray:
    ``z = (t + near_clip / dz) * dz = t * dz + near_clip``, with ``dz`` (H, W) the z component of
    each pixel's unit ray direction in the camera frame.
    """
    return np.where(t > 0, t * dz + np.float32(near_clip), np.float32(0.0)).astype(np.float32)


def placeholder_mesh() -> PreparedMesh:
    """A unit cube, the object a Renderer's scene is built around before the first real object."""
    corners = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)], np.float32)
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    faces = np.array([[a, b, c] for a, b, c, d in quads] + [[a, c, d] for a, b, c, d in quads], np.uint32)
    return PreparedMesh(vertices=corners, faces=faces, colors=np.full_like(corners, 0.5),
                        loc=np.zeros(3), scale=1.0, source="<placeholder>")


class Renderer:
    """Renders objects with one reusable Mitsuba scene.

    Example::

        renderer = Renderer(RenderConfig(width=128, height=128))
        result = renderer.render("chair.obj")          # or a trimesh.Trimesh / PreparedMesh
        result.rgb.shape  # (24, 128, 128, 3)
    """

    def __init__(self, config: RenderConfig | None = None):
        self.config = config = config or RenderConfig()
        self.variant = variant.configure(config.variant or None)
        self._mi = mi = variant.mitsuba_module(config.variant or None)
        variant.set_thread_count(config.threads)
        self._template = scene_lib.load_template(config.scene)
        # The scene is built once, around a placeholder, so that every real object goes through the
        # same buffer swap (the object a scene is built with renders slightly differently, up to a
        # few levels on edges, from the same object swapped in later): renders do not depend on
        # object order, workers or resuming.
        self._scene, self._scene_params = scene_lib.build_scene(mi, self._template, placeholder_mesh())
        self._active_scene = self._scene  # the scene of the current object (its own for textured meshes)
        self._sensors = {}
        self._sensor_params = {}
        self._ray_cache: dict[bytes, tuple[np.ndarray, np.ndarray]] = {}
        for name, centres in (("rgb", False), ("aov", True)):
            sensor = mi.load_dict(scene_lib.sensor_dict(
                config.width, config.height, config.fov_deg, config.spp, centres, NEAR_CLIP, FAR_CLIP,
                config.pixel_filter))
            self._sensors[name], self._sensor_params[name] = sensor, mi.traverse(sensor)
        self._rgb_integrator = mi.load_dict({**self._template.integrator, "hide_emitters": True})
        self._aov_integrator = mi.load_dict({"type": "aov", "aovs": "dd:depth,nn:geo_normal"})
        self._background = (
            None if config.transparent
            else srgb_to_linear(np.asarray(config.background)).astype(np.float32)
        )
        from render.formats import needs_rgba

        self._keep_rgba = not config.transparent and needs_rgba(config.formats)

    @property
    def default_K(self) -> np.ndarray:
        """(3, 3) intrinsics of the configured width, height and fov."""
        return cameras.intrinsics_from_fov(self.config.fov_deg, self.config.width, self.config.height)

    def prepare(self, mesh: Any, source: str | None = None) -> PreparedMesh:
        """``mesh`` (path, trimesh, or PreparedMesh) validated, coloured and normalized; ``source``
        names where it came from (``cameras.json``'s ``source``: a path, or ``procedural:<name>:<seed>``)."""
        if isinstance(mesh, PreparedMesh):
            return mesh
        return prepare_mesh(mesh, default_color=self.config.default_color, source=source,
                            strict_materials=self.config.strict_materials, face_budget=self.config.face_budget)

    def set_object(self, mesh: PreparedMesh) -> None:
        """Put ``mesh`` into the scene: its buffers are swapped in place (JIT variants), or the
        scene is rebuilt (the scalar fallback, which cannot resize buffers; memory then grows a
        little per object)."""
        if mesh.textures:  # per-pixel image textures: a scene of their own (no leak measured, ~1 ms)
            self._active_scene = scene_lib.build_textured_scene(self._mi, self._template, mesh)
            return
        if scene_lib.can_resize(self._mi):
            scene_lib.set_mesh(self._scene_params, mesh)
        else:
            self._scene, self._scene_params = scene_lib.build_scene(self._mi, self._template, mesh)
        self._active_scene = self._scene

    def _set_camera(self, name: str, K: np.ndarray, T: np.ndarray) -> None:
        params = self._sensor_params[name]
        cam = cameras.opencv_to_mitsuba(K, T, self.config.width, self.config.height)
        params["to_world"] = type(params["to_world"])(cam.to_world.tolist())
        params["x_fov"] = cam.fov_deg
        params["principal_point_offset_x"] = cam.principal_point_offset_x
        params["principal_point_offset_y"] = cam.principal_point_offset_y
        params.update()

    def colour_pass(self, K: np.ndarray, T: np.ndarray, seed: int) -> np.ndarray:
        """Linear premultiplied RGBA (H, W, 4) float32 of the current object: ``spp`` samples, Gaussian filter."""
        self._set_camera("rgb", K, T)
        rgba = np.asarray(self._mi.render(self._active_scene, sensor=self._sensors["rgb"],
                                          integrator=self._rgb_integrator, seed=seed), dtype=np.float32)
        return np.nan_to_num(rgba, nan=0.0, posinf=0.0, neginf=0.0)  # degenerate triangles can give NaN

    def aov_pass(self, K: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(mask (H, W) bool, z-depth (H, W) float32, world normals (H, W, 3) float32) at pixel centres."""
        self._set_camera("aov", K, T)
        aov = np.asarray(self._mi.render(self._active_scene, sensor=self._sensors["aov"],
                                         integrator=self._aov_integrator, seed=0, spp=1), dtype=np.float32)
        if aov.shape[-1] != 4:
            raise RuntimeError(f"AOV pass returned {aov.shape[-1]} channels, expected 4 (depth, normal)")
        rays, dz = self._rays(K)
        aov = np.nan_to_num(aov, nan=0.0, posinf=0.0, neginf=0.0)  # degenerate triangles: no hit, no normal
        depth = depth_from_ray_distance(aov[..., 0], dz, NEAR_CLIP)
        mask = depth > 0
        normal = aov[..., 1:4]  # unit geometric normals, world frame
        R = np.asarray(T, np.float32)[:, :3]
        towards_camera = np.einsum("hwc,hwc->hw", normal @ R.T, rays) < 0  # n . ray_world < 0
        sign = np.where(mask, np.where(towards_camera, 1.0, -1.0), 0.0).astype(np.float32)
        return mask, depth, normal * sign[..., None]

    def _rays(self, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Camera-frame pixel-centre rays (H, W, 3) (z = 1) and the z of their unit vectors (H, W), cached per K."""
        key = np.asarray(K, np.float64).tobytes()
        if key not in self._ray_cache:
            rays = cameras.pixel_rays(K, self.config.width, self.config.height)
            self._ray_cache.clear()  # K rarely changes: keep one entry
            self._ray_cache[key] = (rays.astype(np.float32), (1.0 / np.linalg.norm(rays, axis=-1)).astype(np.float32))
        return self._ray_cache[key]

    def to_image(self, rgba: np.ndarray) -> np.ndarray:
        """8-bit sRGB (H, W, 3) over the background, or straight-alpha RGBA (H, W, 4) when transparent."""
        if self._background is None:
            return straight_rgba8(rgba)
        return linear_to_srgb8(rgba[..., :3] + (1.0 - rgba[..., 3:4]) * self._background)

    def render_view(self, K: np.ndarray, T: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One view of the current object: (rgb uint8 (H, W, 3|4), mask (H, W), depth (H, W), normal (H, W, 3))."""
        return self._render_view(K, T, seed)[:4]

    def _render_view(self, K: np.ndarray, T: np.ndarray, seed: int) -> tuple[np.ndarray, ...]:
        """:meth:`render_view`'s arrays and the straight RGBA (H, W, 4) the formats need beside an
        opaque image (None when they need none)."""
        linear = self.colour_pass(K, T, seed)
        rgb = self.to_image(linear)
        mask, depth, normal = self.aov_pass(K, T)
        return rgb, mask, depth, normal, (straight_rgba8(linear) if self._keep_rgba else None)

    def sample_views(
        self, prepared: PreparedMesh, seed: int, K: np.ndarray | None = None,
    ) -> tuple[Viewpoints, dict[str, Any]]:
        """The configured viewpoints of one object and the sampler record of its ``cameras.json``.

        The r2n2 sampler is framed by the object's bounding-box diagonal (``views.r2n2_framing``)
        and never nearer than the distance at which its bounding sphere fits in the image of ``K``
        (None: the configured fov); the record holds the diagonal used.
        """
        sampler = to_dict(self.config.views)
        diagonal = bounding_box_diagonal(prepared.vertices)
        first_K = self.default_K if K is None else np.asarray(K, float).reshape(-1, 3, 3)[0]
        fit = cameras.fit_distance(first_K, (self.config.width, self.config.height), 0.5 * diagonal)
        if sampler["kind"] == "r2n2":
            sampler["object_diagonal"] = diagonal
        return sample_viewpoints(self.config.views, seed, object_diagonal=diagonal, fit_distance=fit), sampler

    def render(
        self, mesh: Any, views: Viewpoints | None = None, seed: int | None = None, K: np.ndarray | None = None,
        on_view: Callable[[int], None] | None = None,
    ) -> RenderResult:
        """Render every view of ``mesh`` (path, trimesh.Trimesh, or PreparedMesh).

        Args:
            views: poses to render; None samples ``config.views`` with ``seed``.
            seed: this object's seed (viewpoints and noise); None uses ``config.seed``.
            K: (3, 3) or (N, 3, 3) intrinsics; None uses the configured fov and image size.
            on_view: called with the view index after each view (progress bars).
        """
        seed = self.config.seed if seed is None else int(seed)
        prepared = self.prepare(mesh)
        if views is None:
            views, sampler = self.sample_views(prepared, seed, K)
        else:
            sampler = {"kind": "explicit"}
        n = len(views)
        K_all = np.broadcast_to(self.default_K if K is None else np.asarray(K, float), (n, 3, 3)).copy()
        radius = float(np.linalg.norm(prepared.vertices, axis=1).max())
        where = self.config.views.poses_file if sampler.get("kind") == "poses" else None
        for k in range(n):
            problem = cameras.pose_problem(K_all[k], views.T[k], (self.config.width, self.config.height), radius)
            if problem:
                raise InputError(f"view {k}: {problem}", where or prepared.source)
        self.set_object(prepared)
        outputs = []
        for k in range(n):
            outputs.append(self._render_view(K_all[k], views.T[k], view_seed(seed, k)))
            if on_view is not None:
                on_view(k)
        rgb, mask, depth, normal = (np.stack([o[i] for o in outputs]) for i in range(4))
        rgba = np.stack([o[4] for o in outputs]) if self._keep_rgba else None
        for k in range(n):
            if not mask[k].any() or mask[k].all():
                log.warning("%s: view %d has an %s mask", prepared.source, k, "empty" if not mask[k].any() else "all-full")
        return RenderResult(
            rgb=rgb, mask=mask, depth=depth, normal=normal, K=K_all, viewpoints=views,
            loc=prepared.loc, scale=prepared.scale, seed=seed, sampler=sampler,
            source=prepared.source, warnings=prepared.warnings, rgba=rgba,
        )


def bounding_box_diagonal(vertices: np.ndarray) -> float:
    """Length of the diagonal of the axis-aligned bounding box of ``vertices`` (N, 3)."""
    return float(np.linalg.norm(vertices.max(axis=0) - vertices.min(axis=0)))


def render_views(
    mesh: Any, config: RenderConfig | None = None, views: Viewpoints | None = None, seed: int | None = None
) -> RenderResult:
    """Render ``mesh`` to arrays without touching disk (notebook API); see :meth:`Renderer.render`."""
    return Renderer(config).render(mesh, views=views, seed=seed)
