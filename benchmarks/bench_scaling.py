"""Scaling out, measured side by side: data-set building on the local pool and on Ray; DDP training
with 2 CPU processes against 1; the projected time of ShapeNet-sized data on N workers.

* ``dataset make`` of the same procedural objects (24 views at 64², ground truth) with
  ``--workers 2`` local processes and with 2 actors of a running local Ray instance (its
  start-up timed apart), best of ``--rounds``, objects per minute and Ray's overhead;
* ``3d43d train`` (``cpu`` preset, 3D43D) for ``--steps`` steps in one process and under
  ``torchrun --nproc-per-node 2`` (gloo), objects per second of the global batch;
* from the measured seconds per object: hours to build ShapeNet's ~44k objects on 1..64 workers.

Usage: ``python benchmarks/bench_scaling.py [--objects 24] [--steps 30] [--rounds 2]``
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from core.batch import threads_per_worker
from core.ray_executor import start_ray
from pipelines.dataset import DatasetConfig, make_dataset
from render.groundtruth import GroundTruthConfig

REPO = Path(__file__).resolve().parents[1]
SHAPENET_OBJECTS = 43_783  # ShapeNetCore v2 models in the 13 categories OccNet uses, approximately 44k


def build(cfg: DatasetConfig, root: Path, executor: str) -> float:
    shutil.rmtree(root, ignore_errors=True)
    start = time.perf_counter()
    summary = make_dataset(cfg, root, workers=2, progress=False, executor=executor)
    assert summary["failed"] == 0, summary
    return time.perf_counter() - start


def train_rate(data: Path, out: Path, steps: int, processes: int) -> float:
    shutil.rmtree(out, ignore_errors=True)
    flags = ["train", "--preset", "cpu", "--model", "3d43d", "--data", str(data), "--out", str(out),
             "--train.max_steps", str(steps), "--train.val_every", "100000", "--train.checkpoint_every", "100000",
             "--train.log_every", "1", "--no-progress", "--data.val_objects", "0"]
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    if processes == 1:
        cmd = [sys.executable, "-m", "pipelines.cli", *flags]
    else:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        env["OMP_NUM_THREADS"] = str(threads_per_worker(processes))
        cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", str(processes),
               "--master-addr", "127.0.0.1", "--master-port", str(port), "-m", "pipelines.cli", *flags]
    subprocess.run(cmd, env=env, check=True, capture_output=True)
    lines = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    rates = [m["objects_per_s"] for m in lines if m["split"] == "train"][2:]  # after warm-up steps
    return sum(rates) / len(rates)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--objects", type=int, default=24, help="objects of the data-set run")
    parser.add_argument("--steps", type=int, default=30, help="training steps of each DDP run")
    parser.add_argument("--rounds", type=int, default=2)
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench_scaling."))
    categories = ("car", "chair", "airplane")
    cfg = DatasetConfig(categories=categories, per_category=max(1, args.objects // len(categories)),
                        splits=(1.0, 0.0, 0.0),  # the default render: 24 r2n2 views at 64x64
                        ground_truth=GroundTruthConfig(n_uniform=100_000, n_training=100_000))
    n = cfg.per_category * len(categories)
    best = {"local": float("inf"), "ray": float("inf")}
    t0 = time.perf_counter()
    start_ray(None, 2)  # Ray's start-up, timed apart: paid once per command (or never, on a running cluster)
    ray_start = time.perf_counter() - t0
    for _ in range(args.rounds):
        for executor in best:
            best[executor] = min(best[executor], build(cfg, tmp / executor, executor))
    import ray

    ray.shutdown()
    print(f"machine: {os.cpu_count()} cores (load average {os.getloadavg()[0]:.1f}); {n} objects, 24 views at 64², "
          f"ground truth; best of {args.rounds}")
    for executor, seconds in best.items():
        print(f"  dataset make, 2 {'processes' if executor == 'local' else 'Ray actors'}: {seconds:7.1f} s, "
              f"{60 * n / seconds:6.1f} objects/min")
    print(f"  Ray overhead with the instance running: {best['ray'] / best['local'] - 1:+.1%} (target ≤ 10%); "
          f"starting a local Ray instance: {ray_start:.1f} s once per command")
    per_object = best["local"] * 2 / n  # worker-seconds per object
    print("  ShapeNet (~44k objects) at this cost per object: " + ", ".join(
        f"{w} workers {SHAPENET_OBJECTS * per_object / w / 3600:.1f} h" for w in (2, 8, 32, 64)))
    data = tmp / "local"
    one = train_rate(data, tmp / "ddp1", args.steps, 1)
    two = train_rate(data, tmp / "ddp2", args.steps, 2)
    print(f"  training (cpu preset, 3D43D, batch 8): 1 process {one:.1f} objects/s, "
          f"torchrun 2 processes (gloo) {two:.1f} objects/s (×{two / one:.2f})")


if __name__ == "__main__":
    main()
