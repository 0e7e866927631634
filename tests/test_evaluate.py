import csv
import json
from pathlib import Path

import numpy as np
import pytest

from helpers_eval import SphereModel, make_eval_dataset, sphere_cameras, stand_in_loader
import torch

from recon.evaluate import EvaluationConfig, evaluate_runs
from recon.predict import reconstruct
from recon.views import choose_views, parse_regime, view_directions
from recon.extraction import ExtractionConfig, dense_config
from recon.metrics import WORST_DISTANCE, MetricsConfig, iou, mesh_occupancy
from core.errors import InputError

SMALL = dict(
    extraction=ExtractionConfig(resolution_0=8, upsampling_steps=1),
    metrics=MetricsConfig(n_surface_points=2000),
)


def _T(views: int) -> np.ndarray:
    return np.stack([T for _, T, _, _ in sphere_cameras(views, 16)])


def test_choose_views_is_seeded_distinct_and_respects_regimes():
    T = _T(12)  # elevations 0..60 deg
    a = choose_views(T, 3, "all", seed=0, key="cat/obj")
    assert a == choose_views(T, 3, "all", seed=0, key="cat/obj")
    assert len(set(a)) == 3
    # another object or another seed: other views (20 draws of 3 among 12 give 19.1 distinct sets on average)
    by_key = {frozenset(choose_views(T, 3, "all", seed=0, key=f"cat/obj-{k}")) for k in range(20)}
    by_seed = {frozenset(choose_views(T, 3, "all", seed=s, key="cat/obj")) for s in range(20)}
    assert len(by_key) >= 15 and len(by_seed) >= 15, (len(by_key), len(by_seed))
    elevation = np.degrees(np.arcsin(view_directions(T)[:, 1]))
    high = choose_views(T, 2, "elevation:30:60", seed=0, key="cat/obj")
    assert all(30 - 1e-6 <= elevation[v] <= 60 + 1e-6 for v in high)
    narrow = choose_views(T, 2, "within:40", seed=0, key="cat/obj")
    d = view_directions(T)[narrow]
    assert np.degrees(np.arccos(np.clip(d[0] @ d[1], -1, 1))) <= 40 + 1e-6
    with pytest.raises(InputError, match="the object has 1"):
        choose_views(T, 2, "elevation:0:1", seed=0, key="cat/obj")
    with pytest.raises(InputError, match="within 1 degrees"):
        choose_views(T, 3, "within:1", seed=0, key="cat/obj")


def test_a_noise_regime_gives_its_base_regimes_views_and_every_level_the_same_axes():
    from recon.metrics import pose_errors
    from recon.views import camera_noise
    from render.inverse.poses import rotation_error_deg

    T = _T(12)
    for base in ("all", "elevation:30:60", "within:40"):
        clean = choose_views(T, 3, base, seed=0, key="cat/obj")
        assert choose_views(T, 3, f"{base}+noise:1:0.01", seed=0, key="cat/obj") == clean
        assert choose_views(T, 3, f"{base}+noise:5:0.02", seed=0, key="cat/obj") == clean
    chosen = T[choose_views(T, 4, "all", seed=0, key="cat/obj")]
    assert camera_noise(chosen, "all", 0, "cat/obj") is chosen
    one, three = (camera_noise(chosen, f"all+noise:{deg}:0.01", 0, "cat/obj") for deg in (1, 3))
    assert np.array_equal(one[0], chosen[0]) and np.array_equal(three[0], chosen[0])  # view 0: the reference
    for k in range(1, 4):
        assert rotation_error_deg(one[k], chosen[k]) == pytest.approx(1.0)
        assert rotation_error_deg(three[k], chosen[k]) == pytest.approx(3.0)
        # the same axis at both levels: the 3-degree rotation is the 1-degree one applied three times
        step = one[k][:, :3] @ chosen[k][:, :3].T
        assert np.allclose(three[k][:, :3] @ chosen[k][:, :3].T, step @ step @ step, atol=1e-9)
    assert rotation_error_deg(camera_noise(chosen, "all+noise:1:0.01", 0, "cat/other")[1], one[1]) > 0.01
    # the recorded pose errors: means over the 4 views, view 0 exact
    errors = pose_errors(one, chosen)
    assert (errors.rotation_deg, errors.centre) == pytest.approx((3 * 1.0 / 4, 3 * 0.01 / 4))
    assert np.isnan(errors.pixels)  # no points: no pixel error
    exact = pose_errors(chosen, chosen, np.eye(3), np.ones((5, 3)))
    assert (exact.rotation_deg, exact.centre, exact.pixels) == (0.0, 0.0, 0.0)


