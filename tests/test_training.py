"""Configs, the training loop, checkpoints/resume, load_model, and `3d43d train` errors."""

import copy
import json
import shutil

import pytest
import torch

from helpers_recon import make_recon_dataset, stop_before_step
from pipelines.cli import main
from recon import runs
from recon.config import MODEL_NAMES, PRESETS, ExperimentConfig, resolve_config
from recon.train import Trainer, iou, occupancy_loss
from core.configs import apply_overrides
from core.errors import InputError

#: overfitting one object seen from all its 6 views: tiny networks, 32² images, 512 points.
OVERFIT = {
    "data.num_points": 512, "data.surface_fraction": 0.5, "data.num_views": 6, "data.color_jitter": (0, 0, 0, 0),
    "data.val_points": 4096, "train.batch_size": 1, "train.lr": 1e-3, "train.max_steps": 120,
    "train.val_every": 20, "train.checkpoint_every": 1000, "train.log_every": 1000,
}
#: OccNet overfits one image per step. Its ResNet's batch norms would normalize that one image (or
#: the views of one object) against itself, so the network trained is not the one evaluated:
#: group norm makes them the same (docs/model.md). Its decoder sees the shape only through the
#: point coordinates, and with few points per step the decoder's batch statistics are noisy:
#: 2048 points (the paper's number) and a lower learning rate.
OVERFIT_GLOBAL = {
    **OVERFIT, "model.global_norm": "group", "data.num_views": 1, "data.num_points": 2048,
    "train.lr": 3e-4, "train.max_steps": 160, "train.val_every": 10,
}


@pytest.fixture(scope="module")
def data_root(tmp_path_factory):
    return make_recon_dataset(tmp_path_factory.mktemp("recon") / "data")


def one_object_dataset(root, n_views):
    root = make_recon_dataset(root, categories=("blob",), n_views=n_views)
    for split in ("train", "val"):
        (root / "blob" / f"{split}.lst").write_text("blob-00000\n")
    return root


@pytest.fixture(scope="module")
def one_object(tmp_path_factory):
    return one_object_dataset(tmp_path_factory.mktemp("one") / "data", n_views=6)


@pytest.fixture(scope="module")
def one_view_object(tmp_path_factory):
    """OccNet-v's target is the object in its view's frame: one object is one view of it."""
    return one_object_dataset(tmp_path_factory.mktemp("one-view") / "data", n_views=1)


