"""Sweeps: one study per variant, one table, resumable; bad sweep files fail before any work."""

from __future__ import annotations

import json

import pytest

from pipelines.cli import main
from pipelines.sweep import SweepConfig, SweepVariant, load_sweep, run_sweep, sweep_table
from core.errors import InputError
from test_study import TINY

SWEEP = """
name = "tiny-sweep"
description = "does a smaller evaluation grid change the headline?"
study = "tiny.toml"
set = { models = ["occnet"], "scope.qualitative_per_category" = 0, "evaluation.views" = [1] }

[[variants]]
name = "baseline"

[[variants]]
name = "longer"
factor = "training length"
description = "6 instead of 4 steps"
set = { train = { "train.max_steps" = 6 } }
"""


def _write(tmp_path, sweep=SWEEP):
    (tmp_path / "tiny.toml").write_text(TINY)
    path = tmp_path / "sweep.toml"
    path.write_text(sweep)
    return path


def test_sweep_runs_each_variant_once_and_tabulates_the_difference(tmp_path, capsys):
    path = _write(tmp_path)
    argv = ["sweep", str(path), "--out", str(tmp_path / "out"), "--cache", str(tmp_path / "cache"), "--quiet"]
    assert main(argv) == 0
    assert "2 of 2 variants done" in capsys.readouterr().out
    folder = tmp_path / "out" / "tiny-sweep"
    results = json.loads((folder / "results.json").read_text())
    assert set(results["variants"]) == {"baseline", "longer"} and not results["errors"]
    base = results["variants"]["baseline"]["metrics"]["occnet"]["iou@1v"]
    longer = results["variants"]["longer"]["metrics"]["occnet"]["iou@1v"]
    report = (folder / "report.md").read_text()
    row = next(line for line in report.splitlines() if "`longer`" in line)
    assert f"{longer:.3f} ({longer - base:+.3f})" in row and "training length" in row
    assert "Machine:" in report and "Command: `3d43d" in report
    paired = next(line for line in report.splitlines() if line.startswith("| `longer` | OccNet | 1v |"))
    assert f"| {longer - base:+.3f} |" in paired  # the paired mean is the difference of the means
    # each variant is a study of its own, with its own report naming machine, commit and stage times
    study = (tmp_path / "out" / "tiny-sweep-longer" / "report.md").read_text()
    assert "Wall time per stage" in study and "train occnet" in study and "Command: `3d43d sweep" in study
    # the two variants share the data set; the second run recomputes nothing
    assert len(list((tmp_path / "cache" / "datasets").iterdir())) == 1
    marks = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("stage.json")}
    assert len(marks) == 5  # data set, two trainings, two evaluations
    assert main(argv) == 0
    assert marks == {p: p.stat().st_mtime_ns for p in tmp_path.rglob("stage.json")}
    # a changed evaluation setting: both variants' reports are from other settings, so they run
    # again (their trainings stay cached), with new evaluation stages beside the old ones
    path.write_text(SWEEP.replace('"evaluation.views" = [1]', '"evaluation.views" = [1], "evaluation.seed" = 1'))
    assert main(argv) == 0
    after = {p: p.stat().st_mtime_ns for p in tmp_path.rglob("stage.json")}
    assert len(after) == 7 and {p: after[p] for p in marks} == marks


