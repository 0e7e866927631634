"""The photometric term: the mesh rendered in colour under the views' lighting, against their images.

Image formation (what :mod:`render.renderer` does to make our data): Mitsuba's ``path`` integrator
(the template's ``max_depth``) under the scene template's environment (:func:`render.scene.emitter_dict`
of :func:`render.scene.load_template`, the recorded one reused as it is), a two-sided diffuse BSDF
whose reflectance is the per-vertex linear colour ``vertex_color``, a box pixel filter, emitters
hidden, then ``rgb + (1 - alpha) * background``.  :class:`ColourRenderer` renders the same, with a
projective integrator (``prb_projective`` / ``direct_projective``: interior samples ``sppi`` for
the shading, boundary samples ``sppc``/``sppp`` for the silhouette edges), vertex normals
recomputed from the positions (so shading has shape gradients), and the unknown albedo a
per-vertex buffer with derivatives.  The coverage ``alpha`` is the silhouette pass's
(:meth:`render.inverse.diffrender.DiffRenderer.silhouette`), which the refinement renders anyway:
both are unbiased estimates of the same pixel integrals, so the composite is the data's in expectation.

The albedo is ``base`` (one linear RGB colour, estimated from the images first by
:func:`uniform_albedo`, then optimized) plus a per-vertex ``detail`` that is freed (and ``base``
frozen: both free at once made Adam oscillate, measured) only after
``PhotometricConfig.detail_after`` iterations and kept smooth by an edge penalty: on a Lambertian
surface under fixed lighting the shading does not depend on the view, so a free per-vertex albedo
could absorb it all and leave the shape no gradient (issue 41).

Why a naive photometric term does not help (issue 41's prototype), measured on a lathed bowl
(radius 0.4, depth 0.25, grey, studio lighting, rendered by :mod:`render.renderer`), 5 views at
64², started from its convex hull subdivided to 4.4k vertices (3D IoU 0.310; the hull has the
bowl's silhouettes exactly, mask IoU 1.000), 2 cores under load:

* **Cost, not noise, first:** ``prb_projective`` / ``direct_projective`` guide their indirect
  visibility samples with an octree rebuilt at every render: ~5 s a view, 20x the render itself
  (``guiding = "none"`` here).  ``sppc = 0`` silently drops every derivative (the albedo's too).
* **Shading has no depth gradient under distant light.**  A Lambertian surface's radiance depends
  on its normal and on visibility only; the hull's flat lid moving down into the cavity keeps its
  normals, so with direct lighting only (``direct_projective``) its descent direction is unrelated
  to the truth: at 32 spp the mean cosine between -gradient and the direction to the true surface
  over the lid is +0.09 (56 % of the lid vertices > 0; net push *up*).  With the one indirect
  bounce the data were rendered with (``prb_projective``, the template's ``max_depth`` 3) it is
  +0.35 (72 % > 0; net push down, 7x larger): occlusion and interreflection carry the depth.
* **The guard undid it:** any shape change costs mask IoU at the pixel centres (1.000 -> 0.987),
  which outweighed the RGB error's gain (0.0245 -> 0.0194) until the RGB error got a weight
  (``score_weight``) in the guard's objective; the silhouette-only run rolled back every check too.
* **Result:** even then the shape does not improve: 3D IoU 0.310 -> 0.308 (weight 1) and 0.304
  (weight 0.2) after 40 iterations, silhouettes alone 0.310; one colour only (no per-vertex
  albedo to absorb the shading), weight 5 and the guard all but off: 0.310 after 60 iterations.
  The right direction is too weak a step: in 30 iterations the lid sinks 6 mm on average (12 mm
  at most; the cavity is 210 mm deep) while the rest drifts (IoU 0.305).  Uniform Adam on Large
  Steps' variable scales every vertex by one second moment, which the noisy edge terms dominate,
  Large Steps (λ 19) ties the lid to the rim the silhouettes pin, and the hull's cap has 25
  interior vertices.  The image error falls (0.0245 -> 0.0218) without the shape: the aim
  (concavities improve) is not reached.

Lighting: ``recorded`` reuses the views' scene template (``ObservedViews.lighting``); for photos
(no recorded lighting) ``uniform`` assumes the ``uniform`` template's constant white environment,
whose intensity the albedo absorbs.  A jointly estimated low-order lighting is not implemented.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from core.configs import require
from core.errors import InputError
from render import scene as scene_lib
from render.meshes import srgb_to_linear

#: Name of the mesh in the colour scene.
MESH_KEY = "object"


@dataclass(frozen=True)
class PhotometricConfig:
    """The photometric term of a refinement (``RefineConfig.photometric``; the ``rgb`` inputs turn it on)."""

    enabled: bool = False
    """Compare colour renders of the mesh with the views' images (needs the images: ``views.rgb``)."""
    weight: float = 1.0
    """Weight of the photometric loss beside the silhouette loss (both are per-pixel means)."""
    loss: Literal["charbonnier", "l1"] = "charbonnier"
    """Robust RGB loss: Charbonnier sqrt(r² + eps²) - eps, or L1 |r|."""
    eps: float = 0.01
    """Charbonnier's eps (linear RGB): residuals below it are penalized quadratically."""
    integrator: Literal["prb_projective", "direct_projective"] = "prb_projective"
    """Mitsuba's differentiable integrator of the colour pass (prb: the template's indirect bounces too)."""
    spp: int = 4
    """Samples per pixel of the colour pass (Mitsuba's sppp, primal and boundary sampling)."""
    sppi: int = 4
    """Interior samples per pixel (shading and albedo derivatives); > 0."""
    sppc: int = 4
    """Boundary (silhouette edge) samples per pixel of the colour pass; >= 1 (measured in Mitsuba 3.9.1:
    sppc = 0 leaves the colour pass without any derivative, the albedo's included)."""
    guiding: Literal["none", "grid", "octree"] = "none"
    """Guiding of the indirect-visibility samples (``sppc``): Mitsuba's "octree" default rebuilds an
    octree every render (measured: ~5 s a view at 64² on 2 cores, 20x the render); "none" samples edges uniformly."""
    albedo: Literal["vertex", "uniform"] = "vertex"
    """Albedo parametrization: one colour plus a per-vertex detail, or one colour only."""
    albedo_lr: float = 0.01
    """Adam step size of the albedo (linear RGB); measured on a checker cube at 4 spp: 0.05 and more
    oscillate (the error of the recovered albedo stalls at 0.77 of a single colour's, 0.51 at 0.01)."""
    detail_after: int = 10
    """Shape iteration from which the per-vertex albedo detail is optimized (one colour before)."""
    albedo_smoothness: float = 1.0
    """Weight of the mean squared albedo difference over the mesh's edges (a low-frequency albedo)."""
    albedo_iterations: int = 10
    """First shape iterations in which the photometric term moves only the albedo (then shape too)."""
    lighting: Literal["auto", "recorded", "uniform"] = "auto"
    """"recorded": the views' scene template (``views.lighting``: our renders record theirs), an error
    for views that record none; "uniform": a constant white environment (photos; the albedo absorbs
    its intensity); "auto": the recorded one when there is one, else uniform."""
    score_spp: int = 16
    """Samples per pixel of the photometric error the guard compares states by."""
    score_weight: float = 1.0
    """The guard's objective is mask IoU - depth_weight × depth MAE - this × the mean L1 RGB error."""

    def __post_init__(self) -> None:
        """InputError for settings no photometric term can use."""
        for name in ("spp", "sppi", "sppc", "score_spp"):
            require(getattr(self, name) >= 1, f"refine photometric.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("detail_after", "albedo_iterations"):
            require(getattr(self, name) >= 0, f"refine photometric.{name} must be >= 0, got {getattr(self, name)}")
        for name in ("weight", "albedo_smoothness", "score_weight"):
            require(getattr(self, name) >= 0, f"refine photometric.{name} must be >= 0, got {getattr(self, name)}")
        require(self.eps > 0 and self.albedo_lr > 0, "refine photometric.eps and photometric.albedo_lr must be > 0")


def robust(residual: Any, dr: Any, config: PhotometricConfig) -> Any:
    """Mean robust penalty of a residual tensor (Charbonnier or L1)."""
    if config.loss == "l1":
        return dr.mean(dr.abs(residual), axis=None)
    eps = config.eps
    return dr.mean(dr.sqrt(dr.square(residual) + eps * eps) - eps, axis=None)


def lighting_template(lighting: str | None, config: PhotometricConfig) -> scene_lib.SceneTemplate:
    """The scene template the colour pass lights the mesh with; InputError when the views record none."""
    if config.lighting == "uniform" or (config.lighting == "auto" and lighting is None):
        return scene_lib.load_template("uniform")
    if lighting is None:
        raise InputError("the photometric term needs the views' lighting, which these views do not record "
                         "(photos): choose photometric.lighting uniform or auto")
    return scene_lib.load_template(lighting)


def transfer_albedo(old_vertices: np.ndarray, albedo: np.ndarray, new_vertices: np.ndarray) -> np.ndarray:
    """Per-vertex albedo (V, 3) carried to other vertices (V', 3): each takes its nearest old vertex's."""
    from scipy.spatial import cKDTree

    if len(old_vertices) == len(new_vertices) and np.array_equal(old_vertices, new_vertices):
        return albedo.copy()
    _, nearest = cKDTree(old_vertices).query(new_vertices)
    return albedo[nearest].astype(np.float32)


def mesh_edges(faces: np.ndarray) -> np.ndarray:
    """(E, 2) unique undirected edges of triangles ``faces`` (F, 3)."""
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]]).astype(np.int64)
    return np.unique(np.sort(edges, axis=1), axis=0)


