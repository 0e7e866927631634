"""Seconds per object: mesh extraction (MISE vs the dense grid) and metrics (KD-tree vs brute force).

The metrics' nearest neighbours (``recon.nearest`` since issue 42) are timed beside brute force.
The scipy KD-tree of the code before issue 42 (``recon.metrics.nearest_neighbors_scipy``) is timed
with its build options (``recon.metrics.KDTREE_OPTIONS``) beside scipy's default, on a good
prediction and on a poor one: a sphere enclosing the object, whose surface points are almost
equidistant from the ground-truth points inside it (the case that dominates a study's evaluation
at CPU scale). ``bench_metrics.py`` times all the metrics before and after issue 42.

Both sides run in the same process on the same inputs. The "network" is a small random MLP that
adds ripples to a torus, so queries cost about what a decoder's do; set ``--mlp-width 0`` to time
the analytic field alone. Brute-force nearest neighbours run on a subsample (``--brute-points``)
and are extrapolated quadratically to the full 100k x 100k, which is stated in the output.

    .venv/bin/python benchmarks/bench_extraction.py [--repeats 3]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
import trimesh
from scipy.spatial import cKDTree

from recon.extraction import ExtractionConfig, dense_config, extract_mesh
from recon.metrics import (
    KDTREE_OPTIONS,
    GroundTruth,
    MetricsConfig,
    evaluate_mesh,
    iou,
    mesh_occupancy,
    nearest_neighbors,
    nearest_neighbors_brute,
    sample_surface,
)


def rippled_torus_field(width: int, seed: int = 0):
    """Torus SDF-like logits plus a small random MLP (the cost of a network decoder)."""
    gen = torch.Generator().manual_seed(seed)
    mlp = None
    if width:
        mlp = torch.nn.Sequential(
            torch.nn.Linear(3, width), torch.nn.ReLU(), torch.nn.Linear(width, width), torch.nn.ReLU(),
            torch.nn.Linear(width, 1),
        )
        for p in mlp.parameters():
            p.data = 0.1 * torch.randn(p.shape, generator=gen)

    def field(points: torch.Tensor) -> torch.Tensor:
        ring = torch.sqrt(points[:, 0] ** 2 + points[:, 2] ** 2) - 0.3
        logits = 50.0 * (0.1 - torch.sqrt(ring**2 + points[:, 1] ** 2))
        return logits + (mlp(points)[:, 0] if mlp is not None else 0.0)

    return field


def timed(fn, repeats: int):
    best, out = float("inf"), None
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - start)
    return best, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--mlp-width", type=int, default=128)
    parser.add_argument("--brute-points", type=int, default=4000)
    args = parser.parse_args()
    torch.set_num_threads(max(1, torch.get_num_threads()))
    field = rippled_torus_field(args.mlp_width)
    cfg = ExtractionConfig()

    print(f"torch threads: {torch.get_num_threads()}; grid {cfg.resolution_0} -> {cfg.cells} cells")
    t_mise, mise = timed(lambda: extract_mesh(field, cfg), args.repeats)
    t_dense, dense = timed(lambda: extract_mesh(field, dense_config(cfg)), args.repeats)
    probe = np.random.default_rng(0).uniform(-0.55, 0.55, (100_000, 3))
    agreement = iou(mesh_occupancy(mise.mesh, probe), mesh_occupancy(dense.mesh, probe))
    print("extraction (s/object, best of %d):" % args.repeats)
    print(f"  MISE   {t_mise:7.3f} s  {mise.n_queries:>9,d} queries  {len(mise.mesh.faces):,d} faces")
    print(f"  dense  {t_dense:7.3f} s  {dense.n_queries:>9,d} queries  {len(dense.mesh.faces):,d} faces")
    print(f"  speed-up x{t_dense / t_mise:.1f}, queries x{dense.n_queries / mise.n_queries:.1f} fewer, "
          f"IoU(MISE, dense) = {agreement:.5f}")

    # Metrics on the dense mesh against ground truth from the MISE mesh (100k points each).
    gt_points, gt_normals = sample_surface(mise.mesh, 100_000, seed=1)
    truth = GroundTruth(probe.astype(np.float32), mesh_occupancy(mise.mesh, probe),
                        gt_points.astype(np.float32), gt_normals.astype(np.float32))
    mcfg = MetricsConfig()
    t_metrics, _ = timed(lambda: evaluate_mesh(dense.mesh, truth, mcfg), args.repeats)
    pred_points, _ = sample_surface(dense.mesh, 100_000, seed=0)
    n = args.brute_points
    t_kd, _ = timed(lambda: (nearest_neighbors(pred_points[:n], gt_points[:n]),
                             nearest_neighbors(gt_points[:n], pred_points[:n])), args.repeats)
    t_brute, _ = timed(lambda: (nearest_neighbors_brute(pred_points[:n], gt_points[:n]),
                                nearest_neighbors_brute(gt_points[:n], pred_points[:n])), 1)
    t_kd_full, _ = timed(lambda: (nearest_neighbors(pred_points, gt_points),
                                  nearest_neighbors(gt_points, pred_points)), args.repeats)
    brute_full = t_brute * (100_000 / n) ** 2
    print("metrics (s/object):")
    print(f"  all OccNet metrics, 100k points, KD-tree: {t_metrics:.3f} s (IoU on 100k points included)")
    print(f"  nearest neighbours both ways, {n:,d} points: KD-tree {t_kd:.4f} s, brute force {t_brute:.3f} s "
          f"(x{t_brute / t_kd:.0f})")
    print(f"  at 100k points: KD-tree {t_kd_full:.3f} s, brute force ~{brute_full:.0f} s extrapolated (n^2) "
          f"(x{brute_full / t_kd_full:.0f})")

    # KD-tree build options, side by side: the good prediction and a sphere enclosing the torus.
    blob_points, _ = sample_surface(trimesh.creation.icosphere(subdivisions=6, radius=0.45), 100_000, seed=2)
    print("nearest neighbours both ways, 100k points, KD-tree build options:")
    for name, pred in (("good prediction (dense mesh)", pred_points), ("poor prediction (enclosing sphere)", blob_points)):
        times = {}
        for label, options in (("scipy default", {}), ("ours", KDTREE_OPTIONS)):
            times[label], _ = timed(lambda: (cKDTree(gt_points, **options).query(pred, k=1, workers=-1)[0].sum()
                                                + cKDTree(pred, **options).query(gt_points, k=1, workers=-1)[0].sum()),
                                       args.repeats)
        print(f"  {name}: scipy default {times['scipy default']:.3f} s, ours {times['ours']:.3f} s "
              f"(default / ours = x{times['scipy default'] / times['ours']:.2f})")


if __name__ == "__main__":
    main()
