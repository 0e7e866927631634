"""Issue 40's faults of run folders, cached stages and evaluations: locks, caches that must cover
the data, provenance of checkpoints, bad training lengths, full disks, batch-norm data."""

from __future__ import annotations

import contextlib
import errno
import json
import logging
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from core.atomic import output_lock
from core.configs import apply_overrides
from core.errors import InputError
from helpers_eval import SphereModel, make_eval_dataset, stand_in_loader
from helpers_recon import stop_before_step
from pipelines.cli import main
from recon import runs
from recon.config import resolve_config
from recon.evaluate import EvaluationConfig, evaluate_runs
from recon.extraction import ExtractionConfig
from recon.metrics import MetricsConfig
from recon.train import Trainer

REPO = Path(__file__).resolve().parents[1]
SMALL = dict(extraction=ExtractionConfig(resolution_0=8, upsampling_steps=1), metrics=MetricsConfig(n_surface_points=500),
             reprojection=False)

# -- locks held by another process ---------------------------------------------------------------

_HOLD = ("import sys; from core.atomic import output_lock\n"
         "with output_lock(sys.argv[1], sys.argv[2]):\n"
         "    print('held', flush=True); sys.stdin.read()\n")
_TRY = ("import sys; from core.atomic import output_lock; from core.errors import InputError\n"
        "try:\n    with output_lock(sys.argv[1], 'probe'): pass\nexcept InputError: sys.exit(3)\n")


def _python(code: str, *args: str, **kwargs) -> subprocess.Popen:
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    return subprocess.Popen([sys.executable, "-c", code, *args], cwd=REPO, env=env, text=True, **kwargs)


@contextlib.contextmanager
def held_elsewhere(folder: Path, command: str = "train"):
    """``folder``'s output lock held by another process for the block."""
    holder = _python(_HOLD, str(folder), command, stdin=subprocess.PIPE, stdout=subprocess.PIPE)
    try:
        assert holder.stdout.readline().strip() == "held"
        yield holder.pid
    finally:
        holder.stdin.close()
        holder.wait(timeout=60)


def free_elsewhere(folder: Path) -> bool:
    """Whether another process can take ``folder``'s output lock now."""
    return _python(_TRY, str(folder)).wait(timeout=60) == 0


def test_output_lock_is_reentrant_within_a_process_and_exclusive_between_processes(tmp_path):
    folder = tmp_path / "out"
    with output_lock(folder, "study (evaluate stage x)"):
        with output_lock(folder / ".." / "out", "evaluate"):  # the same folder, by another path
            assert not free_elsewhere(folder)
        assert not free_elsewhere(folder)  # the inner holder leaving keeps the outer one's lock
        assert "study (evaluate stage x)" in (folder / ".3d43d.lock").read_text()
    assert free_elsewhere(folder)
    with held_elsewhere(folder, "render") as pid:
        with pytest.raises(InputError, match=rf"3d43d render \(pid {pid}\) is writing into this folder"):
            with output_lock(folder, "evaluate"):
                pass
    with output_lock(folder, "evaluate"):  # and free again once the other process let go
        pass


# -- item 1: two trainings into one run folder; study stages ------------------------------------


@pytest.fixture(scope="module")
def data_root(tmp_path_factory):
    return make_eval_dataset(tmp_path_factory.mktemp("faults") / "data", per_category=2, views=4,
                             splits=("train", "val", "test"))


def smoke(root: Path, **overrides):
    return resolve_config("smoke", overrides={"data.root": str(root), "train.max_steps": 2, **overrides})


