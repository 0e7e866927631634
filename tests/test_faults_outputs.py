"""Issue 40, outputs and settings: every command checks its outputs before any work (one line naming
the flag and the path), render refuses other settings into the same ``--out``, huge numbers are
bounded up front, names are one folder, a failed study re-run keeps the previous report."""

from __future__ import annotations

import errno
import json
import socket
import tempfile
from pathlib import Path

import pytest

from core.errors import InputError
from helpers_render import write_meshes
from pipelines.cli import main
from render import layout

SMALL = {"--width": "16", "--height": "16", "--spp": "1", "--views.count": "2"}
SMALL_ARGS = [w for item in SMALL.items() for w in item]
TINY_SET = ["--views", "2", "--res", "16", "--spp", "1", "--sampler", "sphere", "--ground_truth.n_uniform", "512",
            "--ground_truth.n_training", "512", "--ground_truth.n_pointcloud", "512", "--splits", "1,0,0"]


def _error(capsys, argv: list[str]) -> str:
    """The one-line error ``argv`` ends with (exit status 2)."""
    assert main(argv) == 2, argv
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    return err


def _tree(root: Path) -> dict[str, bytes]:
    return {p.relative_to(root).as_posix(): p.read_bytes() for p in sorted(root.rglob("*")) if p.is_file()}


# --- item 3: render into an --out rendered with other settings -------------------------------


def test_render_refuses_other_settings_into_the_same_out_naming_them(tmp_path, capsys):
    mesh = write_meshes(tmp_path / "in")["box"]
    out = tmp_path / "r"

    def argv(**changed: str) -> list[str]:
        flags = {**SMALL, **{f"--{k.replace('__', '.')}": v for k, v in changed.items()}}
        return ["render", str(mesh), "--out", str(out)] + [w for item in flags.items() for w in item]

    assert main(argv()) == 0
    capsys.readouterr()
    before = _tree(out)
    for changed, named in (({"views__count": "3"}, "views.count 2 -> 3"), ({"width": "24"}, "width 16 -> 24"),
                           ({"views__kind": "ring"}, 'views.kind "sphere" -> "ring"')):
        err = _error(capsys, argv(**changed))
        assert "holds another render" in err and named in err, err
    assert _tree(out) == before  # the old views are not kept as if they were the new ones: nothing written
    assert main(argv(threads="1")) == 0  # where it runs is no setting of the renders
    assert "skipped 1 (already done)" in capsys.readouterr().out
    assert json.loads((out / "render.json").read_text())["config"]["views"]["count"] == 2


# --- items 5 and 7: outputs of one command colliding, or of the wrong kind ---------------------