class ColourRenderer:
    """The colour scene of a :class:`render.inverse.diffrender.DiffRenderer`: its sensors, a mesh with
    vertex normals and a per-vertex albedo, the views' lighting, a projective integrator.

    Example::

        colour = ColourRenderer(dr_renderer, "studio", PhotometricConfig(enabled=True))
        colour.set_mesh(vertices, faces)
        colour.set_albedo(albedo)                    # mi.Float (3V,) linear, may carry derivatives
        colour.set_vertices(points)                  # mi.Point3f, may carry derivatives
        radiance = colour.render(0, seed=1)          # mi.TensorXf (H, W, 3), emitters hidden
    """

    def __init__(self, renderer: Any, template: scene_lib.SceneTemplate, config: PhotometricConfig):
        self.r, self.mi, self.dr = renderer, renderer.mi, renderer.dr
        self.config = config
        mi = self.mi
        props = mi.Properties()
        props["bsdf"] = mi.load_dict({"type": "twosided", "bsdf": {
            "type": "diffuse", "reflectance": {"type": "mesh_attribute", "name": "vertex_color"}}})
        shape = mi.Mesh(MESH_KEY, 3, 1, has_vertex_normals=True, props=props)
        shape.add_attribute("vertex_color", 3, mi.Float(np.zeros(9, np.float32)))
        self.scene = mi.load_dict({"type": "scene", MESH_KEY: shape,
                                   "environment": scene_lib.emitter_dict(mi, template)})
        self.params = mi.traverse(self.scene)
        self.params.keep([f"{MESH_KEY}.vertex_positions", f"{MESH_KEY}.faces", f"{MESH_KEY}.vertex_color"])
        self.integrator = self._integrator(template, config)
        self.plain = mi.load_dict({**template.integrator, "hide_emitters": True})  # scores: the data's own

    def _integrator(self, template: scene_lib.SceneTemplate, config: PhotometricConfig) -> Any:
        spec: dict[str, Any] = {"type": config.integrator, "sppi": config.sppi, "sppc": config.sppc,
                                "sppp": config.spp, "hide_emitters": True, "guiding": config.guiding}
        if config.integrator == "prb_projective":
            spec["max_depth"] = int(template.integrator.get("max_depth", 3))
        return self.mi.load_dict(spec)

    def set_mesh(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        """The mesh (V, 3), (F, 3); its albedo is grey until :meth:`set_albedo`."""
        mi = self.mi
        self.params[f"{MESH_KEY}.faces"] = mi.UInt32(np.ascontiguousarray(faces, np.uint32).ravel())
        self.params[f"{MESH_KEY}.vertex_positions"] = mi.Float(np.ascontiguousarray(vertices, np.float32).ravel())
        self.params[f"{MESH_KEY}.vertex_color"] = mi.Float(np.full(3 * len(vertices), 0.5, np.float32))
        self.params.update()

    def set_vertices(self, positions: Any) -> None:
        """Vertex positions: a ``mi.Point3f`` (may carry derivatives); the vertex normals follow."""
        self.params[f"{MESH_KEY}.vertex_positions"] = self.dr.ravel(positions)
        self.params.update()

    def set_albedo(self, albedo: Any) -> None:
        """Linear per-vertex albedo: ``mi.Float`` (3V,) (may carry derivatives) or a (V, 3) array."""
        if isinstance(albedo, np.ndarray):
            albedo = self.mi.Float(np.ascontiguousarray(albedo, np.float32).ravel())
        self.params[f"{MESH_KEY}.vertex_color"] = albedo
        self.params.update()

    def render(self, k: int, seed: int, spp: int | None = None, plain: bool = False) -> Any:
        """Radiance of view ``k`` with the background black: ``mi.TensorXf`` (H, W, 3).

        ``plain``: the template's own integrator (no derivatives; the scores), ``spp`` samples.
        """
        self.r._check_view(k)
        sensor = self.r._pool[self.r.size][k][0]
        integrator = self.plain if plain else self.integrator
        spp = int(spp or self.config.spp)
        return self.mi.render(self.scene, self.params, sensor=sensor, integrator=integrator, spp=spp, seed=int(seed))


def uniform_albedo(colour: ColourRenderer, views: Any, count: int, seed: int = 0) -> np.ndarray:
    """One linear RGB albedo (3,) explaining the images: the object pixels' colour over the shading of
    the current shape (``count`` vertices) painted white, per channel, clipped to [0.02, 1]."""
    colour.set_albedo(np.ones((count, 3), np.float32))
    observed, shaded = np.zeros(3), np.zeros(3)
    with colour.dr.suspend_grad():
        for k in range(len(views)):
            white = np.asarray(colour.render(k, seed + k, colour.config.score_spp, plain=True), np.float64)
            inside = views.masks[k] > 0.99
            observed += views.rgb[k][inside].sum(axis=0)
            shaded += white[inside].sum(axis=0)
    return np.clip(observed / np.maximum(shaded, 1e-6), 0.02, 1.0).astype(np.float32)


def photometric_error(colour: ColourRenderer, views: Any, coverage: list[np.ndarray], seed: int = 0) -> float:
    """Mean absolute linear RGB error of the current mesh and albedo over every pixel of ``views``,
    composited over ``views.background`` with ``coverage`` (N of (H, W)); no derivatives."""
    errors = []
    background = background_of(views)
    with colour.dr.suspend_grad():
        for k in range(len(views)):
            radiance = np.asarray(colour.render(k, seed + k, colour.config.score_spp, plain=True), np.float32)
            image = radiance + (1.0 - coverage[k][..., None]) * background
            errors.append(float(np.abs(image - views.rgb[k]).mean()))
    return float(np.mean(errors))


def background_of(views: Any) -> np.ndarray:
    """The views' linear background colour (3,); white when unknown (our renders' default)."""
    if views.background is None:
        return srgb_to_linear(np.ones(3)).astype(np.float32)
    return np.asarray(views.background, np.float32)


class Albedo:
    """The unknown albedo as optimization variables: ``base`` (3,) + per-vertex ``detail`` (V, 3),
    linear RGB, clipped to [0, 1]; its own Adam."""

    def __init__(self, mi: Any, dr: Any, albedo: np.ndarray, faces: np.ndarray, lr: float):
        self.mi, self.dr = mi, dr
        albedo = np.asarray(albedo, np.float32)
        base = albedo.mean(axis=0)
        self.count = len(albedo)
        self.channel = mi.UInt32(np.tile(np.arange(3, dtype=np.uint32), self.count))
        edges = mesh_edges(np.asarray(faces))
        self.ends = tuple(mi.UInt32((3 * edges[:, i, None] + np.arange(3)).ravel().astype(np.uint32)) for i in (0, 1))
        self.opt = mi.ad.Adam(lr=lr)
        self.opt["base"] = mi.Float(base)
        self.opt["detail"] = mi.Float(np.ascontiguousarray(albedo - base, np.float32).ravel())

    def value(self, base: bool, detail: bool) -> Any:
        """``mi.Float`` (3V,) linear albedo; derivatives reach ``base`` / ``detail`` where asked."""
        dr = self.dr
        b = self.opt["base"] if base else dr.detach(self.opt["base"])
        d = self.opt["detail"] if detail else dr.detach(self.opt["detail"])
        return dr.clip(dr.gather(self.mi.Float, b, self.channel) + d, 0.0, 1.0)

    def roughness(self, value: Any) -> Any:
        """Mean over the mesh's edges of the squared albedo difference, summed over the channels."""
        dr = self.dr
        if not len(self.ends[0]):
            return self.mi.Float(0.0)
        diff = dr.gather(self.mi.Float, value, self.ends[0]) - dr.gather(self.mi.Float, value, self.ends[1])
        return 3.0 * dr.mean(dr.square(diff))

    def step(self) -> None:
        """One Adam step, then the detail projected so that base + detail stays in [0, 1]."""
        self.opt.step()
        base = np.asarray(self.dr.detach(self.opt["base"]), np.float32)
        if not np.isfinite(base).all():
            return  # the NaN stop sees it in numpy()
        base = np.clip(base, 0.0, 1.0)
        total = np.clip(self.numpy(raw=True), 0.0, 1.0)
        self.opt["base"] = self.mi.Float(base)
        self.opt["detail"] = self.mi.Float(np.ascontiguousarray(total - base, np.float32).ravel())

    def numpy(self, raw: bool = False) -> np.ndarray:
        """(V, 3) float32 linear albedo (``raw``: base + detail before clipping; NaN shows)."""
        base = np.asarray(self.dr.detach(self.opt["base"]), np.float32)
        detail = np.asarray(self.dr.detach(self.opt["detail"]), np.float32).reshape(-1, 3)
        total = base + detail
        return total if raw else np.where(np.isfinite(total), np.clip(total, 0.0, 1.0), total)

    def set_lr(self, lr: float) -> None:
        self.opt.set_learning_rate(lr)


class PhotometricTerm:
    """The photometric loss of a refinement: colour renders of the current shape and albedo, composited
    over the views' background with the silhouette pass's coverage, against ``views.rgb``."""

    def __init__(self, renderer: Any, views: Any, config: PhotometricConfig, seed: int = 0):
        if views.rgb is None:
            raise InputError("the photometric term needs the views' images; these views have none "
                             "(give images, or turn photometric off)")
        self.mi, self.dr, self.config, self.views, self.seed = renderer.mi, renderer.dr, config, views, seed
        self.colour = ColourRenderer(renderer, lighting_template(views.lighting, config), config)
        mi = self.mi
        self.targets = [mi.TensorXf(np.ascontiguousarray(rgb, np.float32)) for rgb in views.rgb]
        self.background = mi.TensorXf(background_of(views).reshape(1, 1, 3))
        self.lr = config.albedo_lr
        self.albedo: Albedo | None = None
        self._vertices: np.ndarray | None = None

    def set_shape(self, vertices: np.ndarray, faces: np.ndarray, albedo: np.ndarray | None = None) -> None:
        """A new mesh; its albedo ``albedo`` (V, 3) linear, else carried over from the previous mesh
        (nearest vertex) or, the first time, one colour estimated from the images."""
        self.colour.set_mesh(vertices, faces)
        if albedo is None and self.albedo is not None and self._vertices is not None:
            albedo = transfer_albedo(self._vertices, self.albedo.numpy(), vertices)
        if albedo is None:
            albedo = np.broadcast_to(uniform_albedo(self.colour, self.views, len(vertices), self.seed), (len(vertices), 3))
        self._vertices = np.asarray(vertices, np.float32).copy()
        self.albedo = Albedo(self.mi, self.dr, albedo, faces, self.lr)
        self.colour.set_albedo(self.albedo.value(False, False))

    def loss(self, k: int, points: Any, coverage: Any, shape: bool, detail: bool, seed: int) -> Any:
        """Weighted robust RGB loss of view ``k`` (``points``: the vertices, ``coverage``: the
        silhouette pass); derivatives reach the shape only when ``shape``, the detail when ``detail``."""
        dr, cfg = self.dr, self.config
        self.colour.set_vertices(points if shape else dr.detach(points))
        free = detail and cfg.albedo == "vertex"  # one colour first, then the per-vertex detail only
        self.colour.set_albedo(self.albedo.value(not free, free))
        radiance = self.colour.render(k, seed)
        alpha = coverage if shape else dr.detach(coverage)
        h, w = alpha.shape
        image = radiance + (1.0 - dr.reshape(self.mi.TensorXf, alpha, (h, w, 1))) * self.background
        return cfg.weight * robust(image - self.targets[k], dr, cfg)

    def regularizer(self, detail: bool) -> Any:
        """The albedo smoothness penalty (0 while the detail is not free)."""
        if not (detail and self.config.albedo == "vertex" and self.config.albedo_smoothness > 0):
            return None
        return self.config.albedo_smoothness * self.albedo.roughness(self.albedo.value(False, True))

    def step(self) -> None:
        self.albedo.step()

    def error(self, coverage: list[np.ndarray], vertices: np.ndarray) -> float:
        """The guard's photometric error of the shape ``vertices`` with the current albedo."""
        self.colour.set_vertices(self.dr.unravel(self.mi.Point3f, self.mi.Float(np.ascontiguousarray(vertices, np.float32).ravel())))
        self.colour.set_albedo(self.albedo.value(False, False))
        return photometric_error(self.colour, self.views, coverage, self.seed)

    def finite(self) -> bool:
        return bool(np.isfinite(self.albedo.numpy(raw=True)).all())

    def halve_lr(self) -> None:
        self.lr *= 0.5
        self.albedo.set_lr(self.lr)
