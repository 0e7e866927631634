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


def _moments(run_dir: Path) -> dict[str, torch.Tensor]:
    """Adam's running means of the gradients and of their squares, every parameter's in one vector."""
    state = runs.read_checkpoint(runs.checkpoint_path(run_dir, "last"))["optimizer"]["state"]
    return {key: torch.cat([state[i][key].double().flatten() for i in sorted(state)])
            for key in ("exp_avg", "exp_avg_sq")}


def _assert_same_training(one: Path, two: Path) -> None:
    """The tolerance: Adam's two moments (the gradients' running mean and mean square, which the
    gradient all-reduce feeds) equal to 1e-2 (relative, over every parameter; measured 5e-5 after
    3 steps, 6e-4 after 5 resumed), where one rank's gradients dropped, no all-reduce, or a sum
    instead of a mean (to which Adam's steps are blind) give 0.13 to 1; the global-batch loss of
    every step equal to 1e-4 (relative). The parameters themselves agree with a median difference
    under 1e-5 only: Adam divides each gradient by its own running size, so a parameter whose
    gradient is float noise around 0 (a bias just before a batch norm, which cannot change the
    output) moves by about ±lr whatever the noise's sign, and the moments drift apart a little
    with each step after it."""
    def losses(run):
        return [m["loss"] for m in map(json.loads, (run / "metrics.jsonl").read_text().splitlines())
                if m["split"] == "train"]

    for key, expected in _moments(one).items():
        got = _moments(two)[key]
        assert got.shape == expected.shape
        relative = float((got - expected).norm() / expected.norm())
        assert relative < 1e-2, f"Adam's {key} of two processes differs by {relative:.3g} (relative) from one's"
    torch.testing.assert_close(torch.tensor(losses(two)), torch.tensor(losses(one)), rtol=1e-4, atol=0)
    a, b = _parameters(one), _parameters(two)
    assert a.keys() == b.keys()
    diffs = [float((a[k].double() - b[k].double()).abs().max()) for k in a if a[k].is_floating_point()]
    assert float(torch.tensor(sorted(diffs)).median()) < 1e-5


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
    _assert_same_training(one, two)
    # rank 0 alone wrote: one metrics line per step, one summary
    lines = [json.loads(x) for x in (two / "metrics.jsonl").read_text().splitlines()]
    assert [m["step"] for m in lines if m["split"] == "train"] == [1, 2, 3]
    assert json.loads((two / "summary.json").read_text())["processes"] == 2
    # resume under torchrun from the same checkpoint files: as one uninterrupted process
    assert main(["train", *FLAGS, "--data", str(data), "--out", str(tmp_path / "five"), "--train.max_steps", "5"]) == 0
    done = _torchrun(["train", *FLAGS, "--data", str(data), "--out", str(two), "--train.max_steps", "5", "--resume",
                      "--train.sync_batch_norm"])
    assert done.returncode == 0, done.stderr[-3000:]
    _assert_same_training(tmp_path / "five", two)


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
