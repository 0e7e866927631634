"""Ray as an executor, for real (a local Ray instance, a two-node simulated cluster): the same data
set as the local pool, a killed actor's item finished exactly once, one-line errors."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

import ray  # a hard dependency (pyproject.toml): a broken install fails here, it does not skip

from core.atomic import write_text  # noqa: E402
from core.errors import InputError  # noqa: E402
from core.ray_executor import run_on_ray, start_ray  # noqa: E402
from helpers_dataset import make_tiny_dataset  # noqa: E402
from helpers_render import assert_same_renders  # noqa: E402


# the work functions of this module travel to the actors by value (tests/ is not importable there)
ray.cloudpickle.register_pickle_by_value(__import__(__name__))


@pytest.fixture(scope="module")
def local_ray():
    start_ray(None, 2)
    yield
    ray.shutdown()


def _write_once(out: Path, state, item: int, progress) -> tuple[int, str]:
    """Write ``out/item-<k>`` (atomically, once); the first try of item 1 kills its process."""
    target = out / f"item-{item}"
    if target.exists():
        return item, "skipped"
    marker = out / f"tried-{item}"
    if item == 1 and not marker.exists():
        marker.write_text("x")
        os._exit(9)  # the actor's process dies holding this item
    write_text(target, str(item))
    progress(1)
    return item, ray.get_runtime_context().get_node_id()


def test_ray_builds_the_same_data_set_as_local_processes(tmp_path, local_ray):
    _, local = make_tiny_dataset(tmp_path / "local", per_category=2)
    from pipelines.dataset import make_dataset
    from helpers_dataset import tiny_config

    summary = make_dataset(tiny_config(per_category=2), tmp_path / "ray", workers=2, progress=False, executor="ray")
    assert summary["built"] == local["built"] == 4 and summary["failed"] == 0
    assert_same_renders(tmp_path / "ray", tmp_path / "local")  # bit for bit but colour (≤ 1/255)


def test_a_killed_actor_finishes_its_item_exactly_once(tmp_path, local_ray):
    from functools import partial

    results, deaths, progress = {}, [], []
    run_on_ray(lambda: None, partial(_write_once, tmp_path), list(range(4)), 2,
               on_result=results.__setitem__, on_death=lambda i, code: deaths.append(i) or (i, "died"),
               on_progress=progress.append)
    assert not deaths and sorted(results) == [0, 1, 2, 3]
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("item-")) == [f"item-{k}" for k in range(4)]
    assert (tmp_path / "tried-1").exists() and sum(progress) == 4
    assert not [p for p in tmp_path.rglob("*") if ".tmp" in p.name]


def test_objects_render_on_both_nodes_of_a_two_node_cluster(tmp_path):
    from functools import partial

    from ray.cluster_utils import Cluster

    ray.shutdown()  # the module's local instance, if a test before started it
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    cluster.add_node(num_cpus=1)
    try:
        ray.init(address=cluster.address, log_to_driver=False)
        results = {}
        run_on_ray(lambda: None, partial(_write_once, tmp_path), [0, 2, 3, 4, 5, 6], 2,
                   on_result=lambda i, r: results.__setitem__(i, r[1]), on_death=lambda i, c: (i, "died"),
                   address=cluster.address)
        assert len(set(results.values())) == 2  # both nodes' actors did work
        # and a real data set, one renderer per node, into the shared root
        from helpers_dataset import tiny_config
        from pipelines.dataset import make_dataset
        summary = make_dataset(tiny_config(per_category=2), tmp_path / "data", workers=2, progress=False,
                               executor="ray", ray_address=cluster.address)
        assert summary["built"] == 4 and summary["failed"] == 0
        assert len(summary["ray_nodes"]) == 2 and sum(summary["ray_nodes"].values()) == 4
    finally:
        ray.shutdown()
        cluster.shutdown()


def test_bad_executor_settings_are_one_line_errors(tmp_path, capsys):
    from pipelines.cli import main
    from pipelines.dataset import make_dataset
    from helpers_dataset import tiny_config

    with pytest.raises(InputError, match="unknown executor 'spark'"):
        make_dataset(tiny_config(), tmp_path / "a", executor="spark")
    with pytest.raises(InputError, match="cannot reach the Ray cluster at 127.0.0.1:1: nothing answers"):
        start_ray("127.0.0.1:1", 2)
    with pytest.raises(InputError, match="auto or HOST:PORT"):
        start_ray("somewhere", 2)
    with pytest.raises(SystemExit) as info:  # argparse: one usage line naming the flag and the choices
        main(["dataset", "make", "--out", str(tmp_path / "b"), "--executor", "dask"])
    assert info.value.code == 2
    assert "invalid choice: 'dask' (choose from 'local', 'ray')" in capsys.readouterr().err


def test_render_through_ray_equals_the_local_render(tmp_path, local_ray):
    from helpers_render import write_meshes
    from pipelines.cli import main

    write_meshes(tmp_path / "in")
    flags = ["--width", "32", "--height", "24", "--spp", "2", "--views.count", "4"]
    assert main(["render", str(tmp_path / "in"), "--out", str(tmp_path / "serial"), *flags]) == 0
    assert main(["render", str(tmp_path / "in"), "--out", str(tmp_path / "ray"), "--executor", "ray",
                 "--workers", "2", *flags]) == 0
    assert_same_renders(tmp_path / "ray", tmp_path / "serial")


def test_evaluation_through_ray_equals_the_local_evaluation(tmp_path, local_ray):
    import csv

    import helpers_eval
    from helpers_eval import SphereModel, make_eval_dataset, stand_in_loader
    from recon.evaluate import EvaluationConfig, evaluate_runs
    from recon.extraction import ExtractionConfig
    from recon.metrics import MetricsConfig

    ray.cloudpickle.register_pickle_by_value(helpers_eval)
    root = make_eval_dataset(tmp_path / "data")
    run = tmp_path / "runs" / "r"
    run.mkdir(parents=True)
    (run / "best.pt").write_bytes(b"weights")
    config = EvaluationConfig(views=(1, 2), reprojection=False, extraction=ExtractionConfig(resolution_0=8, upsampling_steps=1),
                              metrics=MetricsConfig(n_surface_points=1000))
    loader = stand_in_loader({"r": SphereModel()})
    local = evaluate_runs([run], root, tmp_path / "local", config, load_model=loader, progress=False)
    remote = evaluate_runs([run], root, tmp_path / "ray", config, load_model=loader, progress=False,
                           executor="ray", workers=2)
    assert remote["results"] == local["results"]
    with open(tmp_path / "ray" / "objects.csv") as f, open(tmp_path / "local" / "objects.csv") as g:
        drop = ("predict_s", "metrics_s")
        assert [{k: v for k, v in r.items() if k not in drop} for r in csv.DictReader(f)] == [
            {k: v for k, v in r.items() if k not in drop} for r in csv.DictReader(g)]
    again = evaluate_runs([run], root, tmp_path / "ray", config, load_model=loader, progress=False, executor="ray")
    assert again["reused_objects"] == 4  # the driver wrote each object's cache: a rerun resumes


def test_a_study_runs_its_data_sets_and_evaluation_on_ray(tmp_path, local_ray):
    from pipelines.study import plan_study, run_study
    from pipelines.study_config import load_study
    from test_study import TINY

    (tmp_path / "tiny.toml").write_text(TINY)
    # with batch-norm statistics recomputed by the driver: the actors must get them (same numbers)
    overrides = {"models": ["occnet"], "scope.qualitative_per_category": 0, "evaluation.views": [1],
                 "evaluation.checkpoint": "last", "evaluation.batch_norm_batches": 2}
    local = run_study(plan_study(load_study(tmp_path / "tiny.toml", overrides), tmp_path / "a", tmp_path / "ca"),
                      workers=1, progress=False)
    remote = run_study(plan_study(load_study(tmp_path / "tiny.toml", {**overrides, "executor.kind": "ray"}),
                                  tmp_path / "b", tmp_path / "cb"), workers=2, progress=False)
    key = lambda r: (r["model"], r["category"], r["object"], r["views"])  # noqa: E731
    pick = lambda rs: sorted((key(r), round(r["iou"], 6)) for r in rs)  # noqa: E731
    assert pick(remote["records"]) == pick(local["records"])
    assert remote["config"]["executor"]["kind"] == "ray"
