"""Batch-norm statistics recomputed with fixed weights (recon/batchnorm.py), and in evaluation."""

from __future__ import annotations

import dataclasses
import json

import pytest
import torch
import torch.nn as nn

from core.errors import InputError
from helpers_eval import make_eval_dataset
from recon import runs
from recon.batchnorm import load_statistics, recompute_and_save, recompute_batch_norm, training_batches


class PointsNorm(nn.Module):
    """A model's signature around one BatchNorm1d over the points' 3 coordinates."""

    def __init__(self):
        super().__init__()
        self.scale = nn.Parameter(torch.ones(3))
        self.bn = nn.BatchNorm1d(3)

    def forward(self, images, K, T, points):
        return self.bn((points * self.scale).reshape(-1, 3))


def batches_of(points: list[torch.Tensor]):
    return [(torch.zeros(1), torch.zeros(1), torch.zeros(1), p) for p in points]


def test_statistics_are_the_average_of_the_batch_statistics():
    torch.manual_seed(0)
    model = PointsNorm().eval()
    model.bn.momentum = 0.3
    data = [torch.randn(2, 50, 3) * torch.tensor([1.0, 2.0, 3.0]) + k for k in range(4)]
    before = model.scale.detach().clone()
    assert recompute_batch_norm(model, batches_of(data)) == 4
    flat = [d.reshape(-1, 3) for d in data]
    torch.testing.assert_close(model.bn.running_mean, torch.stack([f.mean(0) for f in flat]).mean(0))
    torch.testing.assert_close(model.bn.running_var, torch.stack([f.var(0, unbiased=True) for f in flat]).mean(0))
    assert not model.training and model.bn.momentum == 0.3
    assert torch.equal(model.scale, before)
    # the running average of the same batches (momentum 0.1, from the reset) is not that
    ema = PointsNorm().train()
    with torch.no_grad():
        for d in data:
            ema(None, None, None, d)
    assert not torch.allclose(ema.bn.running_mean, model.bn.running_mean, atol=0.1)


def test_no_batches_is_an_error_and_leaves_the_statistics():
    model = PointsNorm()
    model.bn.running_mean.fill_(5.0)
    with pytest.raises(ValueError, match="at least one batch"):
        recompute_batch_norm(model, [])
    assert torch.equal(model.bn.running_mean, torch.full((3,), 5.0)) and model.bn.momentum == 0.1
    assert recompute_batch_norm(nn.Linear(2, 2), []) == 0  # nothing to recompute


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory):
    from pipelines.cli import main

    tmp = tmp_path_factory.mktemp("bn")
    root = make_eval_dataset(tmp / "data", per_category=2, views=4, splits=("train", "val", "test"))
    run_dir = tmp / "run"
    assert main(["train", "--preset", "smoke", "--data", str(root), "--out", str(run_dir), "--no-progress",
                 "--train.max_steps", "2", "--train.val_every", "2"]) == 0
    return root, run_dir


def test_training_batches_are_seeded_and_leave_the_global_rng(smoke_run, tmp_path):
    _, run_dir = smoke_run
    model, cfg, _ = runs.load_model(run_dir)
    torch.manual_seed(123)
    expected_next = torch.rand(1)
    torch.manual_seed(123)
    first = list(training_batches(cfg, 2))
    assert torch.equal(torch.rand(1), expected_next)  # global RNG as before
    second = list(training_batches(cfg, 2))
    assert len(first) == 2
    for a, b in zip(first, second):
        for x, y in zip(a, b):
            assert torch.equal(x, y)
    images, K, T, points = first[0]
    assert images.shape[:2] == (min(cfg.train.batch_size, 4), cfg.data.num_views)
    assert points.shape == (images.shape[0], cfg.data.num_points, 3)
    # stored and loaded into a fresh copy of the model
    path = recompute_and_save(model, cfg, 3, tmp_path / "bn" / "run.pt")
    fresh, _, _ = runs.load_model(run_dir)
    load_statistics(fresh, path)
    for (k, v), (_, w) in zip(model.state_dict().items(), fresh.state_dict().items()):
        assert torch.equal(v, w), k
    moved = dataclasses.replace(cfg, data=dataclasses.replace(cfg.data, root=str(tmp_path / "gone")))
    with pytest.raises(InputError, match="training data of this run"):
        next(training_batches(moved, 1))


def test_evaluation_with_recomputed_statistics(smoke_run, tmp_path):
    from pipelines.cli import main

    root, run_dir = smoke_run
    common = ["evaluate", "--run", str(run_dir), "--data", str(root), "--views", "2", "--no-progress",
              "--checkpoint", "last", "--extraction.resolution_0", "8", "--extraction.upsampling_steps", "1",
              "--metrics.n_surface_points", "1000", "--no-reprojection"]
    means = {}
    for name, extra in {"as-trained": [], "bn-1": ["--batch_norm_batches", "4", "--workers", "1"],
                        "bn-2": ["--batch_norm_batches", "4", "--workers", "2"]}.items():
        assert main([*common, "--out", str(tmp_path / name), *extra]) == 0
        summary = json.loads((tmp_path / name / "summary.json").read_text())
        means[name] = summary["results"]["3D43D"]["2-views/all"]["mean"]
    assert (tmp_path / "bn-2" / "batch-norm" / "3D43D.pt").is_file()
    # the worker processes got the statistics the driver recomputed: the same numbers
    assert means["bn-1"]["iou"] == pytest.approx(means["bn-2"]["iou"], abs=1e-6)
    # and they are not the statistics the run was trained with: Chamfer-L1 moves by 1.4e-3 (measured),
    # where one and two workers differ by 1e-11 (float noise, which `!=` would have accepted)
    assert abs(means["bn-1"]["chamfer_l1"] - means["as-trained"]["chamfer_l1"]) > 1e-4, means
