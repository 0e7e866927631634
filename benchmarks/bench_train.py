"""Training and inference throughput of every model with the ``cpu`` preset (or ``--preset``).

Training, on a real data set on disk (``3d43d dataset make``: procedural car/chair/airplane,
12 views at the preset's image size), measured three ways side by side in one run:

* in-process: objects/s of full steps (data sampling, colour jitter, forward, backward, Adam)
  of the trainer the CLI uses, each model in its own fresh process, with the minor page faults
  per step and the peak resident memory of training and inference;
* whole process: ``3d43d train`` as a user runs it (its own ``metrics.jsonl`` rates, the first
  logging window left out), validation and checkpoints as the preset has them;
* the same whole process with glibc's allocator defaults (``3D43D_MALLOC=default``): the
  baseline of ``core/allocator.py``.

Inference: points/s of ``decode`` for 1 and 5 views (encode excluded, eval mode). Ratios to 3D43D.
The machine's load (1-minute average) is printed with each figure.

    .venv/bin/python benchmarks/bench_train.py [--preset cpu] [--steps 5] [--cli-steps 40] [--device cpu]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import resource
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # this checkout's code, also in the spawned processes (they inherit sys.path)

from recon.config import MODEL_NAMES, resolve_config  # noqa: E402
from recon.data import collate  # noqa: E402
from recon.train import Trainer  # noqa: E402

CATEGORIES = ("car", "chair", "airplane")


def load() -> str:
    return f"load {os.getloadavg()[0]:.1f}"


def make_dataset_on_disk(root: Path, size: int, per_category: int = 8) -> Path:
    """A real data set, made by the command users run; its train split (18 objects) fills a batch
    of the cpu preset (a smaller split trains smaller batches: what this benchmark measured,
    and counted as full ones, until issue 42)."""
    subprocess.run([sys.executable, "-m", "pipelines.cli", "dataset", "make", "--out", str(root),
                    "--categories", ",".join(CATEGORIES), "--per_category", str(per_category),
                    "--render.views.count", "12", "--res", str(size), "--render.views.kind", "r2n2"],
                   check=True, capture_output=True, cwd=ROOT)
    return root


def cli_rate(name: str, preset: str, root: Path, out: Path, steps: int, device: str, env: dict[str, str]) -> float:
    """objects/s of ``3d43d train`` as a whole process (its metrics.jsonl, first window left out)."""
    log_every = max(1, steps // 4)
    subprocess.run([sys.executable, "-m", "pipelines.cli", "train", "--preset", preset, "--model", name,
                    "--data", str(root), "--out", str(out), "--train.max_steps", str(steps),
                    "--train.log_every", str(log_every), "--train.device", device, "--no-progress"],
                   check=True, capture_output=True, env={**os.environ, **env}, cwd=ROOT)
    rates = [r["objects_per_s"] for r in map(json.loads, (out / "metrics.jsonl").read_text().splitlines())
             if r.get("split") == "train"]
    return sum(rates[1:]) / len(rates[1:])


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def bench_model(name: str, preset: str, root: Path, out: Path, steps: int, device: str) -> dict[str, float]:
    cfg = resolve_config(preset, name, overrides={"data.root": str(root), "data.val_objects": 0, "train.device": device,
                                                   "train.max_steps": steps + 2, "train.tensorboard": False})
    trainer = Trainer(cfg, out / name, progress=False)
    trainer.train_step(0)  # warm-up (the heap grows to its working size over the first steps)
    trainer.train_step(1)
    sync = torch.cuda.synchronize if trainer.device.type == "cuda" else (lambda: None)
    sync()
    t0, faults0 = time.perf_counter(), resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for step in range(2, steps + 2):
        trainer.train_step(step)
    sync()
    train_s = (time.perf_counter() - t0) / steps
    bs = trainer.objects_per_step  # a split smaller than train.batch_size makes smaller batches
    result = {"objects_per_step": bs, "objects_per_s": bs / train_s, "points_per_s": bs * cfg.data.num_points / train_s, "step_s": train_s,
              "faults_per_step": (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults0) / steps, "load": load()}
    model = trainer.model.eval()
    n_points = 8192
    for views in (1, 5):
        item = collate([trainer.train_set.validation_item(0, num_views=views)])
        images, K, T = (item[k].to(trainer.device) for k in ("inputs", "inputs.camera_mat", "inputs.world_mat"))
        points = (torch.rand(1, n_points, 3, device=trainer.device) - 0.5) * 1.1
        with torch.no_grad(), trainer.autocast:
            code = model.encode(images, K, T)
            model.decode(code, points)
            sync()
            t0 = time.perf_counter()
            for _ in range(3):
                model.decode(code, points)
            sync()
        result[f"infer_{views}v_points_per_s"] = 3 * n_points / (time.perf_counter() - t0)
    result["peak_rss_mib"] = peak_rss_mib()
    if trainer.device.type == "cuda":
        result["peak_cuda_mib"] = torch.cuda.max_memory_allocated() / 2**20
    return result


def bench_in_fresh_process(*args) -> dict[str, float]:
    """:func:`bench_model` in a spawned process (one warm-up step included there)."""
    with ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn")) as pool:
        return pool.submit(bench_model, *args).result()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--steps", type=int, default=5, help="in-process steps per model")
    parser.add_argument("--cli-steps", type=int, default=40, help="steps of each whole-process 3d43d train (0: skip)")
    parser.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])
    parser.add_argument("--models", default=",".join(MODEL_NAMES))
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        size = resolve_config(args.preset).data.image_size
        root = make_dataset_on_disk(Path(tmp) / "data", size)
        results = {}
        names = args.models.split(",")
        for name in names:
            results[name] = bench_in_fresh_process(name, args.preset, root, Path(tmp) / "runs", args.steps, args.device)
            r = results[name]
            print(f"{name:9s} in-process train {r['objects_per_s']:7.2f} obj/s {r['points_per_s']:10.0f} pts/s "
                  f"({r['step_s']:.2f} s/step of {r['objects_per_step']} objects, {r['faults_per_step']:.0f} page faults/step, {r['load']}) | "
                  f"infer 1 view {r['infer_1v_points_per_s']:10.0f} pts/s, "
                  f"5 views {r['infer_5v_points_per_s']:10.0f} pts/s | peak RSS {r['peak_rss_mib']:.0f} MiB"
                  + (f", CUDA {r['peak_cuda_mib']:.0f} MiB" if "peak_cuda_mib" in r else ""), flush=True)
            if args.cli_steps:
                device = "cpu" if args.device == "auto" and not torch.cuda.is_available() else args.device
                tuned = cli_rate(name, args.preset, root, Path(tmp) / f"cli-{name}", args.cli_steps, device, {})
                glibc = cli_rate(name, args.preset, root, Path(tmp) / f"cli-{name}-glibc", args.cli_steps, device,
                                 {"3D43D_MALLOC": "default"})
                r["cli_objects_per_s"] = tuned
                print(f"{name:9s} whole process (3d43d train, {args.cli_steps} steps): {tuned:7.2f} obj/s "
                      f"({tuned / r['objects_per_s']:.2f} x in-process); with glibc's malloc defaults {glibc:7.2f} "
                      f"obj/s (tuned / default {tuned / glibc:.2f}) | {load()}", flush=True)
    ref = results.get("3d43d")
    if ref:
        print("ratios to 3d43d (train obj/s, infer 1v, infer 5v):")
        for name, r in results.items():
            print(f"  {name:9s} {r['objects_per_s'] / ref['objects_per_s']:5.2f}  "
                  f"{r['infer_1v_points_per_s'] / ref['infer_1v_points_per_s']:5.2f}  "
                  f"{r['infer_5v_points_per_s'] / ref['infer_5v_points_per_s']:5.2f}")
    print(f"preset {args.preset}, torch {torch.__version__}, {torch.get_num_threads()} threads, "
          f"device {'cuda: ' + torch.cuda.get_device_name() if torch.cuda.is_available() and args.device != 'cpu' else 'cpu'}")


if __name__ == "__main__":
    main()