def test_a_committed_variant_report_stands_without_its_cache(tmp_path, capsys):
    """A variant's report made from today's inputs counts as finished when the cache behind it is
    gone (a fresh clone with committed results): --report-only tabulates it and a sweep does not
    retrain it; a report from other inputs does not count."""
    import shutil

    path = _write(tmp_path)
    out, cache = tmp_path / "out", tmp_path / "cache"
    assert main(["sweep", str(path), "--out", str(out), "--cache", str(cache), "--quiet", "--only", "baseline"]) == 0
    shutil.rmtree(cache)
    committed = tmp_path / "committed"
    shutil.copytree(out / "tiny-sweep-baseline", committed / "tiny-sweep-baseline")
    argv = ["sweep", str(path), "--out", str(committed), "--cache", str(cache), "--quiet"]
    assert main(argv + ["--report-only"]) == 0
    assert "1 of 2 variants done" in capsys.readouterr().out and not cache.exists()
    report = (committed / "tiny-sweep" / "report.md").read_text()
    assert "| `longer` | not run yet" in report
    ran = next(line for line in report.splitlines() if line.startswith("* `baseline`"))
    assert "; ran 20" in ran and "CPU cores" in ran and "code " in ran
    # a sweep over the committed folder runs only the missing variant (its data set is rebuilt)
    assert main(argv + ["--only", "baseline,longer"]) == 0
    assert "2 of 2 variants done" in capsys.readouterr().out
    assert [p.name.split("-")[0] for p in (cache / "train").iterdir()] == ["occnet"]  # one training: longer's
    # the same report with another study config no longer stands for the baseline
    results_path = committed / "tiny-sweep-baseline" / "results.json"
    results = json.loads(results_path.read_text())
    for stage in results["provenance"]["stages"]:
        stage.pop("id")  # an older report: compared by config, data set and runs
    results_path.write_text(json.dumps(results))
    assert main(argv + ["--report-only"]) == 0 and "2 of 2" in capsys.readouterr().out
    # training overrides written another way for the same trainings (a preset value pinned in the
    # sweep file after the preset changed): the training ids still match, so the report stands
    results["config"]["train"] = {"train.max_steps": 4}
    results_path.write_text(json.dumps(results))
    assert main(argv + ["--report-only"]) == 0 and "2 of 2" in capsys.readouterr().out
    trained = results["runs"]["occnet"]["stage"]
    results["runs"]["occnet"]["stage"] = "0" * 12  # another training: it no longer stands
    results_path.write_text(json.dumps(results))
    assert main(argv + ["--report-only"]) == 0 and "1 of 2" in capsys.readouterr().out
    results["runs"]["occnet"]["stage"] = trained
    results["config"]["evaluation"]["seed"] = 7
    results_path.write_text(json.dumps(results))
    assert main(argv + ["--report-only"]) == 0 and "1 of 2" in capsys.readouterr().out


def test_bad_sweeps_fail_before_any_work(tmp_path):
    path = _write(tmp_path, SWEEP.replace('"train.max_steps" = 6', '"train.max_stepz" = 6'))
    with pytest.raises(InputError, match="variant 'longer'.*max_stepz"):
        load_sweep(path)
    for text, message in ((SWEEP.replace('study = "tiny.toml"', 'study = "nope.toml"'), "no such config file"),
                          (SWEEP.replace('name = "longer"', 'name = "baseline"'), "distinct"),
                          (SWEEP.split("[[variants]]")[0], "at least one"),
                          (SWEEP.replace("factor =", "factr ="), "factr")):
        with pytest.raises(InputError, match=message):
            load_sweep(_write(tmp_path, text))
    cfg, studies = load_sweep(_write(tmp_path))
    with pytest.raises(InputError, match="unknown variants"):
        run_sweep(cfg, studies, tmp_path / "out", tmp_path / "cache", only=("nope",))
    assert not (tmp_path / "out").exists() and not (tmp_path / "cache").exists()


def test_differences_within_the_seed_variants_own_are_in_italics(tmp_path):
    cfg = SweepConfig(name="s", variants=tuple(SweepVariant(n) for n in ("base", "seed", "small", "large")),
                      noise_variants=("seed",))
    iou = {"base": 0.40, "seed": 0.41, "small": 0.395, "large": 0.45}
    summaries = {n: {"metrics": {"3d43d": {"iou@1v": v}}, "stages": []} for n, v in iou.items()}
    rows = {line.split("|")[2].strip(): line.split("|")[3].strip() for line in sweep_table(cfg, summaries).splitlines()[2:]}
    assert rows["`base`"] == "0.400" and rows["`seed`"] == "0.410 (+0.010)"  # the yardstick itself: plain
    assert rows["`small`"] == "*0.395 (-0.005)*" and rows["`large`"] == "0.450 (+0.050)"
    for name in ("base", "nope"):  # the yardstick must be another variant of the sweep
        with pytest.raises(InputError, match="noise_variants"):
            load_sweep(_write(tmp_path, f'noise_variants = ["{name}"]\n' + SWEEP))


