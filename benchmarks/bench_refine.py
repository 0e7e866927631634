"""Refinement cost: our render-and-compare loop beside a bare differentiable ``mi.render`` loop.

Setting (issue 10): 5 views, a ~5k-vertex start (an icosphere) refined onto a procedural target,
the default schedule (100 iterations, 4 spp, silhouettes, depth from iteration 50), 2 cores.
Printed side by side in one run:

* bare: per view ``mi.render`` of the silhouette + ``dr.backward`` of its squared error (the
  projective integrator's cost alone), at 64² and 128²;
* ours: one refinement iteration per view (Large Steps, pose-free), silhouettes only and with the
  depth ray cast, at 64² and 128²;
* the first iteration (JIT compilation) against the steady state;
* one whole object with the default schedule: in process (``refine_mesh``) and as the whole
  ``3d43d refine`` process a user runs (start-up, mesh and view loading, writing included);
* the reprojection score of one object (5 views); peak resident memory;
* the photometric schedule (``RefineConfig.photometric``, the ``rgb`` inputs) beside it: one
  iteration per view at 64² and 128² (silhouette + colour pass, albedo and shape derivatives),
  one whole object with the default schedule at 64², and the peak memory again.

Usage: ``python benchmarks/bench_refine.py [--views 5] [--rounds 3]``
"""

from __future__ import annotations

import argparse
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import trimesh


def _cameras(size: int, count: int):
    from render import cameras

    K = cameras.intrinsics_from_fov(49.13, size, size)
    azimuth = np.linspace(0, 360, count, endpoint=False)
    elevation = np.linspace(10, 40, count)
    eyes = cameras.spherical_to_position(azimuth, elevation, np.full(count, 1.6))
    return np.repeat(K[None], count, axis=0), cameras.look_at_batch(eyes)


def _target() -> trimesh.Trimesh:
    import render.shapes as shapes
    from render.groundtruth import normalize_mesh

    return normalize_mesh(shapes.generate("sofa", 3))[0]


def _median_time(fn, rounds: int) -> float:
    times = []
    for _ in range(rounds):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--views", type=int, default=5)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()

    import drjit as dr

    from render.inverse.diffrender import DiffRenderer
    from render.inverse.preparation import prepare_start_mesh
    from render.inverse.photometric import PhotometricConfig
    from render.inverse.refine import RefineConfig, _Problem, refine_mesh
    from render.inverse.score import score_mesh

    renderer = DiffRenderer()
    mi = renderer.mi
    target = _target()
    start_mesh = trimesh.creation.icosphere(5, radius=0.3)  # 10242 vertices, simplified to ~5k
    print(f"machine: {dr.thread_count()} Dr.Jit threads, variant {mi.variant()}; start mesh "
          f"{len(start_mesh.vertices)} vertices, {args.views} views")
    rows = []
    photometric = RefineConfig(use_depth=False, photometric=PhotometricConfig(enabled=True))
    for size in (64, 128):
        K, T = _cameras(size, args.views)
        views = _with_images(renderer.observe(target.vertices, target.faces, K, T, (size, size)), target, K, T, size)
        prepared = prepare_start_mesh(start_mesh.vertices, start_mesh.faces, RefineConfig())
        renderer.set_views(K, T, (size, size))
        renderer.set_mesh(*prepared)
        base = mi.Float(np.ascontiguousarray(prepared[0], np.float32).ravel())
        goal = [mi.TensorXf(m) for m in views.masks]

        def bare() -> None:
            for k in range(args.views):
                positions = mi.Float(base)
                dr.enable_grad(positions)
                renderer.set_vertices(dr.unravel(mi.Point3f, positions))
                loss = dr.mean(dr.square(renderer.silhouette(k, 4, k) - goal[k]), axis=None)
                dr.backward(loss)
                dr.eval(dr.grad(positions))

        cold = time.perf_counter()
        bare()  # the first call compiles the kernels (Dr.Jit caches them on disk for later processes)
        cold = (time.perf_counter() - cold) / args.views
        t_bare = _median_time(bare, args.rounds) / args.views
        for depth in (False, True):
            problem = _Problem(renderer, views, *prepared, RefineConfig())
            first = time.perf_counter()
            problem.step(0, True, False, depth)
            first = time.perf_counter() - first
            counter = iter(range(1, 10_000))
            t_ours = _median_time(lambda: problem.step(next(counter), True, False, depth), args.rounds) / args.views
            rows.append((size, "sil + depth" if depth else "silhouette", t_bare, t_ours, first, cold))
        problem = _Problem(renderer, views, *prepared, photometric)
        first = time.perf_counter()
        problem.step(0, True, False, False, 1000)
        first = time.perf_counter() - first
        counter = iter(range(1, 10_000))
        t_ours = _median_time(lambda: problem.step(next(counter), True, False, False, 1000), args.rounds) / args.views
        rows.append((size, "sil + rgb", t_bare, t_ours, first, cold))
    print("\nper view and iteration (median of rounds)")
    print(f"{'size':>5} {'terms':<12} {'bare render+backward':>21} {'ours':>9} {'ours/bare':>10} "
          f"{'first bare view (JIT)':>22} {'our first iteration':>20}")
    for size, terms, t_bare, t_ours, first, cold in rows:
        print(f"{size:>4}² {terms:<12} {1e3 * t_bare:>18.1f} ms {1e3 * t_ours:>6.1f} ms {t_ours / t_bare:>9.2f}x "
              f"{cold:>20.2f} s {first:>18.2f} s")

    K, T = _cameras(64, args.views)
    views = renderer.observe(target.vertices, target.faces, K, T, (64, 64))
    start = time.perf_counter()
    cpu = time.process_time()
    result = refine_mesh(start_mesh.vertices, start_mesh.faces, views, RefineConfig(), renderer)
    in_process, in_cpu = time.perf_counter() - start, time.process_time() - cpu
    t_score = _median_time(lambda: score_mesh(renderer, result.vertices, result.faces, views), args.rounds)

    tmp = Path(tempfile.mkdtemp(prefix="bench_refine."))
    _write_object(tmp, target, K, T, views)
    start_mesh.export(tmp / "start.ply")
    command = [str(Path(sys.executable).with_name("3d43d")), "refine", str(tmp / "start.ply"), "--views", str(tmp / "object"),
               "-o", str(tmp / "refined.ply"), "--no-progress"]
    start = time.perf_counter()
    subprocess.run(command, check=True, capture_output=True)
    whole = time.perf_counter() - start
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"\none object, default schedule ({result.iterations} iterations, {result.prepared_vertices} vertices, "
          f"{args.views} views at 64²): in process {in_process:.1f} s wall ({in_cpu:.1f} s CPU), "
          f"whole `3d43d refine` process {whole:.1f} s (x{whole / in_process:.2f}); mask IoU "
          f"{result.before.mask_iou:.3f} -> {result.after.mask_iou:.3f}")
    print(f"reprojection score of one object ({args.views} views at 64²): {1e3 * t_score:.1f} ms")
    print(f"peak resident memory of this process: {peak:.0f} MiB")

    views = _with_images(views, target, K, T, 64)
    for name, cfg in (("silhouettes only", RefineConfig(use_depth=False)), ("photometric (rgb)", photometric)):
        start = time.perf_counter()
        result = refine_mesh(start_mesh.vertices, start_mesh.faces, views, cfg, renderer)
        print(f"one object, default schedule, {name}: {time.perf_counter() - start:.1f} s wall "
              f"({result.iterations} iterations, {args.views} views at 64²), {result.outcome}")
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(f"peak resident memory after the photometric rows: {peak:.0f} MiB")


