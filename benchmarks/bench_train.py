"""Training and inference throughput of every model with the ``cpu`` preset (or ``--preset``).

Training: objects/s and points/s of full steps (data sampling, colour jitter, forward, backward,
Adam) on a small synthetic data set at the preset's image size, and the peak resident memory of
training and inference (each model runs in its own fresh process, so its peak is its own).
Inference: points/s of ``decode`` for 1 and 5 views (encode excluded, eval mode). All models are
measured side by side in one run, with ratios to 3D43D.

    .venv/bin/python benchmarks/bench_train.py [--preset cpu] [--steps 5] [--device cpu]
"""

from __future__ import annotations

import argparse
import multiprocessing
import resource
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import torch

from recon.config import MODEL_NAMES, resolve_config
from recon.data import collate
from recon.train import Trainer

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the tests' analytic data sets
from synthetic import make_recon_dataset  # noqa: E402


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def bench_model(name: str, preset: str, root: Path, out: Path, steps: int, device: str) -> dict[str, float]:
    cfg = resolve_config(preset, name, overrides={"data.root": str(root), "data.val_objects": 0, "train.device": device,
                                                   "train.max_steps": steps + 1, "train.tensorboard": False})
    trainer = Trainer(cfg, out / name, progress=False)
    trainer.train_step(0)  # warm-up
    sync = torch.cuda.synchronize if trainer.device.type == "cuda" else (lambda: None)
    sync()
    t0 = time.perf_counter()
    for step in range(1, steps + 1):
        trainer.train_step(step)
    sync()
    train_s = (time.perf_counter() - t0) / steps
    bs = cfg.train.batch_size
    result = {"objects_per_s": bs / train_s, "points_per_s": bs * cfg.data.num_points / train_s, "step_s": train_s}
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
    parser.add_argument("--steps", type=int, default=5)
    parser.add_argument("--device", default="auto", choices=["auto", "cpu", "cuda"])
    parser.add_argument("--models", default=",".join(MODEL_NAMES))
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        size = resolve_config(args.preset).data.image_size
        root = make_recon_dataset(Path(tmp) / "data", size=size, n_views=6, n_points=20000)
        # 4 objects; repeat them so one step holds a full batch
        bs = resolve_config(args.preset).train.batch_size
        for cat in ("ball", "egg"):
            ids = (Path(root) / cat / "train.lst").read_text().split()
            (Path(root) / cat / "train.lst").write_text("\n".join((ids * bs)[: max(2, bs // 2)]) + "\n")
        results = {}
        names = args.models.split(",")
        for name in names:
            results[name] = bench_in_fresh_process(name, args.preset, root, Path(tmp) / "runs", args.steps, args.device)
            r = results[name]
            print(f"{name:9s} train {r['objects_per_s']:7.2f} obj/s {r['points_per_s']:10.0f} pts/s "
                  f"({r['step_s']:.2f} s/step) | infer 1 view {r['infer_1v_points_per_s']:10.0f} pts/s, "
                  f"5 views {r['infer_5v_points_per_s']:10.0f} pts/s | peak RSS {r['peak_rss_mib']:.0f} MiB"
                  + (f", CUDA {r['peak_cuda_mib']:.0f} MiB" if "peak_cuda_mib" in r else ""), flush=True)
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
