"""Data-set throughput: shape generation, ground truth and rendering, each in objects per minute,
for the default study settings (13 categories, 24 views at 64x64, r2n2 viewpoints, 100k points
per ground-truth file); and winding-number labelling vs trimesh's ``contains`` on the same points.
Ground truth is timed twice on the same meshes, the code before issue 42 (``reference=True``: one
winding-number call per point set, queries in the given order) beside today's (one call for both
sets, queries in Morton order), and their arrays are checked to be identical.

    .venv/bin/python benchmarks/bench_dataset.py [--seeds 2]

Everything is measured side by side in one run on this machine (one process, all its threads);
the load average is printed with each figure.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import trimesh

from pipelines.dataset import DatasetConfig, new_renderer
from render.groundtruth import GroundTruth, ground_truth_normalized, normalize_mesh, occupancy, sample_uniform
from render.renderer import object_seed
from render.shapes import CATEGORIES, generate


def _rate(seconds: float, n: int) -> str:
    return f"{60.0 * n / seconds:8.1f} objects/min ({1000 * seconds / n:7.1f} ms/object)"


def _load() -> str:
    return f"load {os.getloadavg()[0]:.2f}"


def _same(a: GroundTruth, b: GroundTruth) -> bool:
    return all(np.array_equal(getattr(a, f), getattr(b, f)) and getattr(a, f).dtype == getattr(b, f).dtype
               for f in GroundTruth.__dataclass_fields__)


def ground_truth_side_by_side(meshes: list[trimesh.Trimesh], config) -> tuple[float, list[GroundTruth]]:
    """Seconds of the ground truth of ``meshes`` before issue 42 and today (alternating per object,
    so both see the same load), and today's arrays; raises when they differ."""
    seconds = {True: 0.0, False: 0.0}
    out = []
    for i, mesh in enumerate(meshes):
        unit, loc, scale = normalize_mesh(mesh)
        results = {}
        for reference in (True, False) if i % 2 == 0 else (False, True):
            t = time.perf_counter()
            results[reference] = ground_truth_normalized(unit.vertices, unit.faces, loc, scale, config,
                                                         np.random.default_rng(i), reference=reference)
            seconds[reference] += time.perf_counter() - t
        if not _same(results[True], results[False]):
            raise SystemExit(f"object {i}: today's ground truth differs from the code before issue 42")
        out.append(results[False])
    n = len(meshes)
    print(f"  ground truth, before issue 42: {_rate(seconds[True], n)}   {_load()}")
    print(f"  ground truth, today          : {_rate(seconds[False], n)}   {_load()}  "
          f"(x{seconds[True] / seconds[False]:.2f}, identical arrays)   [3 x 100k points, fast winding number]")
    return seconds[False], out


def throughput(seeds: int) -> None:
    cfg = DatasetConfig()
    jobs = [(c, s) for c in CATEGORIES for s in range(seeds)]
    t = time.perf_counter()
    meshes = [generate(c, s) for c, s in jobs]
    t_shape = time.perf_counter() - t
    faces = np.array([len(m.faces) for m in meshes])
    n = len(jobs)
    print(f"{n} objects ({seeds} per category), {faces.min()}-{faces.max()} faces (median {int(np.median(faces))})")
    print(f"  shape generation : {_rate(t_shape, n)}   {_load()}")
    t_gt, gts = ground_truth_side_by_side(meshes, cfg.ground_truth)
    renderer = new_renderer(cfg)
    t = time.perf_counter()
    results = [renderer.render(m, seed=object_seed(0, c, f"{c}-{s:05d}")) for m, (c, s) in zip(meshes, jobs)]
    t_render = time.perf_counter() - t
    print(f"  rendering        : {_rate(t_render, n)}   [24 views, 64x64, {cfg.render.spp} spp]   {_load()}")
    total = (t_shape + t_gt + t_render) / n
    per_category = 40
    print(f"  all stages       : {_rate(total * n, n)}; the 13 x {per_category} study set takes about "
          f"{13 * per_category * total / 60:.1f} min in one process")
    occ = np.array([g.occupancies.mean() for g in gts])
    print(f"  occupancy of the uniform points: {occ.min():.4f}-{occ.max():.4f} (median {np.median(occ):.4f})")
    clipped = 0
    for res, g in zip(results, gts):
        probe = g.surface_points[::100].astype(np.float64)
        for K, T in zip(res.K, res.T):
            uv = (probe @ T[:, :3].T + T[:, 3]) @ K.T
            uv = uv[:, :2] / uv[:, 2:]
            clipped += bool((uv < 0).any() or (uv > 64).any())
    views = sum(len(r.T) for r in results)
    print(f"  r2n2 views whose object leaves the 64x64 frame: {clipped}/{views} ({100 * clipped / views:.1f}%)")


def winding_vs_contains() -> None:
    mesh = generate("lamp", 1)
    while len(mesh.faces) < 10_000:
        mesh = mesh.subdivide()
    unit, _, _ = normalize_mesh(mesh)
    assert unit.is_watertight
    points = sample_uniform(100_000, 0.1, np.random.default_rng(0)).astype(np.float64)
    t = time.perf_counter()
    fast = occupancy(unit.vertices, unit.faces, points)
    t_fast = time.perf_counter() - t
    t = time.perf_counter()
    rays = trimesh.Trimesh(unit.vertices, unit.faces).contains(points)
    t_rays = time.perf_counter() - t
    print(f"100k uniform points, {len(unit.faces)}-face watertight mesh ({_load()}):")
    print(f"  igl.fast_winding_number : {t_fast:7.3f} s")
    print(f"  trimesh contains (rays) : {t_rays:7.3f} s   -> winding number {t_rays / t_fast:.1f}x faster")
    print(f"  agreement: {(fast == rays).mean() * 100:.3f}% (inside fraction {fast.mean():.4f})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seeds", type=int, default=2, help="objects per category (default: 2)")
    args = parser.parse_args()
    print(f"machine: {os.cpu_count()} cores; {_load()}")
    throughput(args.seeds)
    winding_vs_contains()


if __name__ == "__main__":
    main()