def test_run_labels_name_the_model_and_the_folder_only_when_needed():
    from recon.evaluate import label_folder, run_labels

    assert run_labels([Path("a/run"), Path("b/run")], ["3d43d", "occnet"]) == ["3D43D", "OccNet"]
    assert run_labels([Path("a/x"), Path("b/y"), Path("c/run")], ["3d43d", "3d43d", "p+c"]) == [
        "3D43D (x)", "3D43D (y)", "P+C"]
    assert run_labels([Path("a/x"), Path("a/x")], ["occnet"] * 2) == ["OccNet (x)", "OccNet (x)-2"]
    assert label_folder("3D43D (x)-2") == "3D43D_x_-2" and label_folder("P+C") == "P+C"


def test_a_narrow_baseline_inside_an_elevation_band():
    from recon.views import base_regime

    T = _T(24)  # elevations 0..60 deg
    elevation = np.degrees(np.arcsin(view_directions(T)[:, 1]))
    regime = "elevation:15:45+within:40"
    spec = parse_regime(regime)
    assert (spec.kind, spec.low, spec.high, spec.degrees) == ("elevation", 15.0, 45.0, 40.0)
    assert base_regime(regime + "+noise:3:0.01") == regime and base_regime("all+noise:3:0.01") == "all"
    for key in ("cat/a", "cat/b", "cat/c"):
        chosen = choose_views(T, 3, regime, seed=0, key=key)
        assert len(set(chosen)) == 3 and all(15 - 1e-6 <= elevation[v] <= 45 + 1e-6 for v in chosen)
        d = view_directions(T)[chosen]
        assert (np.degrees(np.arccos(np.clip(d[1:] @ d[0], -1, 1))) <= 40 + 1e-6).all()  # all near the first
        assert choose_views(T, 3, regime + "+noise:1:0.01", seed=0, key=key) == chosen
    with pytest.raises(InputError, match="lie within 1 degrees"):
        choose_views(T, 2, "elevation:15:45+within:1", seed=0, key="cat/a")


@pytest.mark.parametrize("spec", ["some", "elevation:10", "elevation:30:10", "within:-3", "within:x", "all+within:45",
                                  "within:45+within:30", "elevation:0:9+within:0", "elevation:0:9+noise:1:0.01+within:5",
                                  "all+noise:1", "all+noise:-1:0.01", "all+noise:1:0.01+noise:2:0.01"])
def test_bad_regimes_are_input_errors(spec):
    with pytest.raises(InputError, match="viewpoint regime"):
        parse_regime(spec)
    with pytest.raises(InputError):
        EvaluationConfig(viewpoints=(spec,))


