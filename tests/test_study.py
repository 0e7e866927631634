"""A tiny study end to end: every stage, caching, selective retraining, resume, bad study files."""

from __future__ import annotations

import json

import pytest

from pipelines import study as study_mod
from pipelines.cli import main
from pipelines.provenance import code_commit
from pipelines.study import describe_plan, plan_study, run_study
from pipelines.study_config import load_study
from recon.views import NOISE_DRAWS
from core.errors import InputError

TINY = """
name = "tiny"
models = ["3d43d", "occnet"]
train_categories = ["chair"]
test_categories = ["lamp"]
preset = "smoke"

[dataset]
categories = ["chair", "lamp"]
per_category = 4
render.width = 32
render.height = 32
render.spp = 4
render.views.count = 3
splits = [0.5, 0.25, 0.25]

[dataset.ground_truth]
n_uniform = 3000
n_training = 3000
n_pointcloud = 3000

[evaluation]
views = [1, 2]
max_objects = 1

[evaluation.extraction]
resolution_0 = 16
upsampling_steps = 0

[evaluation.metrics]
n_surface_points = 2000

[scope]
qualitative_per_category = 1
"""


def _write(tmp_path, text=TINY, name="tiny.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def _markers(folder):
    return {p.parent.name: p.stat().st_mtime_ns for p in folder.rglob("stage.json")}


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("study")
    cfg = load_study(_write(tmp))
    plan = plan_study(cfg, tmp / "out", tmp / "cache")
    results = run_study(plan, workers=1, progress=False)
    return tmp, plan, results


def test_every_stage_runs_and_report_holds_results(finished):
    tmp, plan, results = finished
    assert all(stage.is_done(root) for stage, root in plan.stages())
    records = results["records"]
    # 2 models x 2 view counts x 1 unseen object
    assert len(records) == 4 and {r["model"] for r in records} == {"3d43d", "occnet"}
    assert all(not r["seen"] and r["category"] == "lamp" for r in records)
    folder = plan.folder
    stored = json.loads((folder / "results.json").read_text())
    assert stored["records"] == records
    md = (folder / "report.md").read_text()
    for r in records:
        if not r["failed"]:
            assert f"{r['iou']:.3f}" in md or r["views"] not in (1, 2)
    assert (folder / "report.html").read_text().count("<table>") >= 2
    assert results["qualitative"] and (folder / results["qualitative"][0]["figure"]).is_file()


def test_qualitative_figure_has_a_3d_scene_the_report_links(finished):
    """Beside each figure a glTF binary: the ground truth, then each model's mesh, side by side along +x."""
    import trimesh

    from pipelines.figures import SCENE_SPACING

    _, plan, results = finished
    shown = results["qualitative"][0]
    glb = plan.folder / shown["scene"]
    scene = trimesh.load(glb, file_type="glb")
    names = set(scene.graph.nodes_geometry)
    assert "ground truth" in names and {"3d43d", "occnet"} & names
    truth = scene.geometry["ground truth"] if "ground truth" in scene.geometry else scene.dump()[0]
    centre = truth.bounds.mean(0)
    assert abs(centre[0]) < 0.3 and truth.extents.max() == pytest.approx(1.0, abs=0.05)  # normalized frame, first
    for i, name in enumerate(("3d43d", "occnet"), start=1):  # each prediction shifted by its place
        if name in scene.geometry:
            assert scene.geometry[name].bounds.mean(0)[0] == pytest.approx(i * SCENE_SPACING, abs=0.6)
    assert f"3D: [{glb.name}]({shown['scene']})" in (plan.folder / "report.md").read_text()


def test_every_stage_records_the_code_that_finished_it_and_the_report_names_it(finished):
    _, plan, results = finished
    times = results["provenance"]["stages"]
    assert len(times) == len(plan.stages()) and {t["code"] for t in times} == {code_commit()}
    md = (plan.folder / "report.md").read_text()
    first = times[0]
    assert f"{first['kind']} {first['name']} {first['seconds'] / 60:.1f} min ({first['finished'][:16]}, code {code_commit()})" in md


def test_second_run_recomputes_nothing(finished):
    tmp, plan, _ = finished
    before = _markers(tmp)
    again = plan_study(load_study(_write(tmp)), tmp / "out", tmp / "cache")
    n = len(again.stages())
    assert describe_plan(again).endswith(f"{n} of {n} stages cached")
    run_study(again, workers=1, progress=False)
    assert _markers(tmp) == before


def test_another_study_reuses_trained_runs_and_evaluations_and_until_stops_after_training(finished, tmp_path):
    tmp, plan, _ = finished
    text = TINY.replace('name = "tiny"', 'name = "other"').replace("views = [1, 2]", "views = [2]")
    other = plan_study(load_study(_write(tmp_path, text, "other.toml")), tmp_path / "out", plan.cache)
    assert all(t.stage.is_done(other.cache) for t in other.trains.values())  # trained once, shared
    # the same run evaluated on the same objects in the same way: evaluated once, shared too
    shared = {e.stage.id for e in plan.evals}
    assert all(e.stage.id in shared and e.stage.is_done(other.cache) for e in other.evals)
    stopped = run_study(other, workers=1, progress=False, until="train")
    assert stopped["stopped_after"] == "train" and set(stopped["runs"]) == {"3d43d", "occnet"}
    assert not (other.folder / "results.json").exists()
    with pytest.raises(InputError, match="until must be"):
        run_study(other, until="evaluate-ish")
    before = _markers(plan.cache)
    results = run_study(other, workers=1, progress=False)
    assert _markers(plan.cache) == before  # the report of the other study recomputed nothing
    assert {(r["model"], r["views"]) for r in results["records"]} == {("3d43d", 2), ("occnet", 2)}
    more = text.replace("max_objects = 1", "max_objects = 2")  # other objects: evaluated anew
    third = plan_study(load_study(_write(tmp_path, more, "third.toml")), tmp_path / "out", plan.cache)
    assert not any(e.stage.is_done(third.cache) for e in third.evals)


def test_changing_one_model_retrains_only_that_model(finished):
    tmp, plan, _ = finished
    text = TINY + '\n[model_overrides."3d43d"]\n"model.variance" = "norm"\n'
    changed = plan_study(load_study(_write(tmp, text, "changed.toml")), tmp / "out", tmp / "cache")
    todo = {(s.kind, s.name) for s, root in changed.stages() if not s.is_done(root)}
    assert todo == {("train", "3d43d"), ("evaluate", "3d43d-1v-all"), ("evaluate", "3d43d-2v-all")}


def test_interrupted_study_resumes(finished, tmp_path, monkeypatch):
    import shutil

    cache = tmp_path / "cache"  # the data set is reused; this test is about the later stages
    shutil.copytree(finished[1].cache / "datasets", cache / "datasets")
    cfg = load_study(_write(tmp_path), {"scope.qualitative_per_category": 0})
    plan = plan_study(cfg, tmp_path / "out", cache)
    real_train = study_mod._train
    calls = []

    def flaky_train(train_plan, *args, **kwargs):
        calls.append(train_plan.model)
        if len(calls) == 2:
            raise KeyboardInterrupt  # killed while training the second model
        return real_train(train_plan, *args, **kwargs)

    monkeypatch.setattr(study_mod, "_train", flaky_train)
    with pytest.raises(KeyboardInterrupt):
        run_study(plan, workers=1, progress=False)
    assert plan.dataset.is_done(plan.cache) and plan.trains["3d43d"].stage.is_done(plan.cache)
    assert not plan.trains["occnet"].stage.is_done(plan.cache)
    first = _markers(tmp_path)
    monkeypatch.setattr(study_mod, "_train", real_train)
    run_study(plan, workers=1, progress=False)
    after = _markers(tmp_path)
    assert all(after[k] == v for k, v in first.items())  # finished stages were not redone
    assert all(s.is_done(r) for s, r in plan.stages())


@pytest.mark.parametrize(
    "text, message",
    [
        ("bogus = 1\n" + TINY, "unknown config key 'bogus'"),
        (TINY + "max_objetcs = 1\n", "unknown config key 'scope.max_objetcs'"),
    ],
)
def test_unknown_keys_fail_before_work(tmp_path, text, message):
    with pytest.raises(InputError, match=message.replace("(", r"\(")):
        load_study(_write(tmp_path, text))
    assert not (tmp_path / "out").exists()


def test_unknown_model_or_train_key_fails_before_work(tmp_path, capsys):
    bad_model = TINY.replace('models = ["3d43d", "occnet"]', 'models = ["3d43d", "pixelnerf"]')
    assert main(["study", str(_write(tmp_path, bad_model)), "--out", str(tmp_path / "out")]) == 2
    assert "unknown model 'pixelnerf'" in capsys.readouterr().err
    bad_key = TINY + '\n[train]\n"train.lr_typo" = 1\n'
    assert main(["study", str(_write(tmp_path, bad_key)), "--out", str(tmp_path / "out"), "--dry-run"]) == 2
    assert "train.lr_typo" in capsys.readouterr().err
    assert not (tmp_path / "out").exists() and not (tmp_path / "runs").exists()


@pytest.mark.parametrize(
    "old, new, message",
    [
        ('train_categories = ["chair"]', 'train_categories = ["sofa"]', r"train_categories \['sofa'\] are not in"),
        ('test_categories = ["lamp"]', 'test_categories = ["table"]', r"test_categories \['table'\] are not in"),
        ("views = [1, 2]", "views = [1, 5]", "asks for 5 input views, the evaluation data set renders 3"),
        ('test_categories = ["lamp"]\n', "", None),
    ],
)
def test_a_plan_the_data_cannot_satisfy_fails_at_dry_run(tmp_path, capsys, old, new, message):
    text = TINY.replace(old, new)
    if message is None:  # evaluation data of the training category only
        text = text.replace("[evaluation]", '[eval_dataset]\ncategories = ["chair"]\n\n[evaluation]')
        message = "nothing unseen to evaluate"
    assert main(["study", str(_write(tmp_path, text)), "--out", str(tmp_path / "o"), "--cache", str(tmp_path / "c"),
                 "--dry-run"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and __import__("re").search(message, err), err
    assert not (tmp_path / "o").exists() and not (tmp_path / "c").exists()


def test_extends_takes_the_base_study_and_merges_tables_key_by_key(tmp_path):
    _write(tmp_path)
    child = 'extends = "tiny.toml"\nname = "child"\n\n[dataset]\nper_category = 6\n\n[evaluation]\nviews = [2]\n'
    cfg = load_study(_write(tmp_path, child, "child.toml"))
    base = load_study(tmp_path / "tiny.toml")
    assert cfg.name == "child" and cfg.dataset.per_category == 6 and cfg.evaluation.views == (2,)
    # everything else of a merged table is the base's, down to nested tables
    assert cfg.dataset.render == base.dataset.render and cfg.dataset.categories == base.dataset.categories
    assert cfg.evaluation.max_objects == base.evaluation.max_objects and cfg.models == base.models
    for text, message in (('extends = "nope.toml"\n', "nope.toml: no such config file"),
                          ('extends = 3\n', "extends must name a study file"),
                          ('extends = "loop.toml"\n', "extends makes a cycle: loop.toml -> loop.toml")):
        with pytest.raises(InputError, match=message):
            load_study(_write(tmp_path, text, "loop.toml"))


def test_shipped_studies_that_promise_to_share_runs_plan_the_same_data_and_runs(tmp_path):
    from pathlib import Path

    studies = Path(__file__).resolve().parent.parent / "studies"
    plans = {name: plan_study(load_study(studies / f"{name}.toml"), tmp_path / "out", tmp_path / "cache")
             for name in ("unseen-categories", "ablation", "view-count", "refinement", "pose-noise")}
    assert len({p.dataset.id for p in plans.values()}) == 1
    assert len({plans[n].eval_dataset.id for n in ("ablation", "refinement", "pose-noise", "unseen-categories")}) == 1
    runs = {model: t.stage.id for p in plans.values() for model, t in p.trains.items()}
    for p in plans.values():  # a model is trained once for all of them
        assert all(runs[model] == t.stage.id for model, t in p.trains.items())
    assert set(plans["view-count"].trains) <= set(plans["unseen-categories"].trains) | set(plans["ablation"].trains)


def test_dry_run_prints_plan(tmp_path, capsys):
    assert main(["study", str(_write(tmp_path)), "--out", str(tmp_path / "o"), "--cache", str(tmp_path / "c"), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "0 of 7 stages cached" in out and "train     3d43d" in out
    assert not (tmp_path / "o").exists()


def test_refinement_adds_columns_scores_and_a_report_section(finished, tmp_path):
    """Evaluation with [evaluation.refine] on the tiny study: "<model>+refine-<variant>" rows on the
    same inputs, reprojection scores, the rank-correlation section of the report."""
    tmp, plan, _ = finished
    text = TINY.replace('name = "tiny"', 'name = "tiny-refine"').replace(
        "[scope]", '[evaluation.refine]\nvariants = ["rgb", "sil", "sil+depth-noisy"]\n\n'
        "[evaluation.refine.settings]\niterations = 6\ndepth_start = 3\ncheck_every = 3\n\n"
        "[evaluation.refine.settings.photometric]\nalbedo_iterations = 2\n\n[scope]")
    text = text.replace("qualitative_per_category = 1", "qualitative_per_category = 0")
    refined = plan_study(load_study(_write(tmp_path, text, "refine.toml")), tmp_path / "out", plan.cache)
    results = run_study(refined, workers=1, progress=False)
    records = results["records"]
    models = {r["model"] for r in records}
    assert models == {f"{model}{variant}" for model in ("3d43d", "occnet")
                      for variant in ("", "+refine-rgb", "+refine-sil", "+refine-sil+depth-noisy")}
    base = {(r["model"], r["object"], r["views"]): r for r in records}
    for r in records:
        assert 0.0 <= r["reproj_iou"] <= 1.0
        assert r["predict_s"] > 0 and r["metrics_s"] > 0
        if "+refine-" in r["model"]:
            assert isinstance(r["refine_accepted"], bool) and r["refine_s"] > 0
            assert not r["refine_reason"].startswith("failed"), r["refine_reason"]  # every variant read its evidence
            if not r["refine_accepted"]:  # the guard kept the input: same metrics as the base row
                assert r["iou"] == pytest.approx(base[(r["model"].split("+")[0], r["object"], r["views"])]["iou"])
    report = (refined.folder / "report.md").read_text()
    assert "Reprojection score and refinement" in report
    assert "| 3D43D + refine (sil+depth-noisy) | RGB + exact masks + noisy depth |" in report
    assert "| 3D43D + refine (rgb) | RGB only |" in report
    assert "## Time per object" in report


def test_refinement_of_chosen_view_counts_only(finished, tmp_path):
    """[evaluation.refine] views = [2] (the demo's way of staying short): refined rows at 2 views
    and none at 1, the report's refinement table with the refined row; a view count that is not
    evaluated is refused when the study loads."""
    tmp, plan, _ = finished
    text = TINY.replace('name = "tiny"', 'name = "tiny-refine-2"').replace(
        "[scope]", '[evaluation.refine]\nvariants = ["sil"]\nviews = [2]\n\n'
        "[evaluation.refine.settings]\niterations = 4\ncheck_every = 2\n\n[scope]")
    text = text.replace("qualitative_per_category = 1", "qualitative_per_category = 0")
    refined = plan_study(load_study(_write(tmp_path, text, "refine2.toml")), tmp_path / "out", plan.cache)
    records = run_study(refined, workers=1, progress=False)["records"]
    views_refined = {r["views"] for r in records if "+refine-" in r["model"]}
    assert views_refined == {2}
    assert {r["views"] for r in records if "+refine-" not in r["model"]} == {1, 2}
    assert "| 3D43D + refine (sil) | RGB + exact masks |" in (refined.folder / "report.md").read_text()
    with pytest.raises(InputError, match=r"evaluation.refine.views \[5\] are not among the evaluated views"):
        load_study(_write(tmp_path, text.replace("views = [2]", "views = [5]"), "refine5.toml"))


def test_a_failed_run_puts_the_previous_report_back(finished, tmp_path, monkeypatch):
    import shutil

    tmp, plan, _ = finished
    folder = tmp_path / "out" / "tiny"
    shutil.copytree(plan.folder, folder)  # a finished study with its report
    before = (folder / "results.json").read_bytes()
    again = plan_study(load_study(_write(tmp)), tmp_path / "out", plan.cache)

    def broken(*args, **kwargs):
        raise RuntimeError("evaluation crashed")

    monkeypatch.setattr(study_mod, "collect_records", broken)
    with pytest.raises(RuntimeError):
        run_study(again, workers=1, progress=False)
    assert (folder / "results.json").read_bytes() == before and (folder / "report.md").is_file()
    assert not (folder / "stale").exists()
    monkeypatch.undo()
    run_study(again, workers=1, progress=False)
    assert (folder / "report.md").is_file() and not (folder / "stale").exists()


def test_camera_noise_regime_with_pose_refinement(finished, tmp_path):
    """The pose-noise study's path: noisy input cameras (views 1..), refinement with pose correction,
    the cameras' rotation error before and after in the records."""
    tmp, plan, _ = finished
    text = TINY.replace('name = "tiny"', 'name = "tiny-poses"').replace("views = [1, 2]", "views = [2]").replace(
        "[evaluation.extraction]", 'viewpoints = ["all+noise:4:0.01"]\n\n[evaluation.extraction]').replace(
        "[scope]", '[evaluation.refine]\nvariants = ["sil+depth+poses"]\n\n'
        "[evaluation.refine.settings]\niterations = 4\ncheck_every = 4\n\n"
        "[evaluation.refine.settings.poses]\niterations_before = 4\n\n[scope]")
    text = text.replace("qualitative_per_category = 1", "qualitative_per_category = 0").replace(
        'models = ["3d43d", "occnet"]', 'models = ["3d43d"]')
    noisy = plan_study(load_study(_write(tmp_path, text, "poses.toml")), tmp_path / "out", plan.cache)
    # a noise cell's cached stage names how its views and noise were drawn; clean cells' ids do not change
    assert [e.stage.inputs.get("noise_draws") for e in noisy.evals] == [NOISE_DRAWS]
    assert all("noise_draws" not in e.stage.inputs for e in plan.evals)
    records = run_study(noisy, workers=1, progress=False)["records"]
    assert {r["model"] for r in records} == {"3d43d", "3d43d+refine-sil+depth+poses"}
    for r in records:
        assert r["viewpoints"] == "all+noise:4:0.01"
        assert r["pose_error_deg"] == pytest.approx(4.0 / 2, abs=1e-6)  # view 1 of 2 is off by 4 degrees
        assert r["centre_error"] == pytest.approx(0.01 / 2, abs=1e-6)  # ... and its centre by 1% of its distance
        assert r["pose_error_px"] > 0.0  # surface points of the true object land elsewhere in view 1
        if "+refine-" in r["model"]:
            assert r["pose_error_after_deg"] >= 0.0 and r["centre_error_after"] >= 0.0 and r["pose_error_px_after"] >= 0.0
    text = (noisy.folder / "report.md").read_text()
    assert "rotation error" in text and "centre error %" in text and "reprojection error px" in text


def test_summary_prints_a_table_only_for_the_kinds_of_category_evaluated(finished):
    from pipelines.cli_study import summary_text

    records = finished[2]["records"]
    unseen_only = [{**r, "seen": False} for r in records]
    seen_only = [{**r, "seen": True} for r in records]
    text = summary_text(unseen_only)
    assert text.startswith("Unseen categories (mean over categories):") and "Seen categories" not in text
    assert "3D43D" in text and "OccNet" in text and "1 view" in text
    text = summary_text(seen_only)
    assert text.startswith("Seen categories (mean over categories):") and "Unseen" not in text
    both = summary_text(unseen_only[:1] + seen_only)
    assert both.index("Unseen categories") < both.index("Seen categories")


def test_shipped_viewpoint_studies_give_every_object_its_views_in_every_regime(tmp_path):
    """An object without enough views in a regime would fail and count with worst-case values: the
    shipped studies' evaluation sets are checked on the viewpoints their data sets will render."""
    from pathlib import Path

    studies = Path(__file__).resolve().parent.parent / "studies"
    for name in ("viewpoint", "pose-noise"):
        plan = plan_study(load_study(studies / f"{name}.toml"), tmp_path / "out", tmp_path / "cache")
        assert study_mod.regime_shortfalls(plan.eval_dataset_config, plan.cfg.evaluation) == []


def test_a_regime_the_rendered_views_cannot_fill_fails_before_any_work(tmp_path):
    from pathlib import Path

    studies = Path(__file__).resolve().parent.parent / "studies"
    text = (studies / "viewpoint.toml").read_text().replace("render.views.count = 96", "render.views.count = 32")
    cfg = load_study(_write(tmp_path, text.replace(', "elevation:15:40+within:45"]', "]"), "viewpoint.toml"))
    with pytest.raises(InputError, match=r"regime 'elevation:50:75' needs 5 views, and 17 evaluation object"):
        plan_study(cfg, tmp_path / "out", tmp_path / "cache")
    # the count is the named regime's own (11; 25 objects fall short in some regime)
    cfg = load_study(_write(tmp_path, text, "viewpoint.toml"))
    with pytest.raises(InputError, match=r"regime 'elevation:15:40\+within:45' needs 5 views, and 11 evaluation object"):
        plan_study(cfg, tmp_path / "out", tmp_path / "cache")