def test_the_yardstick_of_several_seed_repeats_is_the_largest_of_their_differences():
    """Known answer: repeats at +0.010 and -0.030 make the yardstick 0.030, so -0.020 and +0.025 are
    in italics and +0.040 is not; both repeats stay plain, and the paragraph names them together."""
    from pipelines.sweep import _noise_paragraph

    cfg = SweepConfig(name="s", noise_variants=("seed-1", "seed-2"),
                      variants=tuple(SweepVariant(n) for n in ("base", "seed-1", "seed-2", "a", "b", "c")))
    iou = {"base": 0.40, "seed-1": 0.41, "seed-2": 0.37, "a": 0.38, "b": 0.425, "c": 0.44}
    summaries = {n: {"metrics": {"3d43d": {"iou@1v": v}}, "stages": []} for n, v in iou.items()}
    rows = {line.split("|")[2].strip(): line.split("|")[3].strip() for line in sweep_table(cfg, summaries).splitlines()[2:]}
    assert rows["`seed-1`"] == "0.410 (+0.010)" and rows["`seed-2`"] == "0.370 (-0.030)"
    assert rows["`a`"] == "*0.380 (-0.020)*" and rows["`b`"] == "*0.425 (+0.025)*" and rows["`c`"] == "0.440 (+0.040)"
    assert _noise_paragraph(cfg).startswith("`seed-1` and `seed-2` repeat the baseline with another seed")
    del summaries["seed-2"]  # a repeat not run yet is no yardstick: seed-1's 0.010 alone
    rows = {line.split("|")[2].strip(): line.split("|")[3].strip() for line in sweep_table(cfg, summaries).splitlines()[2:]}
    assert rows["`a`"] == "0.380 (-0.020)"


def test_a_variant_against_another_is_measured_from_it_with_that_ones_seed_repeat():
    """Known answer: ``steps`` is against ``off`` (0.50), so its Δ is +0.010, within ``off``'s own
    repeat (+0.020) and in italics, though 0.110 from the baseline is larger than ``seed``'s; the
    paired rows name the reference, and each repeat row stays plain."""
    from pipelines.sweep import reference_differences

    cfg = SweepConfig(name="s", noise_variants=("seed",), variants=(
        SweepVariant("base"), SweepVariant("seed"), SweepVariant("off", noise_variants=("off-seed",)),
        SweepVariant("off-seed", against="off"), SweepVariant("steps", against="off"),
        SweepVariant("wide", against="off")))
    iou = {"base": 0.40, "seed": 0.41, "off": 0.50, "off-seed": 0.52, "steps": 0.51, "wide": 0.45}
    objects = {n: {"a/1": v, "b/2": v} for n, v in iou.items()}
    summaries = {n: {"metrics": {"3d43d": {"iou@1v": v}}, "stages": [], "objects": {"3d43d": {"iou@1v": objects[n]}}}
                 for n, v in iou.items()}
    rows = {line.split("|")[2].strip(): line.split("|")[3].strip() for line in sweep_table(cfg, summaries).splitlines()[2:]}
    assert rows["`off`"] == "0.500 (+0.100)" and rows["`off-seed` vs `off`"] == "0.520 (+0.020)"
    assert rows["`steps` vs `off`"] == "*0.510 (+0.010)*" and rows["`wide` vs `off`"] == "0.450 (-0.050)"
    paired = {(r["variant"], r["against"]): r["interval"].value for r in reference_differences(cfg, summaries)}
    assert paired == pytest.approx({("seed", "base"): 0.01, ("off", "base"): 0.10, ("off-seed", "off"): 0.02,
                                    ("steps", "off"): 0.01, ("wide", "off"): -0.05})


