"""One training step of the ``cpu`` preset's 3D43D with today's code beside an earlier commit's,
each in its own fresh process, interleaved, on the same real data set (``bench_train.py``'s).

The earlier commit is checked out into a temporary git worktree; both sides run the trainer the
CLI uses (``recon.train.Trainer``) for ``--steps`` steps after 3 warm-up steps and print objects/s
(the objects a step holds), seconds per step and minor page faults per step, with the load.

    .venv/bin/python benchmarks/bench_train_commits.py --before 0f5d699 [--rounds 2] [--steps 15]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# run in a fresh interpreter with the code root first on sys.path: prints "objects/s s/step faults/step objects"
STEP = """
import resource, sys, time
sys.path.insert(0, sys.argv[1])
from recon.config import resolve_config
from recon.train import Trainer
cfg = resolve_config("cpu", "3d43d", overrides={"data.root": sys.argv[2], "data.val_objects": 0,
                     "train.max_steps": 1000, "train.tensorboard": False})
trainer = Trainer(cfg, sys.argv[3], progress=False)
objects = min(len(trainer.train_set), cfg.train.batch_size)
for step in range(3):
    trainer.train_step(step)
steps = int(sys.argv[4])
f0, t0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt, time.perf_counter()
for step in range(3, 3 + steps):
    trainer.train_step(step)
s = (time.perf_counter() - t0) / steps
print(objects / s, s, (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0) / steps, objects)
"""


def measure(code: Path, data: Path, out: Path, steps: int) -> list[float]:
    env = {**os.environ, "PYTHONPATH": str(code)}
    text = subprocess.run([sys.executable, "-c", STEP, str(code), str(data), str(out), str(steps)], env=env,
                          capture_output=True, text=True, check=True).stdout.split()
    return [float(v) for v in text]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", required=True, help="the earlier commit")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--steps", type=int, default=15)
    args = parser.parse_args()
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from bench_train import make_dataset_on_disk

    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        before = tmp / "before"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(before), args.before],
                       check=True, capture_output=True)
        try:
            data = make_dataset_on_disk(tmp / "data", 64)
            sides = {"today": ROOT, f"before ({args.before})": before}
            rates: dict[str, list[float]] = {name: [] for name in sides}
            for round_ in range(args.rounds):
                for name, code in sides.items():
                    rate, step_s, faults, objects = measure(code, data, tmp / f"run-{round_}-{len(rates[name])}-{name[:5]}",
                                                            args.steps)
                    rates[name].append(rate)
                    print(f"{name:22s} {rate:6.2f} objects/s ({step_s:.2f} s per step of {objects:.0f} objects, "
                          f"{faults:,.0f} page faults per step) load {os.getloadavg()[0]:.1f}", flush=True)
            print("today / before, per round: " + ", ".join(f"{a / b:.2f}" for a, b in zip(*rates.values())))
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(before)], capture_output=True)


if __name__ == "__main__":
    main()
