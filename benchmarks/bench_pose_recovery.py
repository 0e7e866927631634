"""Pose recovery from the true shape: how many pose-only iterations put noisy cameras back.

Setting (the pose-noise study's): procedural objects of unseen categories, 5 r2n2 views at 64²
framed by the object's diagonal, views 1..4 turned by ``--deg`` degrees about a random axis and
moved by ``--fraction`` of their distance (view 0 exact), silhouettes + depth. The start is the
*true* mesh, so every error left is the optimizer's, not the learned shape's. Printed side by side
for each pose-only iteration count: the three mean camera errors of ``recon.metrics.pose_errors``
(rotation, centre, reprojection in pixels) as given and after, the reprojection mask IoU, and
the wall time. With degrees and per cent alone a half-converged correction can look worse than
none: a turn about a small object plus a sideways move barely changes its image.

Usage: ``python benchmarks/bench_pose_recovery.py [--objects bench,sofa,rifle] [--iterations 40,80,120]``
"""

from __future__ import annotations

import argparse
import time

import numpy as np


def _cameras(mesh, seed: int, size: int, count: int):
    from render import cameras
    from render.viewpoints import ViewpointConfig, sample_viewpoints

    K = cameras.intrinsics_from_fov(49.13, size, size)
    extent = mesh.vertices.max(axis=0) - mesh.vertices.min(axis=0)
    radius = 0.5 * float(np.linalg.norm(extent))
    views = sample_viewpoints(ViewpointConfig(kind="r2n2", count=count), seed, 2 * radius,
                              cameras.fit_distance(K, (size, size), radius))
    return np.repeat(K[None], count, axis=0), views.T


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", default="bench,sofa,rifle", help="procedural categories, one object each")
    parser.add_argument("--iterations", default="40,80,120", help="pose-only iteration counts to compare")
    parser.add_argument("--deg", type=float, default=3.0)
    parser.add_argument("--fraction", type=float, default=0.01)
    parser.add_argument("--size", type=int, default=64)
    args = parser.parse_args()

    import render.shapes as shapes
    from recon.metrics import pose_errors
    from render.inverse.diffrender import DiffRenderer
    from render.groundtruth import normalize_mesh, sample_surface
    from render.inverse.poses import perturb
    from render.inverse.refine import PoseConfig, RefineConfig, refine_mesh

    counts = [int(n) for n in args.iterations.split(",")]
    renderer = DiffRenderer("")
    print(f"pose recovery from the true shape: 5 views at {args.size}², views 1-4 off by {args.deg:g}° and "
          f"{100 * args.fraction:g}% of the distance; errors are means over the 5 views (rotation °, centre %, px)")
    print(f"{'object':<12} {'iterations':>10} {'rotation °':>11} {'centre %':>9} {'px':>7} {'mask IoU':>9} {'s':>6}")
    totals: dict[int, list[float]] = {n: [] for n in [0] + counts}
    for i, category in enumerate(args.objects.split(",")):
        mesh = normalize_mesh(shapes.generate(category, 100000 + i))[0]
        K, T = _cameras(mesh, i, args.size, 5)
        views = renderer.observe(mesh.vertices, mesh.faces, K, T, (args.size, args.size))
        rng = np.random.default_rng(i)
        noisy = T.copy()
        for k in range(1, 5):
            noisy[k] = perturb(T[k], args.deg, args.fraction, rng)
        points = sample_surface(np.asarray(mesh.vertices), np.asarray(mesh.faces), 2000, np.random.default_rng(0))[0]
        given = pose_errors(noisy, T, K, points)
        totals[0].append(given.pixels)
        print(f"{category:<12} {'given':>10} {given.rotation_deg:11.2f} {100 * given.centre:9.2f} {given.pixels:7.2f}")
        for n in counts:
            config = RefineConfig(iterations=0, poses=PoseConfig(enabled=True, iterations_before=n))
            start = time.perf_counter()
            result = refine_mesh(mesh.vertices, mesh.faces, views.with_cameras(noisy), config, renderer)
            seconds = time.perf_counter() - start
            after = pose_errors(result.T, T, K, points)
            score = result.after or result.before
            totals[n].append(after.pixels)
            print(f"{'':<12} {n:>10} {after.rotation_deg:11.2f} {100 * after.centre:9.2f} {after.pixels:7.2f} "
                  f"{score.mask_iou:9.3f} {seconds:6.1f}")
    base = float(np.mean(totals[0]))
    print("mean reprojection error: given " + f"{base:.2f} px; " + "; ".join(
        f"{n} iterations {np.mean(totals[n]):.2f} px (×{np.mean(totals[n]) / base:.3f} of given)" for n in counts))


if __name__ == "__main__":
    main()