def test_two_outputs_naming_one_file_are_refused_before_any_work(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    mesh = write_meshes(tmp_path / "in")["box"]
    views = tmp_path / "views"
    views.mkdir()
    refine = ["refine", str(mesh), "--views", str(views)]
    err = _error(capsys, refine + ["-o", "X.ply", "--json", "sub/../X.ply"])
    assert "-o and --json name the same file" in err
    err = _error(capsys, refine + ["-o", str(tmp_path / "P.ply"), "--json", "P.cameras.json", "--refine-poses"])
    assert "--json and --cameras-out name the same file" in err
    err = _error(capsys, refine + ["-o", "P.ply", "--cameras-out", "P.ply", "--refine-poses"])
    assert "-o and --cameras-out name the same file" in err
    assert not list(tmp_path.glob("*.ply")) and not list(tmp_path.glob("*.json"))


def test_outputs_of_the_wrong_kind_are_one_line_errors_in_every_command(tmp_path, capsys):
    mesh = write_meshes(tmp_path / "in")["box"]
    a_file, a_folder = tmp_path / "taken", tmp_path / "folder.ply"
    a_file.write_text("x")
    a_folder.mkdir()
    views = tmp_path / "views"
    views.mkdir()
    cases = [
        (["render", str(mesh), "--out", str(a_file / "sub")], f"--out cannot be written: {a_file} is a file"),
        (["dataset", "make", "--out", str(a_file), "--per-category", "1", "--categories", "car"],
         "--out must be a folder, this is a file"),
        (["dataset", "check", str(tmp_path / "ds"), "--json", str(a_folder)], "--json must name a file, this is a folder"),
        (["train", "--preset", "smoke", "--data", str(tmp_path / "ds"), "--out", str(a_file)],
         "--out must be a folder, this is a file"),
        (["evaluate", "--run", str(tmp_path / "run"), "--data", str(tmp_path / "ds"), "--out", str(a_file)],
         "--out must be a folder, this is a file"),
        (["reconstruct", "--run", str(tmp_path / "run"), str(tmp_path / "a.png"), "--cameras", str(tmp_path / "c.json"),
          "-o", str(a_folder)], "-o must name a file, this is a folder"),
        (["refine", str(mesh), "--views", str(views), "-o", str(a_folder)], "-o must name a file, this is a folder"),
        (["score", str(mesh), "--views", str(views), "--json", str(a_folder)], "--json must name a file, this is a folder"),
    ]
    for argv, message in cases:
        assert message in _error(capsys, argv), argv


def test_an_output_on_a_read_only_file_system_is_one_line_before_the_work(tmp_path, capsys, monkeypatch):
    read_only = tmp_path / "ro"
    read_only.mkdir()
    real = tempfile.mkstemp

    def mkstemp(*args, dir=None, **kwargs):  # the file system of ``ro`` refuses every new file
        if dir is not None and Path(dir).resolve().is_relative_to(read_only):
            raise OSError(errno.EROFS, "Read-only file system")
        return real(*args, dir=dir, **kwargs)

    monkeypatch.setattr(tempfile, "mkstemp", mkstemp)
    mesh = write_meshes(tmp_path / "in")["box"]
    views = tmp_path / "views"
    views.mkdir()
    err = _error(capsys, ["score", str(mesh), "--views", str(views), "--json", str(read_only / "s.json")])
    assert f"{read_only / 's.json'}: --json cannot be written: Read-only file system" in err
    err = _error(capsys, ["render", str(mesh), "--out", str(read_only / "new" / "r"), *SMALL_ARGS])
    assert "--out cannot be written: Read-only file system" in err and not (read_only / "new").exists()


def test_check_outputs_passes_writable_outputs_and_leaves_nothing(tmp_path):
    from core.outputs import ROOT_FILES, check_outputs

    check_outputs(files={"-o": tmp_path / "a" / "b.ply", "--json": None}, folders={"--out": tmp_path / "run"},
                  datasets={"--data-out": tmp_path / "ds"}, inputs={"--data": tmp_path / "other"})
    assert list(tmp_path.iterdir()) == []  # checked, not created
    assert layout.DATASET_FILE in ROOT_FILES


# --- item 16: outputs written into a data set ---------------------------------------------------


def test_outputs_inside_a_data_set_are_refused(tmp_path, capsys):
    ds = tmp_path / "ds"
    (ds / "car" / "car-00000").mkdir(parents=True)
    (ds / "dataset.json").write_text('{"id": "x", "config": {}}')
    run = tmp_path / "run"
    for out in (ds, ds / "ev"):
        err = _error(capsys, ["evaluate", "--run", str(run), "--data", str(ds), "--out", str(out)])
        assert "--out is inside the data set --data" in err
    err = _error(capsys, ["train", "--preset", "smoke", "--data", str(ds), "--out", str(ds / "car" / "run")])
    assert "--out is inside the data set --data" in err
    other = tmp_path / "other"  # a plain folder as --data: an output inside it is refused all the same
    other.mkdir()
    err = _error(capsys, ["evaluate", "--run", str(run), "--data", str(other), "--out", str(other)])
    assert "--out is inside the data set --data" in err
    mesh = write_meshes(tmp_path / "in")["box"]
    err = _error(capsys, ["render", str(mesh), "--out", str(ds / "car" / "car-00000" / "r"), *SMALL_ARGS])
    assert f"--out is inside the data set {ds}" in err
    err = _error(capsys, ["dataset", "make", "--out", str(ds / "car" / "more"), "--per-category", "1"])
    assert f"--out is inside the data set {ds}" in err
    assert sorted(p.name for p in ds.rglob("*")) == ["car", "car-00000", "dataset.json"]


# --- item 9: huge numbers bounded up front ----------------------------------------------------


def test_huge_numbers_are_refused_with_the_reason(tmp_path, capsys):
    from pipelines.dataset import DatasetConfig
    from render.renderer import RenderSettings
    from render.viewpoints import ViewpointConfig

    with pytest.raises(InputError, match="per_category must be in 0..100000.*listed before the first is built"):
        DatasetConfig(per_category=99999999999999999999)
    with pytest.raises(InputError, match="views.count must be <= 1,000,000.*draws every pose of an object at once"):
        ViewpointConfig(count=10**9)
    with pytest.raises(InputError, match="100000 views of 64x64 would hold 8.0 GiB"):  # sampled fine, too many to render
        RenderSettings(views=ViewpointConfig(count=100_000))
    with pytest.raises(InputError, match="width and height must be <= 16384"):
        RenderSettings(width=100000)
    with pytest.raises(InputError, match="samples per view; Mitsuba traces"):
        RenderSettings(spp=10**8)
    with pytest.raises(InputError, match="would hold 7.8 GiB of images.*per object"):
        RenderSettings(width=2000, height=2000, views=ViewpointConfig(count=100))
    RenderSettings(width=1024, height=1024, spp=256, views=ViewpointConfig(count=100))  # large, still fine
    err = _error(capsys, ["dataset", "make", "--out", str(tmp_path / "ds"), "--per_category", "99999999999999999999"])
    assert "per_category must be in 0..100000" in err and not (tmp_path / "ds").exists()


# --- item 17: an empty mesh folder; dataset check of failed objects and empty categories -------


def test_empty_mesh_folder_and_dataset_check_of_failures_and_empty_categories(tmp_path, capsys):
    import trimesh

    empty = tmp_path / "empty"
    empty.mkdir()
    err = _error(capsys, ["dataset", "make", "--out", str(tmp_path / "none"), "--meshes", str(empty), *TINY_SET])
    assert "no mesh files" in err and str(empty) in err and not (tmp_path / "none" / "dataset.json").exists()

    meshes = tmp_path / "things"
    meshes.mkdir()
    trimesh.creation.icosphere(subdivisions=2).export(meshes / "ball.ply")
    (meshes / "broken.obj").write_text("v 0 0 0\nv 1 0 0\nv nan 1 0\nf 1 2 3\n")
    root = tmp_path / "data"
    assert main(["dataset", "make", "--out", str(root), "--meshes", str(meshes), *TINY_SET]) == 1
    capsys.readouterr()
    (root / "gone").mkdir()  # a category whose every object failed: split lists, no objects
    for split in layout.SPLITS:
        (root / "gone" / f"{split}.lst").write_text("")
    assert main(["dataset", "check", str(root), "--json", str(tmp_path / "problems.json")]) == 1
    out = capsys.readouterr().out
    assert "things/broken: failed to build (failures.json):" in out and "NaN" in out
    assert "ROOT: category gone has no objects" in out and out.strip().endswith(
        "FAILED: 1 objects with problems, data-set files with problems")
    report = json.loads((tmp_path / "problems.json").read_text())
    assert set(report) == {"ROOT", "things/broken"}


# --- item 11: study and sweep names are one folder -----------------------------------------------


@pytest.mark.parametrize("name", ["../escape", "", "..", ".", "/tmp/abs", "a/b"])
def test_study_names_that_are_paths_are_refused(tmp_path, capsys, name):
    from test_study import TINY

    path = tmp_path / "s.toml"
    path.write_text(TINY.replace('name = "tiny"', f"name = {json.dumps(name)}"))
    err = _error(capsys, ["study", str(path), "--dry-run", "--out", str(tmp_path / "out"), "--cache", str(tmp_path / "c")])
    assert f"name {name!r} must be one plain folder name" in err and str(path) in err
    assert not (tmp_path / "out").exists()


def test_sweep_names_that_are_paths_are_refused(tmp_path):
    from pipelines.sweep import load_sweep
    from test_study import TINY

    (tmp_path / "tiny.toml").write_text(TINY)
    variants = '[[variants]]\nname = "baseline"\n\n[[variants]]\nname = "{}"\n'
    for sweep_name, variant, message in (("gap", "../../x", "variant name '../../x' must be one plain folder name"),
                                         ("../up", "ok", "name '../up' must be one plain folder name")):
        path = tmp_path / "sweep.toml"
        path.write_text(f'name = "{sweep_name}"\nstudy = "tiny.toml"\n\n' + variants.format(variant))
        with pytest.raises(InputError, match=message.replace(".", r"\.")):
            load_sweep(path)


# --- item 12: a failed re-run of a study keeps the previous report ------------------------------


def test_a_failed_re_run_restores_the_previous_report(tmp_path, monkeypatch):
    from pipelines import study as study_mod
    from pipelines.study import plan_study, run_study
    from pipelines.study_config import load_study
    from test_study import TINY

    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    plan = plan_study(load_study(path), tmp_path / "out", tmp_path / "cache")
    folder = plan.folder
    (folder / "plots").mkdir(parents=True)
    (folder / "figures").mkdir()
    old = {"results.json": '{"records": [], "runs": {}}', "report.md": "# old", "report.html": "<p>old",
           "plots/iou.png": "old plot", "figures/a.png": "old figure"}
    for name, text in old.items():
        (folder / name).write_text(text)

    def fails(*args, **kwargs):
        (folder / "figures").mkdir(exist_ok=True)
        (folder / "figures" / "new.png").write_text("half a new run")  # written before the failure
        raise RuntimeError("the data set cannot be built")

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    for broken, error in ((fails, RuntimeError), (interrupted, KeyboardInterrupt)):
        monkeypatch.setattr(study_mod, "_build_dataset", broken)
        with pytest.raises(error):
            run_study(plan, workers=1, progress=False)
        assert _tree(folder) == {name: text.encode() for name, text in old.items()}  # as it was, no stale/


# --- item 21: a bad Ray address writes nothing; report --summary names what it leaves out -------


def test_a_bad_ray_address_fails_before_anything_is_written(tmp_path, capsys):
    with socket.socket() as s:  # a port where nothing listens
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    base = ["dataset", "make", "--per-category", "1", "--categories", "car", "--executor", "ray"]
    for address, message in (("nonsense", "--ray-address must be auto or HOST:PORT"),
                             ("host:99999", "--ray-address must be auto or HOST:PORT"),
                             (f"127.0.0.1:{port}", "nothing answers there")):
        out = tmp_path / f"ds-{len(address)}"
        assert message in _error(capsys, base + ["--out", str(out), "--ray-address", address])
        assert not (out / "dataset.json").exists(), address
    mesh = write_meshes(tmp_path / "in")["box"]
    out = tmp_path / "r"
    err = _error(capsys, ["render", str(mesh), "--out", str(out), "--executor", "ray", "--ray-address",
                          f"127.0.0.1:{port}", *SMALL_ARGS])
    assert "nothing answers there" in err and not (out / "render.json").exists()


def test_report_summary_says_which_study_it_leaves_out(tmp_path, capsys):
    study = tmp_path / "no-tables"
    study.mkdir()
    (study / "results.json").write_text(json.dumps({"records": [], "runs": {}, "config": {"paper_tables": []}}))
    assert main(["report", str(study), "--summary"]) == 0
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and f"warning: {study}: the study names no paper tables" in err
