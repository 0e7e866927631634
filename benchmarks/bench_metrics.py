"""Seconds per object of OccNet's metrics (``recon.metrics.evaluate_mesh``): the code before issue 42
(scipy KD-trees built per call, queries and winding numbers in the given order) beside today's
(``recon.nearest``: a tree with oriented leaf bounds, queries in Morton order, the ground truth's
tree built once per object; winding numbers in Morton order), on the same
predictions in the same process, with identical values checked.

Ground truth as a data set's: a procedural chair's ``points.npz`` (100k uniform points) and
``pointcloud.npz`` (100k surface samples, float16 as stored). Predictions, 100k samples each (the
protocol's): a good one (marching cubes of the ground truth), the ground-truth mesh itself (a few
large faces: the winding number's slow case), poor ones (a smooth sphere enclosing the
object, as a poorly trained OccNet; a noisy blob of ~150k faces, as a 1-view 3D43D prediction),
a tiny sphere far from most of the object, and an empty one.

    .venv/bin/python benchmarks/bench_metrics.py [--repeats 2]

Each figure is the best of ``--repeats`` runs; the load average is printed beside it.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np
import trimesh
from skimage.measure import marching_cubes

from recon.extraction import empty_mesh
from recon.metrics import GroundTruth, MetricsConfig, evaluate_mesh
from render.groundtruth import GroundTruthConfig, compute_ground_truth, normalize_mesh, winding_numbers
from render.shapes import generate


def blob(cells: int = 128, radius: float = 0.45, noise: float = 0.0, seed: int = 0) -> trimesh.Trimesh:
    """Marching cubes of a sphere's signed distance (plus smoothed noise) in the padded cube."""
    from scipy.ndimage import gaussian_filter

    axis = np.linspace(-0.55, 0.55, cells + 1)
    x, y, z = np.meshgrid(axis, axis, axis, indexing="ij")
    field = radius - np.sqrt(x**2 + y**2 + z**2)
    if noise:
        bumps = gaussian_filter(np.random.default_rng(seed).standard_normal(field.shape), 2.0)
        field += noise * bumps / bumps.std()
    vertices, faces, _, _ = marching_cubes(field, 0.0, spacing=(axis[1] - axis[0],) * 3)
    return trimesh.Trimesh(vertices - 0.55, faces, process=False)


def extracted(mesh: trimesh.Trimesh, cells: int = 96) -> trimesh.Trimesh:
    """Marching cubes of the winding number of ``mesh`` on a grid of the padded cube: a good
    prediction, with a network's kind of small triangles."""
    axis = np.linspace(-0.55, 0.55, cells + 1)
    grid = np.stack(np.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)
    field = winding_numbers(mesh.vertices, mesh.faces, grid).reshape((cells + 1,) * 3) - 0.5
    vertices, faces, _, _ = marching_cubes(field, 0.0, spacing=(axis[1] - axis[0],) * 3)
    return trimesh.Trimesh(vertices - 0.55, faces, process=False)


def predictions(truth_mesh: trimesh.Trimesh) -> dict[str, trimesh.Trimesh]:
    tiny = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    tiny.apply_translation((0.3, 0.3, 0.3))
    return {
        "good (marching cubes of the truth)": extracted(truth_mesh),
        "the ground-truth mesh (large faces)": truth_mesh,
        "poor: sphere enclosing the object": blob(128, 0.45),
        "poor: noisy blob": blob(128, 0.4, noise=0.03),
        "tiny sphere off the object": tiny,
        "empty": empty_mesh(),
    }


def timed(fn, repeats: int):
    """(wall seconds, CPU seconds of all threads) of the fastest of ``repeats`` calls, and its result."""
    best, cpu, out = float("inf"), 0.0, None
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        out = fn()
        if time.perf_counter() - start < best:
            best, cpu = time.perf_counter() - start, time.process_time() - start_cpu
    return best, cpu, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--category", default="chair")
    args = parser.parse_args()
    mesh = generate(args.category, 0)
    unit, _, _ = normalize_mesh(mesh)
    gt = compute_ground_truth(mesh, GroundTruthConfig(), np.random.default_rng(0))
    config = MetricsConfig()
    print(f"machine: {os.cpu_count()} cores; ground truth: procedural {args.category} 0, "
          f"{len(gt.points):,d} uniform points, {len(gt.surface_points):,d} surface samples; "
          f"{config.n_surface_points:,d} samples per prediction; best of {args.repeats}")
    evaluate_mesh(predictions(unit)["poor: noisy blob"], GroundTruth(gt.points.astype(np.float32), gt.occupancies,
                  gt.surface_points.astype(np.float32), gt.surface_normals.astype(np.float32)), config)  # compiled or loaded
    print("seconds per object, wall (CPU of all threads)")
    print(f"{'prediction':36s} {'faces':>8s} {'before':>15s} {'now':>15s} {'speed-up':>8s}  identical  load (1 min)")
    total_old = total_new = 0.0
    for name, prediction in predictions(unit).items():
        # a fresh GroundTruth per side: the fast path's tree is built inside its timing
        def truth() -> GroundTruth:
            return GroundTruth(gt.points.astype(np.float32), gt.occupancies, gt.surface_points.astype(np.float32),
                               gt.surface_normals.astype(np.float32))
        t_old, c_old, old = timed(lambda: evaluate_mesh(prediction, truth(), config, reference=True), args.repeats)
        t_new, c_new, new = timed(lambda: evaluate_mesh(prediction, truth(), config), args.repeats)
        total_old, total_new = total_old + t_old, total_new + t_new
        print(f"{name:36s} {len(prediction.faces):8,d} {t_old:6.3f} ({c_old:6.3f}) {t_new:6.3f} ({c_new:6.3f}) "
              f"{t_old / t_new:7.1f}x  {str(old == new):9s}  {os.getloadavg()[0]:.2f}", flush=True)
    print(f"{'all predictions':36s} {'':8s} {total_old:6.3f} {'':8s} {total_new:6.3f} {'':8s} {total_old / total_new:7.1f}x")


if __name__ == "__main__":
    main()
