"""Data-parallel training under torchrun (recon/distributed.py): the world read from the
environment, two gloo processes equal one process with the same global batch, rank 0 alone
writes, resume, and one-line errors for broken worlds."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from core.errors import InputError
from helpers_recon import make_recon_dataset
from pipelines.cli import main
from recon import runs
from recon.distributed import Distributed

REPO = Path(__file__).resolve().parents[1]
#: OccNet (group-norm encoder; its decoder's conditional batch norms synchronized over the processes)
FLAGS = ["--preset", "smoke", "--model", "occnet", "--model.global_norm", "group", "--train.batch_size", "4",
         "--train.val_every", "1000", "--train.checkpoint_every", "1000", "--train.log_every", "1", "--no-progress"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _torchrun(argv: list[str], n: int = 2) -> subprocess.CompletedProcess:
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", str(n), "--master-addr", "127.0.0.1",
           "--master-port", str(_free_port()), "-m", "pipelines.cli", *argv]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    return subprocess.run(cmd, cwd=REPO, env=env, capture_output=True, text=True, timeout=600)


def _parameters(run_dir: Path) -> dict[str, torch.Tensor]:
    return runs.read_checkpoint(runs.checkpoint_path(run_dir, "last"))["model"]


def _assert_same_training(one: Path, two: Path, steps: int, lr: float = 1e-4) -> None:
    """The tolerance: the global-batch loss of every step equal to 1e-4 (relative); parameters
    with a median difference under 1e-5, and none above 2 lr per step: Adam divides each gradient
    by its own running size, so a parameter whose gradient is float noise around 0 (a bias just
    before a batch norm, which cannot change the output) moves by about ±lr whatever the noise's
    sign, and small gradients' last bits (summed in another order over two halves) grow the same way."""
    def losses(run):
        return [m["loss"] for m in map(json.loads, (run / "metrics.jsonl").read_text().splitlines())
                if m["split"] == "train"]

    torch.testing.assert_close(torch.tensor(losses(two)), torch.tensor(losses(one)), rtol=1e-4, atol=0)
    a, b = _parameters(one), _parameters(two)
    assert a.keys() == b.keys()
    diffs = {k: float((a[k].double() - b[k].double()).abs().max()) for k in a if a[k].is_floating_point()}
    assert max(diffs.values()) <= 2 * lr * steps + 1e-6, max(diffs.items(), key=lambda kv: kv[1])
    assert float(torch.tensor(sorted(diffs.values())).median()) < 1e-5


def test_world_from_the_environment_and_its_errors():
    assert Distributed.from_env({}) == Distributed()
    world = Distributed.from_env({"WORLD_SIZE": "4", "RANK": "2", "LOCAL_RANK": "0"})
    assert world.enabled and not world.is_main and world.shard(8) == slice(4, 6)
    with pytest.raises(InputError, match="multiple of the 4 processes"):
        world.shard(6)
    with pytest.raises(InputError, match="RANK 5 is not in a world of WORLD_SIZE 2"):
        Distributed.from_env({"WORLD_SIZE": "2", "RANK": "5"})
    with pytest.raises(InputError, match="must be integers"):
        Distributed.from_env({"WORLD_SIZE": "two", "RANK": "0"})


def test_two_gloo_processes_train_what_one_process_trains(tmp_path):
    data = make_recon_dataset(tmp_path / "data")
    one, two = tmp_path / "one", tmp_path / "two"
    assert main(["train", *FLAGS, "--data", str(data), "--out", str(one), "--train.max_steps", "3"]) == 0
    done = _torchrun(["train", *FLAGS, "--data", str(data), "--out", str(two), "--train.max_steps", "3",
                      "--train.sync_batch_norm"])
    assert done.returncode == 0, done.stderr[-3000:]
    _assert_same_training(one, two, steps=3)
    # rank 0 alone wrote: one metrics line per step, one summary
    lines = [json.loads(x) for x in (two / "metrics.jsonl").read_text().splitlines()]
    assert [m["step"] for m in lines if m["split"] == "train"] == [1, 2, 3]
    assert json.loads((two / "summary.json").read_text())["processes"] == 2
    # resume under torchrun from the same checkpoint files: as one uninterrupted process
    assert main(["train", *FLAGS, "--data", str(data), "--out", str(tmp_path / "five"), "--train.max_steps", "5"]) == 0
    done = _torchrun(["train", *FLAGS, "--data", str(data), "--out", str(two), "--train.max_steps", "5", "--resume",
                      "--train.sync_batch_norm"])
    assert done.returncode == 0, done.stderr[-3000:]
    _assert_same_training(tmp_path / "five", two, steps=5)


def test_broken_worlds_are_one_line_errors(tmp_path, capsys):
    data = make_recon_dataset(tmp_path / "data")
    env = {**os.environ, "WORLD_SIZE": "2", "RANK": "0", "LOCAL_RANK": "0", "MASTER_ADDR": "127.0.0.1",
           "MASTER_PORT": str(_free_port()), "TORCH_DIST_TIMEOUT_S": "3", "PYTHONPATH": str(REPO)}
    done = subprocess.run([sys.executable, "-m", "pipelines.cli", "train", *FLAGS, "--data", str(data),
                           "--out", str(tmp_path / "r"), "--train.max_steps", "1"],
                          cwd=REPO, env=env, capture_output=True, text=True, timeout=300)
    assert done.returncode == 2, done.stderr[-2000:]
    error = done.stderr.strip().splitlines()[-1]
    assert error.startswith("error: cannot join the torchrun world as rank 0 of 2"), done.stderr[-2000:]
    env.update(WORLD_SIZE="2", RANK="0")
    odd = subprocess.run([sys.executable, "-m", "pipelines.cli", "train", *FLAGS, "--train.batch_size", "3",
                          "--data", str(data), "--out", str(tmp_path / "s")], cwd=REPO, env=env,
                         capture_output=True, text=True, timeout=300)
    assert odd.returncode == 2 and "train.batch_size 3 must be a multiple of the 2 processes" in odd.stderr
    assert not (tmp_path / "s" / "checkpoints").exists()