@pytest.fixture(scope="module")
def cli_run(data_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "smoke"
    rc = main(["train", "--preset", "smoke", "--model", "3d43d", "--data", str(data_root),
               "--categories", "ball,egg", "--out", str(out), "--no-progress", "--train.max_steps", "2"])
    assert rc == 0
    return out


# -- configs ---------------------------------------------------------------------------------


@pytest.mark.parametrize("preset", list(PRESETS))
def test_presets_resolve(preset):
    cfg = resolve_config(preset, "p+c")
    assert isinstance(cfg, ExperimentConfig) and cfg.model.name == "p+c"


def test_paper_preset_has_the_papers_settings():
    cfg = resolve_config("paper")
    assert (cfg.data.image_size, cfg.model.backbone, cfg.model.feature_channels) == (224, "resnet50", 256)
    assert (cfg.train.batch_size, cfg.train.epochs, cfg.train.lr) == (128, 2000, 1e-4)
    assert (cfg.data.num_points, cfg.data.num_views, cfg.model.point_blocks, cfg.model.decoder_blocks) == (2048, 4, 3, 5)
    assert resolve_config("cpu", "occnet").data.num_views == 1  # OccNet trains single-view


def test_unknown_keys_and_bad_values_fail(tmp_path):
    with pytest.raises(InputError, match="lrr"):
        resolve_config("cpu", overrides={"train.lrr": 1.0})
    toml = tmp_path / "c.toml"
    toml.write_text("[model]\nhiden_dim = 3\n")
    with pytest.raises(InputError, match="hidden_dim"):
        resolve_config("cpu", config_file=toml)
    with pytest.raises(InputError, match="multiple of 32"):
        resolve_config("cpu", overrides={"data.image_size": 50})
    with pytest.raises(InputError, match="preset"):
        resolve_config("gpu")
    with pytest.raises(InputError, match="model.name"):
        apply_overrides(ExperimentConfig(), {"model.name": "pifu"})



def test_layers_are_checked_together_not_one_by_one(tmp_path):
    """A config file may name a model whose view count only the flags then set (OccNet-v needs one view)."""
    toml = tmp_path / "c.toml"
    toml.write_text('[model]\nname = "occnet-v"\n')
    with pytest.raises(InputError, match="num_views must be 1 for occnet-v"):
        resolve_config("cpu", config_file=toml)
    cfg = resolve_config("cpu", config_file=toml, overrides={"data.num_views": 1, "train.lr": 1e-3})
    assert (cfg.model.name, cfg.data.num_views, cfg.train.lr, cfg.model.hidden_dim) == ("occnet-v", 1, 1e-3, 64)


def test_loss_and_iou_known_answers():
    logits = torch.zeros(2, 10)
    torch.testing.assert_close(occupancy_loss(logits, torch.ones(2, 10)), torch.tensor(10 * 0.6931472))
    a = torch.tensor([[1, 1, 0, 0], [0, 0, 0, 0]], dtype=torch.bool)
    b = torch.tensor([[1, 0, 1, 0], [0, 0, 0, 0]], dtype=torch.bool)
    torch.testing.assert_close(iou(a, b), torch.tensor([1 / 3, 1.0]))


# -- training --------------------------------------------------------------------------------


@pytest.mark.parametrize("name", MODEL_NAMES)
def test_each_model_overfits_one_object(name, one_object, one_view_object, tmp_path):
    root = one_view_object if name == "occnet-v" else one_object
    overrides = OVERFIT_GLOBAL if name in ("occnet", "occnet-v") else OVERFIT
    cfg = resolve_config("smoke", name, overrides={**overrides, "data.root": str(root)})
    trainer = Trainer(cfg, tmp_path / name, progress=False)
    summary = trainer.run()
    assert summary["best_iou"] >= 0.9, summary
    trainer.model, _, info = runs.load_model(tmp_path / name, "best")  # the kept checkpoint holds it
    assert info["step"] == summary["best_step"]
    assert trainer.validate() == pytest.approx(summary["best_iou"], abs=1e-6)


def test_occnet_v_trains_on_one_view_and_group_norm_takes_no_weights():
    with pytest.raises(InputError, match="num_views must be 1 for occnet-v"):
        resolve_config("cpu", "occnet-v", overrides={"data.num_views": 4})
    assert resolve_config("cpu", "occnet", overrides={"data.num_views": 4}).data.num_views == 4
    with pytest.raises(InputError, match="group-norm"):
        resolve_config("cpu", "occnet", overrides={"model.global_norm": "group", "model.encoder_weights": "w.pt"})


def test_one_image_per_step_needs_group_norm_below_64px(one_view_object, tmp_path):
    with pytest.raises(InputError, match="batch_size x data.num_views must be >= 2"):
        resolve_config("smoke", "occnet", overrides={"data.root": str(one_view_object), "train.batch_size": 1})
    cfg = resolve_config("smoke", "occnet", overrides={"data.root": str(one_view_object), "train.batch_size": 1,
                                                         "model.global_norm": "group", "train.max_steps": 1})
    assert Trainer(cfg, tmp_path / "gn", progress=False).run()["steps"] == 1


def test_resume_gives_the_same_parameters_as_an_uninterrupted_run(data_root, tmp_path):
    cfg = resolve_config("smoke", "3d43d", overrides={"data.root": str(data_root), "train.max_steps": 4})
    Trainer(cfg, tmp_path / "straight", progress=False).run()
    half = apply_overrides(cfg, {"train.max_steps": 2})
    Trainer(half, tmp_path / "resumed", progress=False).run()
    Trainer(cfg, tmp_path / "resumed", resume=True, progress=False).run()
    a = runs.read_checkpoint(runs.checkpoint_path(tmp_path / "straight", "last"))
    b = runs.read_checkpoint(runs.checkpoint_path(tmp_path / "resumed", "last"))
    assert a["step"] == b["step"] == 4
    for key, value in a["model"].items():
        assert torch.equal(value, b["model"][key]), key
    lines = [json.loads(x) for x in (tmp_path / "resumed" / "metrics.jsonl").read_text().splitlines()]
    assert [m["step"] for m in lines if m["split"] == "train"] == [1, 2, 3, 4]


def test_cosine_schedule_known_values_exact_resume_and_fixed_length(data_root, tmp_path):
    import math

    from recon.config import config_for_id

    cfg = resolve_config("smoke", "3d43d", overrides={"data.root": str(data_root), "train.max_steps": 4,
                                                        "train.lr_schedule": "cosine", "train.checkpoint_every": 1,
                                                        "train.log_every": 1})
    lr = cfg.train.lr
    straight = Trainer(cfg, tmp_path / "straight", progress=False)
    expected = [lr, lr * (1 + math.cos(math.pi / 4)) / 2, lr / 2, lr * (1 + math.cos(3 * math.pi / 4)) / 2]
    assert [straight.learning_rate(s) for s in range(4)] == pytest.approx(expected)
    straight.run()
    logged = [json.loads(x)["lr"] for x in (tmp_path / "straight" / "metrics.jsonl").read_text().splitlines()
              if json.loads(x)["split"] == "train"]
    assert logged == pytest.approx(expected)
    # interrupted after two steps (last.pt written at each), then resumed: the same weights
    interrupted = Trainer(cfg, tmp_path / "resumed", progress=False)
    stop_before_step(interrupted, 2)
    with pytest.raises(KeyboardInterrupt):
        interrupted.run()
    Trainer(cfg, tmp_path / "resumed", resume=True, progress=False).run()
    a = runs.read_checkpoint(runs.checkpoint_path(tmp_path / "straight", "last"))
    b = runs.read_checkpoint(runs.checkpoint_path(tmp_path / "resumed", "last"))
    for key, value in a["model"].items():
        assert torch.equal(value, b["model"][key]), key
    # the schedule's length is part of every step: a resume may not change it (constant may)
    with pytest.raises(InputError, match="max_steps"):
        Trainer(apply_overrides(cfg, {"train.max_steps": 8}), tmp_path / "resumed", resume=True, progress=False)
    # constant (the default) stays out of content ids: earlier runs keep theirs
    assert "lr_schedule" not in config_for_id(apply_overrides(cfg, {"train.lr_schedule": "constant"}))["train"]
    assert config_for_id(cfg)["train"]["lr_schedule"] == "cosine"


def test_cli_run_folder_and_load_model(cli_run):
    assert {p.name for p in cli_run.iterdir()} >= {"config.toml", "metrics.jsonl", "checkpoints", "summary.json"}
    model, cfg, info = runs.load_model(cli_run, "best")
    assert not model.training and cfg.model.name == "3d43d"
    assert info["image_size"] == 32 and info["dataset_id"].startswith("tiny-ellipsoids:")
    assert info["categories"] == ["ball", "egg"] and 1 <= info["step"] <= 2
    _, _, last = runs.load_model(cli_run, "last")
    assert last["step"] == 2
    with pytest.raises(InputError, match="checkpoint must be"):
        runs.load_model(cli_run, "first")


# -- errors before work ----------------------------------------------------------------------


def _error(capsys, argv):
    rc = main(["train", "--no-progress", *argv])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.startswith("error:") and "\n" not in err, err
    return err


def test_cli_bad_input_is_a_one_line_error(data_root, cli_run, tmp_path, capsys):
    base = ["--preset", "smoke", "--out", str(tmp_path / "r")]
    assert "no such data set folder" in _error(capsys, [*base, "--data", str(tmp_path / "missing")])
    assert "category 'car' not in the data set" in _error(capsys, [*base, "--data", str(data_root), "--categories", "car"])
    toml = tmp_path / "bad.toml"
    toml.write_text("[train]\nlearning_rate = 1\n")
    assert "unknown config key" in _error(capsys, [*base, "--data", str(data_root), "--config", str(toml)])
    assert "already holds a checkpoint" in _error(capsys, ["--preset", "smoke", "--data", str(data_root), "--out", str(cli_run)])
    assert "incompatible checkpoint" in _error(capsys, ["--out", str(cli_run), "--resume", "--model.hidden_dim", "64"])
    assert "nothing to resume" in _error(capsys, ["--out", str(tmp_path / "none"), "--resume"])
    missing = tmp_path / "missing.safetensors"
    assert f"{missing}: no such weights file" in _error(capsys, [*base, "--data", str(data_root), "--encoder-weights", str(missing)])
    assert not (tmp_path / "r").exists()


def test_cli_encoder_weights_initialize_the_encoder(data_root, tmp_path):
    from safetensors.torch import save_file

    from recon.encoders import GlobalEncoder

    source = GlobalEncoder("resnet18", 8).net
    weights = tmp_path / "resnet18.safetensors"
    save_file({k: v.contiguous() for k, v in source.state_dict().items() if not k.startswith("fc.")}, str(weights))
    out = tmp_path / "run"
    assert main(["train", "--preset", "smoke", "--model", "occnet", "--data", str(data_root), "--out", str(out),
                 "--no-progress", "--encoder-weights", str(weights), "--model.global_backbone", "resnet18",
                 "--train.max_steps", "1", "--train.lr", "1e-12"]) == 0
    assert runs.read_config(out).model.encoder_weights == str(weights)
    model, _, _ = runs.load_model(out, "last")
    torch.testing.assert_close(model.encoder.net.conv1.weight, source.conv1.weight, atol=1e-6, rtol=0)


def test_corrupted_object_is_named(data_root, tmp_path, capsys):
    root = tmp_path / "data"
    shutil.copytree(data_root, root)
    (root / "egg" / "egg-00001" / "points.npz").write_bytes(b"not a zip")
    err = _error(capsys, ["--preset", "smoke", "--data", str(root), "--out", str(tmp_path / "r")])
    assert "egg-00001/points.npz" in err and "corrupted point file" in err


def test_nan_ground_truth_is_rejected_when_the_object_is_loaded(data_root, tmp_path, capsys):
    import numpy as np

    root = tmp_path / "data"
    shutil.copytree(data_root, root)
    path = root / "egg" / "egg-00001" / "points.npz"
    with np.load(path) as f:
        arrays = dict(f)
    arrays["points"] = np.full_like(arrays["points"], np.nan)
    np.savez(path, **arrays)
    err = _error(capsys, ["--preset", "smoke", "--data", str(root), "--out", str(tmp_path / "r")])
    assert "egg-00001/points.npz" in err and "non-finite" in err
    assert not (tmp_path / "r" / "best.pt").exists()


def test_a_non_finite_loss_stops_training_and_keeps_the_last_good_checkpoint(data_root, tmp_path, monkeypatch):
    from recon import train as train_module

    cfg = resolve_config("smoke", "3d43d", overrides={"data.root": str(data_root), "train.max_steps": 6,
                                                      "train.checkpoint_every": 2})
    calls = {"n": 0}
    real = train_module.occupancy_loss

    def exploding(logits, occupancies):
        calls["n"] += 1
        loss = real(logits, occupancies)
        return loss * float("nan") if calls["n"] == 4 else loss

    monkeypatch.setattr(train_module, "occupancy_loss", exploding)
    with pytest.raises(InputError, match="non-finite training loss at step 4.*last good checkpoint"):
        Trainer(cfg, tmp_path / "run", progress=False).run()
    state = runs.read_checkpoint(runs.checkpoint_path(tmp_path / "run", "last"))
    assert state["step"] == 2
    assert all(torch.isfinite(v).all() for v in state["model"].values() if v.is_floating_point())


def test_checkpoint_of_another_model_is_rejected(cli_run, tmp_path):
    state = runs.read_checkpoint(runs.checkpoint_path(cli_run, "best"))
    config = json.loads(state["config"])
    config["model"]["name"] = "occnet"
    state["config"] = json.dumps(config)
    bad = tmp_path / "run"
    runs.save_checkpoint(runs.checkpoint_path(bad, "best"), state)
    with pytest.raises(InputError, match="does not fit model 'occnet'"):
        runs.load_model(bad)


def test_every_batch_is_full_so_single_view_models_never_see_one_image(data_root, tmp_path):
    # 4 training objects, batch 3: a ceil-based epoch would end with a batch of one object,
    # i.e. a single image for OccNet, which its batch norms cannot train on.
    cfg = resolve_config("smoke", "occnet", overrides={"data.root": str(data_root), "train.batch_size": 3,
                                                        "train.max_steps": 3})
    trainer = Trainer(cfg, tmp_path / "run", progress=False)
    assert trainer.steps_per_epoch == 1
    assert all(len(trainer.batch_indices(step)) == 3 for step in range(3))
    assert trainer.run()["steps"] == 3


def test_too_few_images_per_step_is_an_input_error(one_object, tmp_path):
    cfg = resolve_config("smoke", "occnet", overrides={"data.root": str(one_object), "data.image_size": 64})
    with pytest.raises(InputError, match="at least 2 images per step"):
        Trainer(cfg, tmp_path / "run", progress=False)


class _Payload:
    """A pickle that would run code when loaded unsafely."""

    def __reduce__(self):
        return (print, ("payload ran",))


def test_foreign_or_malicious_checkpoints_are_refused_in_one_line(tmp_path, capsys):
    malicious = tmp_path / "evil.pt"
    torch.save({"model": _Payload()}, malicious)
    truncated = tmp_path / "cut.pt"
    truncated.write_bytes(malicious.read_bytes()[:40])
    for path in (malicious, truncated):
        with pytest.raises(InputError) as info:
            runs.read_checkpoint(path)
        message = str(info.value)
        assert "\n" not in message and "not a checkpoint written by 3d43d" in message and "not loaded" in message
        assert "weights_only=False" not in message
    assert "payload ran" not in capsys.readouterr().out


def test_a_smoke_run_is_small(data_root, tmp_path):
    """The smoke preset runs anywhere: small encoders, and ``best`` holds no optimizer state."""
    sizes = {}
    for name in ("3d43d", "occnet"):
        cfg = resolve_config("smoke", name, overrides={"data.root": str(data_root), "train.max_steps": 2})
        Trainer(cfg, tmp_path / name, progress=False).run()
        sizes[name] = sum(p.stat().st_size for p in (tmp_path / name).rglob("*") if p.is_file())
        assert "optimizer" not in runs.read_checkpoint(runs.checkpoint_path(tmp_path / name, "best"))
        assert "optimizer" in runs.read_checkpoint(runs.checkpoint_path(tmp_path / name, "last"))
    assert sizes["3d43d"] < 50 * 2**20 and sizes["occnet"] < 20 * 2**20, sizes


def test_fused_adam_makes_the_updates_of_the_reference_adam():
    """build_optimizer's fused Adam against torch's for-loop Adam on the same gradients: the same
    parameters after 20 steps (to float32 rounding), and a wrong rate would show."""
    from recon.train import build_optimizer

    cfg = resolve_config("smoke", "3d43d").train
    torch.manual_seed(0)
    fused_model = torch.nn.Sequential(torch.nn.Linear(7, 16), torch.nn.ReLU(), torch.nn.Linear(16, 1))
    reference_model = copy.deepcopy(fused_model)
    start = [p.detach().clone() for p in fused_model.parameters()]
    fused = build_optimizer(cfg, fused_model)
    reference = torch.optim.Adam(reference_model.parameters(), lr=cfg.lr, foreach=False)
    assert fused.defaults["fused"]
    for step in range(20):
        x = torch.randn(32, 7, generator=torch.Generator().manual_seed(step))
        for model, optimizer in ((fused_model, fused), (reference_model, reference)):
            optimizer.zero_grad()
            model(x).square().mean().backward()
            optimizer.step()
    moved = [(a - b).abs().max().item() for a, b in zip(fused_model.parameters(), reference_model.parameters())]
    assert max(moved) < 1e-6
    travelled = [(a - b).abs().max().item() for a, b in zip(fused_model.parameters(), start)]
    assert min(travelled) > 100 * 1e-6  # every tensor moved far more than the tolerance: the match means something


@pytest.mark.parametrize("batch_size", [2, 8])
def test_objects_per_step_is_what_a_batch_holds(data_root, tmp_path, batch_size):
    """The logged objects/s counts the objects a step trains: a split of 4 objects under a batch of 8
    trains batches of 4 (the benchmark once counted them as 8)."""
    cfg = resolve_config("smoke", "3d43d", overrides={"data.root": str(data_root), "train.batch_size": batch_size,
                                                     "data.val_objects": 0})
    trainer = Trainer(cfg, tmp_path / "run", progress=False)
    try:
        assert len(trainer.train_set) == 4
        assert trainer.objects_per_step == len(trainer.batch_indices(0)) == min(4, batch_size)
    finally:
        trainer.release()