def test_evaluate_two_runs_end_to_end_and_resume(tmp_path):
    root = make_eval_dataset(tmp_path / "data")
    runs = [tmp_path / "runs" / "good", tmp_path / "runs" / "empty"]
    for r in runs:
        r.mkdir(parents=True)
        (r / "best.pt").write_bytes(b"weights v1")  # what the stand-in loader names as checkpoint
    loader = stand_in_loader({"good": SphereModel(), "empty": SphereModel(empty=True)},
                             model_names={"good": "3d43d", "empty": "occnet"})
    config = EvaluationConfig(views=(1, 2), viewpoints=("all", "elevation:20:60"), save_meshes=True, **SMALL)
    out = tmp_path / "eval"
    summary = evaluate_runs(runs, root, out, config, load_model=loader, progress=False)

    with open(out / "objects.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 * 4 * 2 * 2  # runs x objects x view counts x regimes
    good = [r for r in rows if r["run"] == "3D43D"]
    empty = [r for r in rows if r["run"] == "OccNet"]
    assert all(r["status"] == "ok" and float(r["iou"]) > 0.5 for r in good)
    assert all(r["status"] == "empty" and float(r["iou"]) == 0 and float(r["chamfer_l1"]) == pytest.approx(WORST_DISTANCE)
               for r in empty)
    # the same views for every model
    key = lambda r: (r["category"], r["model_id"], r["views"], r["viewpoints"])
    assert {key(r): r["view_ids"] for r in good} == {key(r): r["view_ids"] for r in empty}
    # the brighter views give the good model a larger sphere: metrics depend on the chosen views
    assert len({round(float(r["iou"]), 4) for r in good}) > 1

    cell = summary["results"]["OccNet"]["1-views/all"]
    assert cell["empty"] == 4 and cell["objects"] == 4 and cell["failed"] == 0
    assert summary["results"]["3D43D"]["2-views/all"]["mean"]["iou"] > 0.5
    assert summary["dataset_id"].startswith("tiny-spheres:")
    on_disk = json.loads((out / "summary.json").read_text())
    assert on_disk["runs"]["3D43D"]["info"]["dataset_id"] == "tiny-spheres:train"
    assert "model" in on_disk["runs"]["3D43D"]["config"]

    table = (out / "table.md").read_text()
    assert table.count("## ") == 4 and "Chamfer-L1 ↓ (×10: 1 = max edge/10) · 3D43D" in table
    section = table.split("## 2 views, viewpoints `all`")[1].split("##")[0]
    body = [line for line in section.splitlines() if line.startswith("| ")][1:]
    assert [line.split(" | ")[0] for line in body] == ["| Ball", "| Orb", "| **mean**"]
    assert "OccNet: 4 empty" in section
    assert list((out / "meshes" / "3D43D").rglob("*.ply")) and not (out / "meshes" / "OccNet").exists()

    # resume: everything reused; a cached object is not recomputed (its stored value comes back)
    cached = out / "objects" / "3D43D" / "ball" / "ball-00000.json"
    stored = json.loads(cached.read_text())
    stored["rows"][0]["iou"] = 0.125
    cached.write_text(json.dumps(stored))
    (out / "objects" / "3D43D" / "orb" / "orb-00001.json").unlink()
    again = evaluate_runs(runs, root, out, config, load_model=loader, progress=False)
    assert again["reused_objects"] == 7
    with open(out / "objects.csv") as f:
        assert float(next(csv.DictReader(f))["iou"]) == 0.125
    # new weights in a checkpoint: recomputed
    (runs[0] / "best.pt").write_bytes(b"weights v2")
    assert evaluate_runs(runs, root, out, config, load_model=loader, progress=False)["reused_objects"] == 4
    # other settings: recomputed
    other = evaluate_runs(runs, root, out, EvaluationConfig(views=(1, 2), viewpoints=("all", "elevation:20:60"),
                          seed=5, **SMALL), load_model=loader, progress=False)
    assert other["reused_objects"] == 0


def test_failed_prediction_counts_as_worst_case(tmp_path):
    root = make_eval_dataset(tmp_path / "data", categories=("ball",), per_category=1, views=3)
    (tmp_path / "r").mkdir()
    config = EvaluationConfig(views=(2,), viewpoints=("elevation:80:90",), **SMALL)  # no view that high
    summary = evaluate_runs([tmp_path / "r"], root, tmp_path / "out", config,
                            load_model=stand_in_loader({"r": SphereModel()}), progress=False)
    cell = summary["results"]["3D43D"]["2-views/elevation:80:90"]
    assert cell["failed"] == 1 and cell["mean"]["iou"] == 0.0
    with open(tmp_path / "out" / "objects.csv") as f:
        row = next(csv.DictReader(f))
    assert row["status"] == "failed" and "the object has 0" in row["reason"]


def test_more_views_than_the_data_has_is_refused_before_any_work(tmp_path):
    root = make_eval_dataset(tmp_path / "data", categories=("ball",), per_category=1, views=3)
    (tmp_path / "r").mkdir()
    with pytest.raises(InputError, match="up to 5 input views, this object has 3"):
        evaluate_runs([tmp_path / "r"], root, tmp_path / "out", EvaluationConfig(views=(1, 5), **SMALL),
                      load_model=stand_in_loader({"r": SphereModel()}), progress=False)
    assert not (tmp_path / "out").exists()


def test_object_with_nan_ground_truth_is_named_failed_and_the_evaluation_goes_on(tmp_path):
    root = make_eval_dataset(tmp_path / "data", categories=("ball",), per_category=2, views=3,
                             splits=("test", "test"))
    broken = root / "ball" / "ball-00001" / "pointcloud.npz"
    with np.load(broken) as f:
        arrays = dict(f)
    arrays["points"] = np.full_like(arrays["points"], np.nan)
    np.savez(broken, **arrays)
    (tmp_path / "r").mkdir()
    summary = evaluate_runs([tmp_path / "r"], root, tmp_path / "out", EvaluationConfig(views=(1,), **SMALL),
                            load_model=stand_in_loader({"r": SphereModel()}), progress=False)
    cell = summary["results"]["3D43D"]["1-views/all"]
    assert cell["objects"] == 2 and cell["failed"] == 1
    with open(tmp_path / "out" / "objects.csv") as f:
        rows = {r["model_id"]: r for r in csv.DictReader(f)}
    assert rows["ball-00001"]["status"] == "failed" and "pointcloud.npz" in rows["ball-00001"]["reason"]
    assert "non-finite" in rows["ball-00001"]["reason"] and rows["ball-00000"]["status"] == "ok"


def test_bad_inputs(tmp_path):
    root = make_eval_dataset(tmp_path / "data", categories=("ball",), per_category=1, views=3)
    with pytest.raises(InputError, match="no test2.lst"):
        evaluate_runs([tmp_path], root, tmp_path / "o", EvaluationConfig(split="test2"), load_model=stand_in_loader({}))
    with pytest.raises(InputError, match="at least one run"):
        evaluate_runs([], root, tmp_path / "o", load_model=stand_in_loader({}))
    with pytest.raises(InputError, match="views"):
        EvaluationConfig(views=(0,))


def test_evaluate_command_on_a_smoke_run(tmp_path, capsys):
    """End to end: ``3d43d train --preset smoke`` then ``3d43d evaluate`` on its run folder."""
    from pipelines.cli import main

    root = make_eval_dataset(tmp_path / "data", per_category=1, views=4, splits=("train", "val", "test"))
    run_dir = tmp_path / "runs" / "smoke"
    assert main(["train", "--preset", "smoke", "--data", str(root), "--out", str(run_dir), "--no-progress",
                 "--train.max_steps", "2", "--train.val_every", "2"]) == 0
    out = tmp_path / "eval"
    argv = ["evaluate", "--run", str(run_dir), "--run", str(run_dir), "--data", str(root), "--out", str(out),
            "--views", "2", "--viewpoints", "all,within:120", "--no-progress",
            "--extraction.resolution_0", "8", "--extraction.upsampling_steps", "1", "--metrics.n_surface_points", "1000"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    # two columns, same run twice: the model's name with the run folder, made unique
    assert "3D43D (smoke)  2 views" in printed and "3D43D (smoke)-2  2 views" in printed
    summary = json.loads((out / "summary.json").read_text())
    assert summary["runs"]["3D43D (smoke)"]["info"]["step"] == 2
    cells = summary["results"]
    assert cells["3D43D (smoke)"]["2-views/within:120"]["mean"] == cells["3D43D (smoke)-2"]["2-views/within:120"]["mean"]
    # Two worker processes (the default is 2; the call above ran them) give what one process gives.
    serial = tmp_path / "eval-serial"
    assert main([*argv[:8], str(serial), *argv[9:], "--workers", "1"]) == 0
    one = json.loads((serial / "summary.json").read_text())["results"]
    for run, row in cells.items():
        for cell, values in row.items():
            assert one[run][cell]["mean"] == pytest.approx(values["mean"], abs=1e-6, nan_ok=True), (run, cell)
    bad = list(argv)
    bad[2] = str(tmp_path / "runs" / "nope")
    assert main(bad) == 2
    assert "no such run folder" in capsys.readouterr().err

    # MISE against the dense grid on the trained model's field
    from recon.data import load_views
    from recon.runs import load_model

    model, _, info = load_model(run_dir)
    views = load_views(root / "ball" / "ball-00000", [0, 2], info["image_size"], image_folder="auto")
    probe = np.random.default_rng(0).uniform(-0.55, 0.55, (20_000, 3))
    # after 2 steps the field lies above the default threshold (0.2) everywhere: extract at the
    # level that 30% of the cube exceeds, so that there is a surface to find
    with torch.no_grad():
        code = model.encode(views["images"][None], views["K"][None], views["T"][None])
        field = torch.sigmoid(model.decode(code, torch.tensor(probe, dtype=torch.float32)[None]))[0]
    config = ExtractionConfig(resolution_0=8, upsampling_steps=2, threshold=float(field.quantile(0.7)))
    mise = reconstruct(model, views["images"], views["K"], views["T"], config, torch.device("cpu"))
    dense = reconstruct(model, views["images"], views["K"], views["T"], dense_config(config), torch.device("cpu"))
    # both meshes have a surface that holds some of the probe points, not all (two empty meshes
    # have IoU 1), and the comparison tells a mesh moved by 5% of the cube from the dense one
    assert len(mise.mesh.faces) > 0 and len(dense.mesh.faces) > 0, (len(mise.mesh.faces), len(dense.mesh.faces))
    inside_dense, inside_mise = mesh_occupancy(dense.mesh, probe), mesh_occupancy(mise.mesh, probe)
    assert 0.01 < inside_dense.mean() < 0.99 and 0.01 < inside_mise.mean() < 0.99
    agreement = iou(inside_mise, inside_dense)
    moved = iou(mesh_occupancy(dense.mesh.copy().apply_translation([0.055, 0, 0]), probe), inside_dense)
    print(f"smoke model: IoU(MISE, dense) {agreement:.4f} (dense moved by 0.055: {moved:.4f}), inside "
          f"{inside_dense.mean():.3f}, queries x{dense.n_queries / mise.n_queries:.1f} fewer")
    assert agreement >= 0.99 and moved < 0.95 and mise.n_queries < dense.n_queries


# ---------------------------------------------------------------------------------------------
# 3d43d reconstruct
# ---------------------------------------------------------------------------------------------


class RecordingSphereModel(SphereModel):
    """SphereModel that keeps the inputs of its last encode call."""

    def encode(self, images, K, T):
        self.seen = (images, K, T)
        return super().encode(images, K, T)


def _user_inputs(tmp_path, sizes=((40, 30), (24, 24)), mask=False):
    from PIL import Image

    cams, files = [], []
    for k, ((W, H), (K, T, _, _)) in enumerate(zip(sizes, sphere_cameras(len(sizes), 1))):
        K = np.array([[50.0, 0, W / 2], [0, 50.0, H / 2], [0, 0, 1]])
        path = tmp_path / f"photo{k}.png"
        pixels = np.zeros((H, W, 3), np.uint8)
        pixels[..., 0] = 200  # red everywhere
        Image.fromarray(pixels).save(path)
        files.append(path)
        if mask:
            m = np.zeros((H, W), np.uint8)
            m[: H // 2] = 255
            Image.fromarray(m).save(tmp_path / f"mask{k}.png")
        cams.append({"file": f"img/{path.name}", "K": K.tolist(), "T": T.tolist()})
    cameras = tmp_path / "cameras.json"
    cameras.write_text(json.dumps({"frame": "opencv", "coordinates": "normalized", "views": cams}))
    return files, cameras


def _reconstruct(monkeypatch, tmp_path, model, files, cameras, *extra):
    import recon.runs
    from pipelines.cli import main

    monkeypatch.setattr(recon.runs, "load_model", stand_in_loader({"run": model}, image_size=16))
    (tmp_path / "run").mkdir(exist_ok=True)
    argv = ["reconstruct", "--run", str(tmp_path / "run"), *map(str, files), "--cameras", str(cameras),
            "-o", str(tmp_path / "mesh.ply"), "--extraction.resolution_0", "8", "--extraction.upsampling_steps", "1", *extra]
    return main(argv)


def test_reconstruct_resizes_images_and_scales_K(monkeypatch, tmp_path, capsys):
    import trimesh

    files, cameras = _user_inputs(tmp_path)
    model = RecordingSphereModel()
    # the images are given in reverse order: cameras are matched by file name
    assert _reconstruct(monkeypatch, tmp_path, model, files[::-1], cameras) == 0
    images, K, T = model.seen
    assert images.shape == (1, 2, 3, 16, 16)
    np.testing.assert_allclose(K[0, 0].numpy(), [[50 * 16 / 24, 0, 8], [0, 50 * 16 / 24, 8], [0, 0, 1]], rtol=1e-6)
    np.testing.assert_allclose(K[0, 1].numpy(), [[50 * 16 / 40, 0, 8], [0, 50 * 16 / 30, 8], [0, 0, 1]], rtol=1e-6)
    mesh = trimesh.load(tmp_path / "mesh.ply")
    assert len(mesh.faces) > 0 and "wrote" in capsys.readouterr().out
    assert _reconstruct(monkeypatch, tmp_path, model, files, cameras, "--faces", "100") == 0
    assert len(trimesh.load(tmp_path / "mesh.ply").faces) <= 110
    assert "to the budget of 100" in capsys.readouterr().out


def test_reconstruct_masks_the_background(monkeypatch, tmp_path):
    files, cameras = _user_inputs(tmp_path, mask=True)
    model = RecordingSphereModel()
    masks = [tmp_path / "mask0.png", tmp_path / "mask1.png"]
    assert _reconstruct(monkeypatch, tmp_path, model, files, cameras, "--masks", *map(str, masks)) == 0
    image = model.seen[0][0, 1]  # (3, 16, 16), top half object (red), bottom half white background
    np.testing.assert_allclose(image[:, -1, 0].numpy(), [1, 1, 1], atol=1e-6)
    np.testing.assert_allclose(image[:, 0, 0].numpy(), [200 / 255, 0, 0], atol=1e-2)


def test_reconstruct_bad_inputs_are_one_line_errors(monkeypatch, tmp_path, capsys):
    files, cameras = _user_inputs(tmp_path)
    model = SphereModel()
    assert _reconstruct(monkeypatch, tmp_path, model, files[:1] + [tmp_path / "other.png"], cameras) == 2
    assert "no such image" in capsys.readouterr().err  # matched by order; the second file is missing
    assert _reconstruct(monkeypatch, tmp_path, model, files + [files[0]], cameras) == 2
    assert "given twice" in capsys.readouterr().err
    extra = tmp_path / "photo2.png"
    extra.write_bytes(files[0].read_bytes())
    assert _reconstruct(monkeypatch, tmp_path, model, files + [extra], cameras) == 2
    assert "3 images but 2 cameras" in capsys.readouterr().err
    (tmp_path / "broken.png").write_bytes(b"not a png")
    assert _reconstruct(monkeypatch, tmp_path, model, [files[0], tmp_path / "broken.png"], cameras) == 2
    assert "broken.png: unreadable image" in capsys.readouterr().err
    meta = json.loads(cameras.read_text())
    meta["views"][1]["K"][0][2] = 5000.0  # principal point far outside: the cube projects off the image
    cameras.write_text(json.dumps(meta))
    assert _reconstruct(monkeypatch, tmp_path, model, files, cameras) == 2
    err = capsys.readouterr().err
    assert "does not see the object region" in err and err.count("\n") == 1
    turn = np.diag([-1.0, 1.0, -1.0])  # half a turn about the camera's y axis: looking away
    meta["views"][1]["T"] = (turn @ np.asarray(meta["views"][1]["T"])).tolist()
    cameras.write_text(json.dumps(meta))
    assert _reconstruct(monkeypatch, tmp_path, model, files, cameras) == 2
    assert "behind it" in capsys.readouterr().err


def test_cameras_are_read_once_per_object_and_the_f_score_is_the_first_threshold(tmp_path, monkeypatch):
    from recon import data as data_module

    root = make_eval_dataset(tmp_path / "data")
    run = tmp_path / "runs" / "r"
    run.mkdir(parents=True)
    (run / "best.pt").write_bytes(b"weights")
    calls = []
    real = data_module.read_cameras
    monkeypatch.setattr(data_module, "read_cameras", lambda *a, **k: calls.append(a[0]) or real(*a, **k))
    metrics = MetricsConfig(n_surface_points=2000, fscore_thresholds=(0.02, 0.01))  # not sorted on purpose
    config = EvaluationConfig(views=(1, 2), viewpoints=("all", "elevation:20:60"), reprojection=False,
                              extraction=SMALL["extraction"], metrics=metrics)
    summary = evaluate_runs([run], root, tmp_path / "eval", config, load_model=stand_in_loader({"r": SphereModel()}),
                            progress=False)
    assert len(calls) == len(set(calls)) == 4  # 4 objects, 2 view counts x 2 regimes each
    with open(tmp_path / "eval" / "objects.csv") as f:
        rows = list(csv.DictReader(f))
    assert all(r["fscore"] == r["fscore@0.02"] for r in rows) and any(r["fscore"] != r["fscore@0.01"] for r in rows)
    assert "F-score@2% ↑" in (tmp_path / "eval" / "table.md").read_text()
    assert summary["results"]["3D43D"]["1-views/all"]["mean"]["fscore"] == pytest.approx(
        summary["results"]["3D43D"]["1-views/all"]["mean"]["fscore@0.02"])