def _with_images(views, mesh: trimesh.Trimesh, K, T, size: int):
    """``views`` with the colour images of ``mesh`` rendered by our renderer (studio, grey, white background)."""
    import dataclasses

    from render.meshes import PreparedMesh, srgb_to_linear
    from render.renderer import RenderConfig, Renderer
    from render.viewpoints import Viewpoints

    vertices = np.asarray(mesh.vertices, np.float32)
    grey = np.broadcast_to(srgb_to_linear(np.array([0.7, 0.7, 0.7])), vertices.shape).astype(np.float32)
    prepared = PreparedMesh(vertices, np.asarray(mesh.faces, np.uint32), grey, np.zeros(3), 1.0, "<bench>")
    zeros = np.zeros(len(T))
    result = Renderer(RenderConfig(width=size, height=size, scene="studio")).render(
        prepared, views=Viewpoints(T, zeros, zeros, zeros), K=K)
    return dataclasses.replace(views, rgb=srgb_to_linear(result.rgb / 255.0).astype(np.float32),
                               background=srgb_to_linear(np.ones(3)).astype(np.float32), lighting="studio")


def _write_object(tmp: Path, mesh: trimesh.Trimesh, K, T, views) -> None:
    """An object folder (cameras.json, mask/, depth/) of the target for the whole-process row."""
    import json

    from PIL import Image

    folder = tmp / "object"
    (folder / "mask").mkdir(parents=True)
    (folder / "depth").mkdir()
    for k in range(len(K)):
        Image.fromarray((views.masks[k] * 255).astype(np.uint8)).save(folder / "mask" / f"{k:03d}.png")
        np.savez(folder / "depth" / f"{k:03d}.npz", depth=views.depth[k])
    doc = {"frame": "opencv", "coordinates": "normalized", "image_size": list(views.size),
           "views": [{"file": f"img/{k:03d}.png", "K": K[k].tolist(), "T": T[k].tolist()} for k in range(len(K))]}
    (folder / "cameras.json").write_text(json.dumps(doc))


if __name__ == "__main__":
    main()