@pytest.fixture(scope="module")
def trained(data_root, tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("trained") / "run"
    Trainer(smoke(data_root), run_dir, progress=False).run()
    return run_dir


def test_a_second_training_into_a_run_folder_stops_naming_the_first(data_root, tmp_path, capsys):
    run_dir = tmp_path / "k1"
    trainer = Trainer(smoke(data_root), run_dir, progress=False)
    assert not free_elsewhere(run_dir)  # held from the checks until training ends
    trainer.run()
    assert free_elsewhere(run_dir)
    other = tmp_path / "k2"
    with held_elsewhere(other) as pid:
        rc = main(["train", "--preset", "smoke", "--model", "p", "--data", str(data_root), "--out", str(other),
                   "--no-progress"])
        err = capsys.readouterr().err.strip()
    assert rc == 2 and "\n" not in err and f"3d43d train (pid {pid}) is writing into this folder" in err, err
    assert not (other / "checkpoints").exists() and not (other / "config.toml").exists()


def test_under_torchrun_only_rank_0_locks_the_run_folder(tmp_path, monkeypatch):
    trainer = Trainer.__new__(Trainer)  # the lock step alone: a world of 2 would wait for its other rank
    trainer.run_dir, trainer._lock = tmp_path / "run", contextlib.ExitStack()
    monkeypatch.setenv("WORLD_SIZE", "2")
    monkeypatch.setenv("RANK", "1")
    trainer._hold_lock()
    assert free_elsewhere(trainer.run_dir)
    monkeypatch.setenv("RANK", "0")
    trainer._hold_lock()
    assert not free_elsewhere(trainer.run_dir)
    trainer.release()
    assert free_elsewhere(trainer.run_dir)


def test_a_cached_stage_is_locked_while_it_runs_and_its_body_may_lock_it_again(tmp_path):
    from pipelines.stages import Stage

    stage = Stage("evaluate", "x", {"a": 1})
    folder = stage.folder(tmp_path)

    def body(where: Path):
        assert not free_elsewhere(where)
        with output_lock(where, "evaluate"):  # evaluate_runs(out=<the stage folder>)
            pass
        return {"ok": True}

    assert stage.run(tmp_path, body) == {"ok": True} and free_elsewhere(folder)
    second = Stage("train", "y", {"a": 2})
    with held_elsewhere(second.folder(tmp_path), "study (train stage y)") as pid:
        with pytest.raises(InputError, match=rf"study \(train stage y\) \(pid {pid}\) is writing"):
            second.run(tmp_path, lambda where: pytest.fail("the body ran"))
    assert not second.is_done(tmp_path)


# -- item 19: two evaluations into one --out ------------------------------------------------------


def test_a_second_evaluation_into_one_out_stops(tmp_path):
    root = make_eval_dataset(tmp_path / "data", categories=("ball",), per_category=1, views=3)
    (tmp_path / "r").mkdir()
    out = tmp_path / "ev"
    with held_elsewhere(out, "evaluate") as pid:
        with pytest.raises(InputError, match=rf"3d43d evaluate \(pid {pid}\) is writing into this folder"):
            evaluate_runs([tmp_path / "r"], root, out, EvaluationConfig(views=(1,), **SMALL),
                          load_model=stand_in_loader({"r": SphereModel()}), progress=False)
    assert not (out / "objects").exists()


# -- item 2: evaluation rows reused from another data set -----------------------------------------


def test_evaluation_rows_are_not_reused_from_another_data_set_with_the_same_objects(tmp_path):
    from PIL import Image

    ds = make_eval_dataset(tmp_path / "ds", categories=("ball",), per_category=2, views=3)
    alt = tmp_path / "ds_alt"
    shutil.copytree(ds, alt)
    for image in (alt / "ball").glob("*/img/*.png"):  # the same object ids, other (darker) views
        Image.new("RGB", (24, 24), (60, 60, 60)).save(image)
    (tmp_path / "r").mkdir()
    loader = stand_in_loader({"r": SphereModel()})
    config = EvaluationConfig(views=(2,), **SMALL)
    out = tmp_path / "ev"

    def iou(summary):
        return summary["results"]["3D43D"]["2-views/all"]["mean"]["iou"]

    first = evaluate_runs([tmp_path / "r"], ds, out, config, load_model=loader, progress=False)
    other = evaluate_runs([tmp_path / "r"], alt, out, config, load_model=loader, progress=False)
    assert other["reused_objects"] == 0
    fresh = evaluate_runs([tmp_path / "r"], alt, tmp_path / "fresh", config, load_model=loader, progress=False)
    assert iou(other) == pytest.approx(iou(fresh)) and abs(iou(other) - iou(first)) > 0.01
    again = evaluate_runs([tmp_path / "r"], alt, out, config, load_model=loader, progress=False)
    assert again["reused_objects"] == 2 and iou(again) == pytest.approx(iou(fresh))  # the same data: reused


# -- item 20 and 15: provenance and corrupt checkpoints --------------------------------------------


def test_an_interrupted_run_is_evaluated_with_a_warning(data_root, trained, tmp_path, caplog):
    cfg = smoke(data_root, **{"train.max_steps": 3, "train.checkpoint_every": 1, "train.val_every": 1})
    trainer = Trainer(cfg, tmp_path / "run", progress=False)
    stop_before_step(trainer, 2)
    with pytest.raises(KeyboardInterrupt):
        trainer.run()
    with caplog.at_level(logging.WARNING, logger="recon.runs"):
        runs.load_model(tmp_path / "run", "last")
        runs.load_model(tmp_path / "run", "last")
    notes = [r.getMessage() for r in caplog.records if "did not finish" in r.getMessage()]
    assert len(notes) == 1 and "step 2 of 3" in notes[0] and "--resume" in notes[0], notes
    caplog.clear()
    with caplog.at_level(logging.WARNING, logger="recon.runs"):
        runs.load_model(trained, "last")  # a finished run: no word
    assert not caplog.records


def test_a_checkpoint_of_another_model_than_the_runs_config_is_refused(trained, tmp_path, capsys):
    run_dir = tmp_path / "mixed"
    shutil.copytree(trained, run_dir)
    cfg = runs.read_config(run_dir)
    runs.save_config(run_dir, apply_overrides(cfg, {"model.name": "p"}))  # config.toml of another training
    with pytest.raises(InputError, match="checkpoint is of model '3d43d' but the run's config.toml says 'p'") as info:
        runs.load_model(run_dir)
    assert "\n" not in str(info.value) and str(runs.checkpoint_path(run_dir, "best")) in str(info.value)


def test_a_checkpoint_config_missing_a_key_says_so_once(trained, tmp_path, caplog):
    state = runs.read_checkpoint(runs.checkpoint_path(trained, "best"))
    config = json.loads(state["config"])
    del config["data"]["surface_fraction"]
    state["config"] = json.dumps(config)
    old = tmp_path / "old"
    runs.save_checkpoint(runs.checkpoint_path(old, "best"), state)
    shutil.copy(trained / "summary.json", old / "summary.json")
    with caplog.at_level(logging.WARNING, logger="recon.runs"):
        runs.load_model(old)
        runs.load_model(old)
    notes = [r.getMessage() for r in caplog.records]
    assert len(notes) == 1 and "data.surface_fraction" in notes[0] and "default" in notes[0], notes


def test_a_checkpoint_whose_config_is_not_json_is_one_line(trained, tmp_path):
    state = runs.read_checkpoint(runs.checkpoint_path(trained, "best"))
    state["config"] = "{model: 3d43d"
    bad = tmp_path / "bad"
    runs.save_checkpoint(runs.checkpoint_path(bad, "best"), state)
    with pytest.raises(InputError, match="'config' is not a JSON table") as info:
        runs.load_model(bad)
    assert str(runs.checkpoint_path(bad, "best")) in str(info.value)


# -- item 10: training lengths -----------------------------------------------------------------------


def test_a_negative_max_steps_or_no_epochs_is_refused(data_root, tmp_path, capsys):
    with pytest.raises(InputError, match="train.max_steps must be >= 1"):
        smoke(data_root, **{"train.max_steps": -5})
    with pytest.raises(InputError, match="train.epochs must be >= 1"):
        smoke(data_root, **{"train.epochs": 0})
    rc = main(["train", "--preset", "smoke", "--data", str(data_root), "--out", str(tmp_path / "r"), "--no-progress",
               "--train.max_steps=-5"])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and err.startswith("error:") and "\n" not in err and "max_steps" in err, err
    assert not (tmp_path / "r").exists()


# -- item 8: a full disk while a checkpoint is written -------------------------------------------------


@pytest.mark.parametrize("failure", [
    RuntimeError("[enforce fail at inline_container.cc:672] . PytorchStreamWriter failed writing file data/3: "
                 "file write failed"),
    OSError(errno.ENOSPC, "No space left on device"),
])
def test_a_full_disk_while_saving_a_checkpoint_is_one_line_and_keeps_the_previous_one(failure, tmp_path, monkeypatch):
    path = runs.checkpoint_path(tmp_path / "run", "last")
    runs.save_checkpoint(path, {"step": 1})
    before = path.read_bytes()

    def full(obj, f, *args, **kwargs):
        Path(f).write_bytes(b"half")  # part of the file was written
        raise failure

    monkeypatch.setattr(torch, "save", full)
    with pytest.raises(InputError, match="disk is full") as info:
        runs.save_checkpoint(path, {"step": 2})
    message = str(info.value)
    assert message.startswith(str(path)) and "\n" not in message and "previous checkpoint is kept" in message
    assert path.read_bytes() == before and [p.name for p in path.parent.iterdir()] == ["last.pt"]


# -- item 4: batch-norm statistics recomputed on the run's own data -------------------------------------


def test_batch_norm_recomputation_checks_and_finds_the_runs_training_data(data_root, tmp_path, monkeypatch, capsys):
    shutil.copytree(data_root, tmp_path / "a" / "data")
    monkeypatch.chdir(tmp_path / "a")
    Trainer(smoke(Path("data")), Path("run"), progress=False).run()  # trained with a relative --data
    # another data set where the run's data were (and at its data.root from here): refused, naming both
    os.replace(tmp_path / "a" / "data", tmp_path / "kept")
    make_eval_dataset(tmp_path / "a" / "data", per_category=3, views=4, splits=("train", "val", "test"))
    rc = main(["evaluate", "--run", "run", "--data", str(data_root), "--views", "2", "--out", str(tmp_path / "ev"),
               "--no-progress", "--batch_norm_batches", "2", "--workers", "1", "--extraction.resolution_0", "8",
               "--extraction.upsampling_steps", "1", "--metrics.n_surface_points", "500", "--no-reprojection"])
    err = capsys.readouterr().err.strip()
    _, cfg, info = runs.load_model(tmp_path / "a" / "run")
    assert rc == 2 and "\n" not in err and info["dataset_id"] in err and "holds tiny-spheres:" in err, err
    # the run and its own data move together, the current folder elsewhere: found beside the run
    from recon.batchnorm import training_data_root

    shutil.rmtree(tmp_path / "a" / "data")
    os.replace(tmp_path / "kept", tmp_path / "a" / "data")
    os.replace(tmp_path / "a", tmp_path / "moved")
    (tmp_path / "elsewhere").mkdir()
    monkeypatch.chdir(tmp_path / "elsewhere")
    _, cfg, info = runs.load_model(tmp_path / "moved" / "run")
    assert training_data_root(cfg, info, tmp_path / "moved" / "run").resolve() == (tmp_path / "moved" / "data").resolve()
