"""The occupancy decoder channels-last (``nn.Linear``, today's) against OccNet's ``Conv1d`` layout.

Both compute the same function (``tests/test_decoders.py``); this measures what the layout costs,
side by side in one run, at the preset's sizes (``cpu``: D = 64, 5 conditional blocks):

* in process: the decoder alone (eval forward at 100k points, the evaluation's batch; train forward +
  backward at batch x points of the preset), a full 3D43D training step (``Trainer.train_step``:
  data, jitter, encoder, decoder, Adam) and one mesh extraction (MISE at the default settings, 5
  views), best of ``--repeats``;
* whole process: ``3d43d train`` (``--steps`` steps and one validation pass, start-up included) on a
  small synthetic data set, in fresh processes, interleaved rounds (best of each).

The Conv1d side swaps the class in ``recon.models`` for :class:`recon.decoders.Conv1dOccupancyDecoder`
(in the child process too), so everything else is the same code.

    .venv/bin/python benchmarks/bench_decoder.py [--preset cpu] [--repeats 3] [--steps 30] [--rounds 2]
"""

from __future__ import annotations

import argparse
import contextlib
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import torch

import recon.models
from recon.config import resolve_config
from recon.decoders import ConditionalOccupancyDecoder, Conv1dOccupancyDecoder
from recon.extraction import ExtractionConfig, extract_mesh
from recon.train import Trainer

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))  # the tests' analytic data sets
from synthetic import make_recon_dataset  # noqa: E402

LAYOUTS = {"linear": ConditionalOccupancyDecoder, "conv1d": Conv1dOccupancyDecoder}

CHILD = r"""
import sys
import recon.models
from recon.decoders import Conv1dOccupancyDecoder
from pipelines.cli import main
if sys.argv[1] == "conv1d":
    recon.models.ConditionalOccupancyDecoder = Conv1dOccupancyDecoder
sys.exit(main(sys.argv[2:]))
"""


@contextlib.contextmanager
def layout(name: str):
    """Models built inside use the decoder class of ``name``."""
    saved = recon.models.ConditionalOccupancyDecoder
    recon.models.ConditionalOccupancyDecoder = LAYOUTS[name]
    try:
        yield
    finally:
        recon.models.ConditionalOccupancyDecoder = saved


def best_of(fn, repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times)


def decoder_alone(name: str, dim: int, blocks: int, batch: int, points: int, repeats: int) -> dict[str, float]:
    torch.manual_seed(0)
    decoder = LAYOUTS[name](dim, dim, dim, blocks)
    x, cond = torch.randn(1, 100_000, dim), torch.randn(1, 100_000, dim)
    decoder.eval()
    with torch.no_grad():
        eval_s = best_of(lambda: decoder(x, cond), repeats)
    decoder.train()
    xt = torch.randn(batch, points, dim, requires_grad=True)
    ct = torch.randn(batch, points, dim, requires_grad=True)
    train_s = best_of(lambda: decoder(xt, ct).square().mean().backward(), repeats)
    return {"eval_100k_s": eval_s, "train_step_s": train_s}


def model_rates(name: str, preset: str, root: Path, out: Path, repeats: int) -> dict[str, float]:
    cfg = resolve_config(preset, "3d43d", overrides={"data.root": str(root), "data.val_objects": 0,
                                                     "train.tensorboard": False, "train.max_steps": 100})
    with layout(name):
        torch.manual_seed(0)
        trainer = Trainer(cfg, out / name, progress=False)
    assert isinstance(trainer.model.decoder, LAYOUTS[name])
    steps = iter(range(1000))
    step_s = best_of(lambda: trainer.train_step(next(steps)), repeats)
    model = trainer.model.eval()
    size = cfg.data.image_size
    images = torch.rand(1, 5, 3, size, size)
    K = torch.tensor([[1.5 * size, 0.0, size / 2], [0.0, 1.5 * size, size / 2], [0.0, 0.0, 1.0]]).expand(1, 5, 3, 3)
    T = torch.eye(4)[:3].expand(1, 5, 3, 4).clone()
    T[..., 2, 3] = 2.0
    with torch.no_grad():
        code = model.encode(images, K, T)

        def field(points: torch.Tensor) -> torch.Tensor:
            return model.decode(code, points[None])[0]

        extract_s = best_of(lambda: extract_mesh(field, ExtractionConfig()), repeats)
    return {"train_step_s": step_s, "extract_s": extract_s}


def whole_train(name: str, preset: str, root: Path, out: Path, steps: int) -> float:
    argv = [sys.executable, "-c", CHILD, name, "train", "--preset", preset, "--model", "3d43d", "--data", str(root),
            "--out", str(out), "--no-progress", "--train.max_steps", str(steps), "--train.val_every", str(steps),
            "--no-train.tensorboard"]
    start = time.perf_counter()
    subprocess.run(argv, check=True, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--steps", type=int, default=30, help="training steps of the whole-process run")
    parser.add_argument("--rounds", type=int, default=2, help="interleaved whole-process rounds")
    args = parser.parse_args()
    cfg = resolve_config(args.preset, "3d43d")
    dim, blocks = cfg.model.hidden_dim, cfg.model.decoder_blocks
    batch, points = cfg.train.batch_size, cfg.data.num_points
    rows: dict[str, dict[str, float]] = {name: {} for name in LAYOUTS}
    with tempfile.TemporaryDirectory() as tmp:
        root = make_recon_dataset(Path(tmp) / "data", size=cfg.data.image_size, n_views=6, n_points=20000)
        for cat in ("ball", "egg"):  # repeat the 2 objects per category so one step holds a full batch
            ids = (root / cat / "train.lst").read_text().split()
            (root / cat / "train.lst").write_text("\n".join((ids * batch)[: max(2, batch // 2)]) + "\n")
        for name in LAYOUTS:
            rows[name].update({f"decoder_{k}": v for k, v in decoder_alone(name, dim, blocks, batch, points,
                                                                             args.repeats).items()})
            rows[name].update({f"model_{k}": v for k, v in model_rates(name, args.preset, root, Path(tmp) / "in",
                                                                         args.repeats).items()})
            print(f"{name:7s} in process: decoder eval 100k pts {rows[name]['decoder_eval_100k_s']:.3f} s, "
                  f"decoder train {batch}x{points} {rows[name]['decoder_train_step_s']:.3f} s | 3D43D train step "
                  f"{rows[name]['model_train_step_s']:.3f} s, mesh extraction {rows[name]['model_extract_s']:.2f} s",
                  flush=True)
        for round_ in range(args.rounds):
            for name in LAYOUTS:
                seconds = whole_train(name, args.preset, root, Path(tmp) / f"whole-{name}-{round_}", args.steps)
                rows[name]["process_s"] = min(rows[name].get("process_s", float("inf")), seconds)
        for name in LAYOUTS:
            print(f"{name:7s} whole process: 3d43d train {args.steps} steps + validation {rows[name]['process_s']:.1f} s")
    print("speed-up of linear over conv1d (conv1d time / linear time):")
    for key in ("decoder_eval_100k_s", "decoder_train_step_s", "model_train_step_s", "model_extract_s", "process_s"):
        print(f"  {key:22s} {rows['conv1d'][key] / rows['linear'][key]:5.2f}x")
    print(f"preset {args.preset} (D = {dim}, {blocks} blocks, batch {batch} x {points} points), torch {torch.__version__}, "
          f"{torch.get_num_threads()} threads")


if __name__ == "__main__":
    main()
