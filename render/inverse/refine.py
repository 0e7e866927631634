"""Render-and-compare refinement of a mesh (and of camera poses) against posed views.

The learned model gives the start; Mitsuba's differentiable renderer makes the mesh agree with
the evidence.  :func:`refine_mesh`:

1. **prepares** the mesh: components under ``min_component_faces`` faces are dropped (Large Steps
   does not damp a small component's translation: simplification fragments get flung away), it is
   simplified to ``vertex_budget`` vertices (a coarse start remeshed up to it) and oriented outwards
   (area emitters are one-sided);
2. optionally **corrects the poses** first (shape fixed, ``poses.iterations_before`` iterations),
   view 0 being the reference frame, with a step-size limit per iteration;
3. **optimizes the vertices** with Large Steps preconditioning (``mi.ad.LargeSteps``, λ =
   ``smoothness``) and uniform Adam: the silhouette loss (mean squared coverage error) of every
   view, plus from ``depth_start`` on a truncated L1 depth term when the views have depth
   (residuals above ``depth_truncation`` are ignored, or a thin wall can turn inside out), with
   the poses too when ``poses.joint``; with ``photometric.enabled`` plus the photometric term
   (:mod:`render.inverse.photometric`: colour renders under the views' lighting against their
   images, an unknown albedo moved alone for ``photometric.albedo_iterations`` iterations, then
   jointly with the shape); Botsch–Kobbelt remeshing (gpytoolbox) every ``remesh_every`` (25)
   iterations, the albedo carried to the new vertices;
4. every ``check_every`` iterations scores the state (:mod:`render.inverse.score`) and **rolls back** to
   the best one with halved step sizes when it got worse;
5. **guards** the result: the refined mesh (and cameras) are kept only when the reprojection
   score on the given views improved (with the photometric term, minus ``photometric.score_weight``
   × the mean RGB error) and the mesh stayed inside the padded cube; a NaN (vertices or albedo)
   stops the optimization and keeps the input.  :class:`RefineResult` says what happened.

Refinement moves vertices; it cannot change topology: holes, filled cavities and missing thin
parts of the start stay as they are.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from typing import Any, Callable

import numpy as np
from tqdm import tqdm

from core.configs import require
from core.errors import InputError
from render.inverse.diffrender import DiffRenderer
from render.inverse.observations import ObservedViews
from render.inverse.photometric import PhotometricConfig, PhotometricTerm, transfer_albedo
from render.inverse.poses import correct, move_vertices
from render.inverse.preparation import check_mesh, prepare_start_mesh, remesh
from render.inverse.score import Score, score_mesh
from render.meshes import linear_to_srgb


@dataclass(frozen=True)
class PoseConfig:
    """Per-view rigid camera corrections (``--refine-poses``)."""

    enabled: bool = False
    """Correct the camera poses (views 1..N-1; view 0 is the reference frame)."""
    iterations_before: int = 40
    """Pose-only iterations (shape fixed) before the shape is refined; they use depth from the start."""
    joint: bool = True
    """Keep correcting the poses while the shape is refined."""
    lr: float = 2e-3
    """Adam step size of the rotation vector (radians) and the translation (normalized units)."""
    max_rotation_step_deg: float = 0.25
    """Largest rotation change of one view per iteration (degrees): the step-size limit."""
    max_translation_step: float = 0.004
    """Largest translation change of one view per iteration (normalized units)."""

    def __post_init__(self) -> None:
        require(self.iterations_before >= 0, f"refine iterations must be >= 0, got poses.iterations_before = "
                f"{self.iterations_before}")


@dataclass(frozen=True)
class RefineConfig:
    """Render-and-compare refinement (``3d43d refine``, ``--refine``, ``[evaluation.refine]``)."""

    iterations: int = 100
    """Shape iterations (each renders every view once)."""
    resolution: int = 128
    """Largest image side of the silhouettes; larger views are downsampled by an integer factor."""
    spp: int = 4
    """Samples per pixel of each silhouette (image and boundary term)."""
    lr: float = 0.05
    """Adam step size (uniform Adam on Large Steps' parametrization)."""
    smoothness: float = 19.0
    """Large Steps λ: larger keeps the mesh smoother."""
    depth_weight: float = 2.0
    """Weight of the depth term (used when the views have depth and use_depth is set)."""
    depth_start: int = 50
    """Shape iteration from which the depth term is used."""
    depth_truncation: float = 0.1
    """Depth residuals above this (normalized units) are ignored."""
    use_depth: bool = True
    """Use the views' depth when they have it (RGB-D); False: silhouettes only."""
    vertex_budget: int = 5000
    """The input mesh is simplified to about this many vertices first (a start under a tenth of it is
    remeshed up to it: render/inverse/preparation.py)."""
    min_component_faces: int = 20
    """Connected components with fewer faces are dropped first."""
    remesh_every: int = 25
    """Isotropic remeshing (gpytoolbox Botsch–Kobbelt) every this many shape iterations, keeping the
    triangles well shaped as the surface moves; 0: never."""
    remesh_edge: float = 0.0
    """Target edge length of remeshing (normalized units); 0: the edge that keeps the mesh's vertex
    count for its area at that time (the prepared count: about ``vertex_budget`` for coarse and fine
    starts)."""
    check_every: int = 10
    """Score the state every this many iterations; roll back to the best when it got worse."""
    bound: float = 0.55
    """Half-size of the padded cube the refined mesh must stay inside."""
    seed: int = 0
    """Seed of the render noise."""
    variant: str = ""
    """Mitsuba variant (an autodiff one: llvm_ad_rgb, cuda_ad_rgb); empty: the project's choice."""
    poses: PoseConfig = field(default_factory=PoseConfig)
    """Camera pose correction."""
    photometric: PhotometricConfig = field(default_factory=PhotometricConfig)
    """The photometric term: colour renders against the images, with an unknown albedo."""

    def __post_init__(self) -> None:
        """InputError for settings no refinement can use."""
        for name in ("resolution", "spp", "vertex_budget", "check_every"):
            require(getattr(self, name) >= 1, f"refine {name} must be >= 1, got {getattr(self, name)}")
        require(self.iterations >= 0, f"refine iterations must be >= 0, got {self.iterations}")
        require(self.remesh_every >= 0 and self.remesh_edge >= 0,
                f"refine remesh_every and remesh_edge must be >= 0, got {self.remesh_every} and {self.remesh_edge}")
        require(self.lr > 0 and self.smoothness > 0 and self.bound > 0 and self.depth_truncation > 0,
                "refine lr, smoothness, bound and depth_truncation must be > 0")

    def check_views(self, count: int) -> None:
        """InputError when ``count`` views are too few for this refinement (pose refinement needs 2)."""
        if self.poses.enabled and count < 2:
            raise InputError(f"pose refinement needs at least 2 views (view 0 is the reference frame), got {count}")


@dataclass
class RefineResult:
    """What refinement did to one mesh."""

    vertices: np.ndarray
    """(V, 3) the mesh kept: refined when ``accepted``, else the input."""
    faces: np.ndarray
    """(F, 3)."""
    T: np.ndarray
    """(N, 3, 4) the cameras kept (corrected when ``accepted`` and poses were refined)."""
    accepted: bool
    """Whether the refined mesh was kept."""
    reason: str
    """Why (improved / score did not improve / left the cube / NaN at iteration k / ...); which mesh was
    kept is ``accepted`` (:attr:`outcome` says both)."""
    before: Score
    """Score of the input mesh with the input cameras."""
    after: Score | None
    """Score of the refined mesh with the refined cameras (None when it failed)."""
    iterations: int
    """Iterations run (pose-only plus shape)."""
    rollbacks: int
    """How often the guard rolled back to the best state."""
    losses: list[float]
    """Loss per iteration."""
    seconds: float
    """Wall time."""
    prepared_vertices: int = 0
    """Vertices after preparation (drop, simplify)."""
    colors: np.ndarray | None = None
    """(V, 3) float32 sRGB in [0, 1]: the albedo of the kept mesh's vertices (None without the
    photometric term, or after a NaN)."""
    photometric_before: float | None = None
    """Mean L1 linear RGB error of the prepared mesh with its first (one-colour) albedo (None without the term)."""
    photometric_after: float | None = None
    """The same of the best state with its albedo (None without the term or when it failed)."""

    @property
    def outcome(self) -> str:
        """Which mesh was kept and why, once: "kept the input mesh: the reprojection score did not improve"."""
        return f"kept the {'refined' if self.accepted else 'input'} mesh: {self.reason}"

    def as_dict(self) -> dict[str, Any]:
        return {
            "accepted": self.accepted, "reason": self.reason, "iterations": self.iterations,
            "rollbacks": self.rollbacks, "seconds": round(self.seconds, 3),
            "prepared_vertices": self.prepared_vertices, "vertices": int(len(self.vertices)),
            "faces": int(len(self.faces)), "before": self.before.as_dict(),
            "after": None if self.after is None else self.after.as_dict(),
            "first_loss": self.losses[0] if self.losses else None, "last_loss": self.losses[-1] if self.losses else None,
            "photometric_before": self.photometric_before, "photometric_after": self.photometric_after,
        }


@dataclass
class RefineState:
    """A state of the optimization that the guard can return to: the shape and the pose corrections."""

    vertices: np.ndarray
    """(V, 3) float32 vertex positions."""
    faces: np.ndarray
    """(F, 3) uint32 (remeshing changes them)."""
    omega: dict[int, np.ndarray]
    """Rotation vector (3,) of each corrected view (views 1..N-1 with pose refinement, else none)."""
    tau: dict[int, np.ndarray]
    """Translation (3,) of each corrected view."""
    albedo: np.ndarray | None = None
    """(V, 3) float32 linear albedo of the vertices (None without the photometric term)."""


# ---------------------------------------------------------------------------------------------
# The optimization
# ---------------------------------------------------------------------------------------------


class _Problem:
    """The optimization state: Large Steps parametrization of the shape, pose corrections, losses."""

    def __init__(self, renderer, views: ObservedViews, vertices: np.ndarray, faces: np.ndarray, config: RefineConfig):
        self.r, self.mi, self.dr = renderer, renderer.mi, renderer.dr
        self.views, self.config = views, config
        mi = self.mi
        w, h = views.size
        self.pixels = w * h
        self.targets = [mi.TensorXf(np.ascontiguousarray(m, np.float32)) for m in views.masks]
        self.depths = None if views.depth is None else [mi.Float(np.ascontiguousarray(d.ravel(), np.float32)) for d in views.depth]
        self.pose_views = list(range(1, len(views))) if config.poses.enabled else []
        self.omega = {k: np.zeros(3) for k in self.pose_views}
        self.tau = {k: np.zeros(3) for k in self.pose_views}
        self.pose_lr = config.poses.lr
        self.photo = PhotometricTerm(renderer, views, config.photometric, config.seed) if config.photometric.enabled else None
        self.set_shape(vertices, faces, config.lr)

    # -- shape --------------------------------------------------------------------------------

    def set_shape(self, vertices: np.ndarray, faces: np.ndarray, lr: float, albedo: np.ndarray | None = None) -> None:
        """A new shape (start, remeshing, rollback) with fresh optimizers; with the photometric term its
        ``albedo`` (V, 3) linear, else the current albedo carried over to the new vertices (nearest vertex)."""
        mi = self.mi
        self.faces = faces
        self.r.set_mesh(vertices, faces)
        self.ls = mi.ad.LargeSteps(mi.Float(np.ascontiguousarray(vertices, np.float32).ravel()), mi.UInt32(faces.ravel()),
                                   self.config.smoothness)
        self.opt = mi.ad.Adam(lr=lr, uniform=True)
        self.opt["u"] = self.ls.to_differential(mi.Float(np.ascontiguousarray(vertices, np.float32).ravel()))
        if self.photo is not None:
            self.photo.set_shape(vertices, faces, albedo)

    def _keep_inside(self) -> None:
        """Project the vertices back into the padded cube (a box constraint on Large Steps' variable)."""
        vertices = self.vertices()
        bound = self.config.bound * (1 - 1e-3)  # a margin for the round trip through the solver
        if np.abs(vertices).max() > bound:
            clamped = np.clip(vertices, -bound, bound)
            self.opt["u"] = self.ls.to_differential(self.mi.Float(np.ascontiguousarray(clamped, np.float32).ravel()))

    def finite(self) -> bool:
        """Whether the vertices (and the albedo) are all finite: the NaN stop."""
        return bool(np.isfinite(self.vertices()).all()) and (self.photo is None or self.photo.finite())

    def vertices(self) -> np.ndarray:
        with self.dr.suspend_grad():
            flat = self.ls.from_differential(self.dr.detach(self.opt["u"]))
        return np.asarray(flat, np.float32).reshape(-1, 3)

    # -- one iteration --------------------------------------------------------------------------

    def _pose_variables(self, k: int, grad: bool) -> tuple[Any, Any]:
        mi, dr = self.mi, self.dr
        omega, tau = mi.Vector3f(*map(float, self.omega[k])), mi.Vector3f(*map(float, self.tau[k]))
        if grad:
            dr.enable_grad(omega, tau)
        return omega, tau

    def step(self, iteration: int, shape: bool, poses: bool, use_depth: bool, shape_iteration: int = -1) -> float:
        """Render every view, back-propagate, update; the summed loss (NaN when it diverged).

        ``shape_iteration``: the index of a shape iteration (-1: none); the photometric term, when
        there is one, moves the albedo from shape iteration 0, its detail from ``detail_after``, and
        the shape from ``albedo_iterations``.
        """
        mi, dr, cfg, pc = self.mi, self.dr, self.config, self.config.photometric
        total, pose_grads = 0.0, {}
        photo = self.photo is not None and shape and shape_iteration >= 0
        photo_shape = photo and shape_iteration >= pc.albedo_iterations
        detail = photo and shape_iteration >= pc.detail_after
        for k in range(len(self.views)):
            u = self.opt["u"] if shape else dr.detach(self.opt["u"])
            points = dr.unravel(mi.Point3f, self.ls.from_differential(u))
            pose_k = poses and k in self.omega
            if k in self.omega:
                omega, tau = self._pose_variables(k, pose_k)
                points = move_vertices(mi, dr, points, self.views.T[k], omega, tau)
            self.r.set_vertices(points)
            seed = cfg.seed + iteration * len(self.views) + k
            coverage = self.r.silhouette(k, cfg.spp, seed)
            loss = dr.mean(dr.square(coverage - self.targets[k]), axis=None)
            if photo:
                loss = loss + self.photo.loss(k, points, coverage, photo_shape, detail, seed)
            if use_depth:
                z, hit = self.r.depth(k)
                residual = dr.abs(z - self.depths[k])
                used = hit & (self.depths[k] > 0) & (residual < cfg.depth_truncation)
                loss = loss + cfg.depth_weight * dr.sum(dr.select(used, residual, 0.0)) / self.pixels
            if shape or pose_k:
                dr.backward(loss)
            total += float(loss.array[0] if hasattr(loss, "array") else loss)
            if pose_k:
                pose_grads[k] = (np.asarray(dr.grad(omega), np.float64).ravel(), np.asarray(dr.grad(tau), np.float64).ravel())
        regularizer = self.photo.regularizer(detail) if photo else None
        if regularizer is not None:
            dr.backward(regularizer)
            total += float(regularizer.array[0] if hasattr(regularizer, "array") else regularizer)
        if not math.isfinite(total):
            return float("nan")
        if photo:
            self.photo.step()
        if shape:
            self.opt.step()
            self._keep_inside()
        if poses:
            self._pose_step(pose_grads, iteration)
        return total

    def _pose_step(self, grads: dict[int, tuple[np.ndarray, np.ndarray]], iteration: int) -> None:
        """Adam on the corrections, each change limited to the step-size limit."""
        p = self.config.poses
        if not hasattr(self, "_moments"):
            self._moments = {k: [np.zeros(6), np.zeros(6), 0] for k in self.pose_views}
        limits = np.array([np.radians(p.max_rotation_step_deg)] * 3 + [p.max_translation_step] * 3)
        for k, (g_omega, g_tau) in grads.items():
            m, v, n = self._moments[k]
            g = np.concatenate([g_omega, g_tau])
            n += 1
            m[:] = 0.9 * m + 0.1 * g
            v[:] = 0.999 * v + 0.001 * g * g
            update = self.pose_lr * (m / (1 - 0.9 ** n)) / (np.sqrt(v / (1 - 0.999 ** n)) + 1e-12)
            update *= min(1.0, float(np.min(limits / np.maximum(np.abs(update), 1e-30))))
            self._moments[k][2] = n
            self.omega[k] = self.omega[k] - update[:3]
            self.tau[k] = self.tau[k] - update[3:]

    # -- state ----------------------------------------------------------------------------------

    def cameras(self, state: RefineState | None = None) -> np.ndarray:
        """The given cameras corrected by the current pose corrections (or those of ``state``)."""
        omega, tau = (self.omega, self.tau) if state is None else (state.omega, state.tau)
        T = self.views.T.copy()
        for k in omega:
            T[k] = correct(T[k], omega[k], tau[k])
        return T

    def snapshot(self) -> RefineState:
        return RefineState(self.vertices(), self.faces, {k: v.copy() for k, v in self.omega.items()},
                           {k: v.copy() for k, v in self.tau.items()},
                           None if self.photo is None else self.photo.albedo.numpy())

    def restore(self, state: RefineState, lr: float) -> None:
        self.omega = {k: v.copy() for k, v in state.omega.items()}
        self.tau = {k: v.copy() for k, v in state.tau.items()}
        self._moments = {k: [np.zeros(6), np.zeros(6), 0] for k in self.pose_views}
        self.set_shape(state.vertices, state.faces, lr, state.albedo)

    def score(self) -> Score:
        """Score of the current state on the (refinement-resolution) views, corrected cameras."""
        views = self.views.with_cameras(self.cameras())
        score = score_mesh(self.r, self.vertices(), self.faces, views)
        self.r.set_views(self.views.K, self.views.T, self.views.size)  # back to the given cameras
        return score

    def photometric_error(self) -> float | None:
        """The guard's photometric error of the current state (None without the term): colour at
        ``photometric.score_spp`` with fixed seeds, composited with the coverage at as many samples."""
        if self.photo is None:
            return None
        vertices, spp = self.vertices(), self.config.photometric.score_spp
        self.r.set_mesh(vertices, self.faces)
        with self.dr.suspend_grad():
            coverage = [np.asarray(self.r.silhouette(k, spp, seed=k), np.float32) for k in range(len(self.views))]
        return self.photo.error(coverage, vertices)


def _objective(score: Score, photometric: float | None, config: RefineConfig) -> float:
    """What the guard maximizes: mask IoU - depth_weight × depth MAE (- score_weight × the RGB error)."""
    penalty = 0.0 if photometric is None else config.photometric.score_weight * photometric
    return score.objective(config.depth_weight) - penalty


@dataclass
class _Guard:
    """The best state met so far and the step sizes: what the guard of step 4 remembers."""

    best: RefineState
    best_score: Score
    lr: float
    rollbacks: int = 0
    best_photometric: float | None = None
    """The best state's photometric error (None without the term)."""

    def check(self, problem: _Problem, config: RefineConfig) -> None:
        """Keep the current state when it scores no worse than the best (:func:`_objective`); else
        roll back to the best (shape, poses, albedo) with halved step sizes."""
        score, photometric = problem.score(), problem.photometric_error()
        if _objective(score, photometric, config) >= _objective(self.best_score, self.best_photometric, config):
            self.best, self.best_score, self.best_photometric = problem.snapshot(), score, photometric
        else:
            self.rollbacks += 1
            self.lr *= 0.5
            problem.pose_lr *= 0.5
            if problem.photo is not None:
                problem.photo.halve_lr()
            problem.restore(self.best, self.lr)


@dataclass
class _Optimization:
    """What the optimization left: the best state, and how it got there."""

    best: RefineState
    iterations: int
    """Iterations run (up to the one that diverged)."""
    rollbacks: int
    losses: list[float]
    diverged: bool
    """A NaN stopped it at iteration ``iterations``."""
    first_photometric: float | None = None
    """The start's photometric error (None without the term)."""
    best_photometric: float | None = None
    """The best state's photometric error."""


def _schedule(config: RefineConfig) -> list[tuple[bool, int]]:
    """(shape?, index within its phase) of every iteration: the pose-only ones, then the shape ones."""
    poses_first = config.poses.iterations_before if config.poses.enabled else 0
    return [(False, i) for i in range(poses_first)] + [(True, i) for i in range(config.iterations)]


def _optimize(problem: _Problem, config: RefineConfig, use_depth: bool,
              on_iteration: Callable[[int, float], None] | None) -> _Optimization:
    """Steps 2-4 of the module docstring: the schedule of pose and shape iterations, remeshing,
    and the guard's checks every ``check_every`` iterations."""
    first_photometric = problem.photometric_error()
    guard = _Guard(problem.snapshot(), problem.score(), config.lr, best_photometric=first_photometric)
    losses: list[float] = []
    schedule = _schedule(config)
    for n, (shape, i) in enumerate(schedule, start=1):
        poses = config.poses.enabled and (not shape or config.poses.joint)
        loss = problem.step(n, shape, poses, use_depth and (not shape or i >= config.depth_start), i if shape else -1)
        if not math.isfinite(loss) or not problem.finite():
            return _Optimization(guard.best, n, guard.rollbacks, losses, True, first_photometric)
        losses.append(loss)
        if on_iteration is not None:
            on_iteration(n, loss)
        if shape and config.remesh_every and (i + 1) % config.remesh_every == 0 and i + 1 < config.iterations:
            problem.set_shape(*remesh(problem.vertices(), problem.faces, config.remesh_edge), guard.lr)
        if n % config.check_every == 0 or n == len(schedule):
            guard.check(problem, config)
    return _Optimization(guard.best, len(schedule), guard.rollbacks, losses, False, first_photometric,
                         guard.best_photometric)


def _rejection(state: RefineState, after: Score, before: Score, config: RefineConfig,
               run: _Optimization) -> str | None:
    """Step 5: why the refined ``state`` (scoring ``after``) is not kept, or None when it is."""
    if not np.all(np.abs(state.vertices) <= config.bound):
        return f"left the padded cube |x| <= {config.bound:g}"
    if not _objective(after, run.best_photometric, config) > _objective(before, run.first_photometric, config):
        return "the reprojection score did not improve"
    return None


def _colors(run: _Optimization, vertices: np.ndarray) -> np.ndarray | None:
    """sRGB (V, 3) of the best state's albedo at ``vertices`` (nearest vertex), None without one."""
    best = run.best
    if best.albedo is None or run.diverged:
        return None
    return linear_to_srgb(transfer_albedo(best.vertices, best.albedo, np.asarray(vertices, np.float32)))


def refine_mesh(
    vertices: np.ndarray, faces: np.ndarray, views: ObservedViews, config: RefineConfig | None = None,
    renderer: DiffRenderer | None = None, on_iteration: Callable[[int, float], None] | None = None,
) -> RefineResult:
    """Refine a mesh (normalized frame) against ``views``; see the module docstring.

    ``renderer``: a :class:`render.inverse.diffrender.DiffRenderer` to reuse (one is made otherwise);
    ``on_iteration(i, loss)`` is called after each iteration (progress bars).
    """
    config = config or RefineConfig()
    vertices, faces = np.asarray(vertices, np.float32), np.asarray(faces, np.int64)
    check_mesh(vertices, faces)
    config.check_views(len(views))
    if config.photometric.enabled and views.rgb is None:
        raise InputError("the photometric term needs the views' images, and these views have none "
                         "(refine with the images, or without the photometric term)")
    start = time.perf_counter()
    renderer = renderer or DiffRenderer(config.variant)
    before = score_mesh(renderer, vertices, faces, views)
    small = views.downsampled(config.resolution)
    prepared = prepare_start_mesh(vertices, faces, config)
    renderer.set_views(small.K, small.T, small.size)
    problem = _Problem(renderer, small, *prepared, config)
    run = _optimize(problem, config, config.use_depth and small.depth is not None, on_iteration)
    kept_input = RefineResult(
        vertices=vertices, faces=faces, T=views.T.copy(), accepted=False, reason="", before=before, after=None,
        iterations=run.iterations, rollbacks=run.rollbacks, losses=run.losses, seconds=0.0,
        prepared_vertices=len(prepared[0]), photometric_before=run.first_photometric)
    if run.diverged:
        return replace(kept_input, reason=f"NaN at iteration {run.iterations}",
                       seconds=time.perf_counter() - start)
    best, T = run.best, problem.cameras(run.best)
    after = score_mesh(renderer, best.vertices, best.faces, views.with_cameras(T))
    reason = _rejection(best, after, before, config, run)
    if reason is not None:
        return replace(kept_input, reason=reason, after=after, seconds=time.perf_counter() - start,
                       colors=_colors(run, vertices), photometric_after=run.best_photometric)
    return replace(kept_input, vertices=best.vertices, faces=best.faces.astype(np.int64), T=T, accepted=True,
                   reason="improved", after=after, seconds=time.perf_counter() - start,
                   colors=_colors(run, best.vertices), photometric_after=run.best_photometric)


def refine_with_progress(vertices: np.ndarray, faces: np.ndarray, views: ObservedViews, config: RefineConfig,
                         progress: bool = True) -> RefineResult:
    """:func:`refine_mesh` with a progress bar over the iterations showing the loss."""
    total = len(_schedule(config))
    with tqdm(total=total, desc="refine", unit="it", disable=not progress) as bar:
        def on_iteration(i: int, loss: float) -> None:
            bar.set_postfix_str(f"loss {loss:.4f}")
            bar.update()

        return refine_mesh(vertices, faces, views, config, on_iteration=on_iteration)
