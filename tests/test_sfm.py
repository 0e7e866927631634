"""Real structure from motion end to end: pycolmap's SIFT extraction, exhaustive matching and
incremental mapping on 24 renders of a textured object (256 px, intrinsics unknown to COLMAP),
``3d43d import colmap`` with the render masks, ``3d43d reconstruct --refine --refine-poses`` on 8 of the views
with a real ``smoke``-preset 3D43D run (trained here in a few seconds on the tests' analytic data
set; what is tested is the capture's frame, not the model's accuracy): the mesh comes out in
COLMAP's frame, where the object is."""

from __future__ import annotations

import json
import time

import numpy as np
import pytest
import trimesh
from PIL import Image

from pipelines.cli import main
from render import cameras
from test_import_captures import render_rgba, textured_object

pycolmap = pytest.importorskip("pycolmap", reason="pycolmap is a dependency (pyproject.toml): pip install pycolmap")

VIEWS = 24


def _similarity_fit(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The 4x4 similarity taking points ``source`` (N, 3) nearest to ``target`` (N, 3) (Umeyama)."""
    ms, mt = source.mean(0), target.mean(0)
    U, _, Vt = np.linalg.svd((target - mt).T @ (source - ms))
    R = U @ np.diag([1.0, 1.0, np.linalg.det(U @ Vt)]) @ Vt
    scale = np.sqrt(((target - mt) ** 2).sum() / ((source - ms) ** 2).sum())
    return cameras.similarity_matrix(scale, R, mt - scale * R @ ms)


@pytest.mark.slow
def test_colmap_sfm_import_reconstruct_in_colmaps_frame(tmp_path, capsys):
    from render.viewpoints import from_spherical

    started = time.perf_counter()
    mesh = textured_object()
    views = from_spherical(np.linspace(0, 360, VIEWS, endpoint=False), np.full(VIEWS, 25.0), np.full(VIEWS, 2.3))
    rgba, _, T_true = render_rgba(mesh, views, spp=32, fov=40.0)
    (tmp_path / "images").mkdir()
    (tmp_path / "masks").mkdir()
    for k in range(VIEWS):  # photos over white, masks beside
        alpha = rgba[k, ..., 3:4] / 255.0
        Image.fromarray(np.round(rgba[k, ..., :3] * alpha + 255 * (1 - alpha)).astype(np.uint8)).save(
            tmp_path / "images" / f"{k:03d}.png")
        Image.fromarray(np.where(rgba[k, ..., 3] >= 128, 255, 0).astype(np.uint8)).save(tmp_path / "masks" / f"{k:03d}.png")
    rendered = time.perf_counter()

    database = tmp_path / "database.db"
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.use_gpu = False
    pycolmap.extract_features(database, tmp_path / "images", camera_mode=pycolmap.CameraMode.SINGLE,
                              extraction_options=extraction, device=pycolmap.Device.cpu)
    matching = pycolmap.FeatureMatchingOptions()
    matching.use_gpu = False
    verification = pycolmap.TwoViewGeometryOptions()
    verification.ransac.random_seed = 0  # seeded, one mapping thread: the same renders give the same model
    pycolmap.match_exhaustive(database, matching_options=matching, verification_options=verification,
                              device=pycolmap.Device.cpu)
    mapping = pycolmap.IncrementalPipelineOptions()
    mapping.random_seed, mapping.num_threads = 0, 1
    models = pycolmap.incremental_mapping(database, tmp_path / "images", tmp_path / "sparse", options=mapping)
    sfm = time.perf_counter()
    assert models, "pycolmap registered no model"
    model = max(models.values(), key=lambda m: m.num_reg_images())
    registered = sorted(im.name for im in model.images.values() if im.has_pose)
    assert len(registered) >= 20, f"pycolmap registered {len(registered)} of {VIEWS} renders: {registered}"
    sparse = tmp_path / "sparse" / str(max(models, key=lambda i: models[i].num_reg_images()))

    out = tmp_path / "object"
    assert main(["import", "colmap", str(sparse), "--images", str(tmp_path / "images"), "--masks",
                 str(tmp_path / "masks"), "--out", str(out), "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert f"imported {len(registered)} views" in printed and "visual hull" in printed

    # COLMAP's frame against ours: the similarity taking the true camera centres to COLMAP's
    ids = [int(name[:3]) for name in registered]
    meta = json.loads((out / "cameras.json").read_text())
    capture_T = {v["source"]: np.array(v["T"]) for v in meta["views"]}
    M_inv = np.array(json.loads((out / "normalization.json").read_text())["normalized_to_capture"])
    colmap_centres = cameras.transform_points(M_inv, cameras.camera_center(np.stack([capture_T[n] for n in registered])))
    to_colmap = _similarity_fit(cameras.camera_center(T_true[ids]), colmap_centres)
    truth_in_colmap = cameras.transform_points(to_colmap, np.asarray(mesh.vertices))
    size = float((truth_in_colmap.max(0) - truth_in_colmap.min(0)).max())
    # the true mesh through COLMAP's frame and normalization.json explains the imported views
    M = np.array(json.loads((out / "normalization.json").read_text())["capture_to_normalized"])
    trimesh.Trimesh(cameras.transform_points(M, truth_in_colmap), mesh.faces, process=False).export(tmp_path / "truth.ply")
    assert main(["score", str(tmp_path / "truth.ply"), "--views", str(out), "--inputs", "sil", "--json",
                 str(tmp_path / "score.json")]) == 0
    iou = json.loads((tmp_path / "score.json").read_text())["mask_iou"]
    assert iou >= 0.85, iou  # measured 0.914: SfM's own pose and focal-length errors (f 3% off)

    from synthetic import make_recon_dataset

    data = make_recon_dataset(tmp_path / "data", categories=("ball",), size=32, n_views=4)
    assert main(["train", "--preset", "smoke", "--model", "3d43d", "--data", str(data), "--out", str(tmp_path / "run"),
                 "--no-progress"]) == 0
    chosen = meta["views"][::3]  # 8 views around the object: refinement time grows with the views
    images = [str(out / v["file"]) for v in chosen]
    masks = [str(out / "mask" / (v["file"].split("/")[-1])) for v in chosen]
    result = tmp_path / "mesh.ply"
    assert main(["reconstruct", "--run", str(tmp_path / "run"), *images, "--masks", *masks, "--cameras",
                 str(out / "cameras.json"), "-o", str(result), "--extraction.resolution_0", "8",
                 "--extraction.upsampling_steps", "1", "--refine", "--refine-poses", "--refine.iterations", "3", "--refine.poses.iterations_before", "2",
                 "--refine.resolution", "48", "--refine.vertex_budget", "500"]) == 0
    printed = capsys.readouterr().out
    finished = time.perf_counter()
    assert "refinement:" in printed
    in_colmap = trimesh.load(result).vertices
    normalized = trimesh.load(tmp_path / "mesh.normalized.ply").vertices
    assert np.abs(cameras.transform_points(M_inv, normalized) - in_colmap).max() < 1e-5
    centre = 0.5 * (in_colmap.min(0) + in_colmap.max(0))
    true_centre = 0.5 * (truth_in_colmap.min(0) + truth_in_colmap.max(0))
    # the smoke model's blob is not the object, but it lies in the object's unit cube: a mesh left in the
    # normalized frame (or mapped the wrong way) would be ~1 size away from the object in COLMAP's frame
    assert np.linalg.norm(centre - true_centre) < 0.25 * size, (centre, true_centre, size)
    extent = float((in_colmap.max(0) - in_colmap.min(0)).max())
    assert 0.3 * size < extent < 2.0 * size  # inside the padded unit cube (diagonal 1.9), in COLMAP's units
    print(f"\nSfM test: render {rendered - started:.1f} s, pycolmap SfM {sfm - rendered:.1f} s "
          f"({len(registered)}/{VIEWS} registered, {model.num_points3D()} points, true mesh IoU {iou:.3f}), "
          f"import + score + reconstruct "
          f"{finished - sfm:.1f} s")