def test_a_variant_against_another_starts_from_its_settings(tmp_path):
    """``later`` is against ``longer``: it keeps longer's 6 steps and adds its own seed; the common
    ``set`` still holds for both."""
    text = SWEEP + '\n[[variants]]\nname = "later"\nagainst = "longer"\nset = { train = { "train.seed" = 3 } }\n'
    _, studies = load_sweep(_write(tmp_path, text))
    assert studies["later"].train == {"train.max_steps": 6, "train.seed": 3}
    assert studies["later"].models == studies["baseline"].models == ("occnet",)
    assert studies["longer"].train == {"train.max_steps": 6}


def test_bad_references_fail_when_the_sweep_is_read(tmp_path):
    longer = 'name = "longer"\nfactor'
    for text, message in (
            (SWEEP.replace(longer, 'name = "longer"\nagainst = "shorter"\nfactor'), "earlier variant"),
            (SWEEP.replace(longer, 'name = "longer"\nagainst = "longer"\nfactor'), "earlier variant"),
            (SWEEP.replace('name = "baseline"', 'name = "baseline"\nnoise_variants = ["longer"]'), "sweep's own"),
            (SWEEP.replace(longer, 'name = "longer"\nnoise_variants = ["baseline"]\nfactor'), "measured against it")):
        with pytest.raises(InputError, match=message):
            load_sweep(_write(tmp_path, text))


def test_variants_are_paired_with_the_baseline_over_the_objects_both_evaluated():
    """Known answer: a variant 0.1 better on every shared object is +0.100 with a zero-width
    interval; objects only one side has do not count; the model both lack is left out."""
    from pipelines.sweep import reference_differences, differences_table

    cfg = SweepConfig(name="s", variants=(SweepVariant("base"), SweepVariant("better")))
    base = {"a/1": 0.2, "a/2": 0.4, "b/3": 0.6, "b/4": 0.1}
    better = {k: v + 0.1 for k, v in base.items() if k != "b/4"} | {"c/5": 0.9}
    summaries = {"base": {"metrics": {}, "stages": [], "objects": {"3d43d": {"iou@5v": base}}},
                 "better": {"metrics": {}, "stages": [], "objects": {"3d43d": {"iou@5v": better},
                                                                     "occnet": {"iou@5v": better}}}}
    (row,) = reference_differences(cfg, summaries)
    assert (row["variant"], row["model"], row["cell"]) == ("better", "3d43d", "iou@5v")
    i = row["interval"]
    assert i.value == pytest.approx(0.1) and i.low == pytest.approx(0.1) and i.high == pytest.approx(0.1)
    assert (i.objects, i.categories, i.resolved) == (3, 2, True)
    assert "| `better` | 3D43D | 5v | +0.100 | [+0.100, +0.100] | 3 | yes |" in differences_table(cfg, summaries)
    del summaries["base"]
    assert differences_table(cfg, summaries) == ""


def test_paper_row_holds_the_papers_means():
    cfg = SweepConfig(name="s", variants=(SweepVariant("base"),))
    summaries = {"base": {"metrics": {"occnet": {"iou@1v": 0.1, "fscore@5v": 0.05}, "3d43d": {"iou@1v": 0.2, "fscore@5v": 0.3}},
                          "stages": []}}
    assert "paper" not in sweep_table(cfg, summaries)
    last = sweep_table(cfg, summaries, ("table-4",)).splitlines()[-1].split("|")
    # columns: OccNet IoU 1v, OccNet F@1% 5v, 3D43D IoU 1v, 3D43D F@1% 5v (IoU first within a model)
    assert [c.strip() for c in last[3:7]] == ["0.226", "0.347", "0.356", "0.662"]


def test_shipped_sweep_loads_and_steps_2x_can_be_seeded_from_steps_4x(tmp_path):
    """studies/gap.toml plans; its steps-2x runs differ from steps-4x's only in a key a resumed run
    may change (train.max_steps), so a step-3000 checkpoint of steps-4x resumes into steps-2x."""
    from pathlib import Path

    from pipelines.study import plan_study
    from recon.train import RESUMABLE_CHANGES, config_differences

    cfg, studies = load_sweep(Path(__file__).resolve().parents[1] / "studies" / "gap.toml")
    assert cfg.variants[0].name == "baseline" and cfg.noise_variants == ("seed-1",)
    assert cfg.noise_of("jitter-off") == ("jitter-off-seed-1", "jitter-off-seed-2")
    plans = {n: plan_study(studies[n], tmp_path / "out", tmp_path / "cache") for n in ("steps-2x", "steps-4x")}
    for model in ("3d43d", "occnet"):
        short, long = plans["steps-2x"].trains[model], plans["steps-4x"].trains[model]
        assert short.stage.id != long.stage.id and short.stage.inputs["dataset"] == long.stage.inputs["dataset"]
        assert config_differences(short.config, long.config) == ["train.max_steps"]
        assert "train.max_steps" in RESUMABLE_CHANGES
        assert (short.config.train.max_steps, long.config.train.max_steps) == (3000, 6000)


def test_shipped_ablation_seeds_share_runs_with_ablation_and_the_gap_sweep(tmp_path):
    """studies/ablation-seeds.toml: its seed-0 is studies/ablation.toml (no new training), its
    seeds train different runs, and seed-1's and seed-2's 3D43D are the gap sweep's jitter-off-seed-1
    and jitter-off-seed-2 runs (the gap sweep keeps the jittered preset it started from; jitter-off
    is today's cpu preset)."""
    from pathlib import Path

    from pipelines.study import plan_study
    from pipelines.study_config import load_study

    studies_dir = Path(__file__).resolve().parents[1] / "studies"
    cfg, studies = load_sweep(studies_dir / "ablation-seeds.toml")
    assert [v.name for v in cfg.variants] == ["seed-0", "seed-1", "seed-2"] and cfg.noise_variants == ("seed-1", "seed-2")
    plan = {n: plan_study(s, tmp_path / "out", tmp_path / "cache") for n, s in studies.items()}
    ablation = plan_study(load_study(studies_dir / "ablation.toml"), tmp_path / "out", tmp_path / "cache")
    ids = {n: {m: t.stage.id for m, t in p.trains.items()} for n, p in plan.items()}
    assert ids["seed-0"] == {m: t.stage.id for m, t in ablation.trains.items()}
    assert set(ids) == {"seed-0", "seed-1", "seed-2"} and all(set(v) == {"p", "p+c", "3d43d"} for v in ids.values())
    assert len({i for v in ids.values() for i in v.values()}) == 9
    _, gap = load_sweep(studies_dir / "gap.toml")
    def gap_3d43d(variant: str) -> str:
        return plan_study(gap[variant], tmp_path / "out", tmp_path / "cache").trains["3d43d"].stage.id

    assert gap_3d43d("jitter-off-seed-1") == ids["seed-1"]["3d43d"] != gap_3d43d("seed-1")
    assert gap_3d43d("jitter-off-seed-2") == ids["seed-2"]["3d43d"]
    assert gap_3d43d("jitter-off") == ids["seed-0"]["3d43d"]


def test_shipped_pose_schedule_baseline_is_the_pose_noise_study(tmp_path):
    """studies/pose-schedule.toml: its baseline's two cells are pose-noise.toml's cached stages, and
    each other variant changes only the pose settings (new evaluations, the same trained run)."""
    from pathlib import Path

    from pipelines.study import plan_study
    from pipelines.study_config import load_study

    studies_dir = Path(__file__).resolve().parents[1] / "studies"
    cfg, studies = load_sweep(studies_dir / "pose-schedule.toml")
    noise = plan_study(load_study(studies_dir / "pose-noise.toml"), tmp_path / "out", tmp_path / "cache")
    plans = {n: plan_study(s, tmp_path / "out", tmp_path / "cache") for n, s in studies.items()}
    noise_ids = {e.stage.id for e in noise.evals}
    base = {e.stage.id for e in plans[cfg.variants[0].name].evals}
    assert len(base) == 2 and base <= noise_ids
    for name, plan in plans.items():
        assert plan.trains["3d43d"].stage.id == noise.trains["3d43d"].stage.id
        if name != cfg.variants[0].name:
            assert not {e.stage.id for e in plan.evals} & (base | noise_ids)
