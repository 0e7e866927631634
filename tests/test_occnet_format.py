"""OccNet's preprocessed ShapeNet layout (img_choy2016/*.jpg 137×137 + cameras.npz) read as it is."""

import numpy as np
import pytest
import torch

from helpers_recon import LOC, SCALE, intrinsics, look_at, make_recon_dataset
from recon.config import resolve_config
from recon.data import OccupancyDataset, list_objects, load_views
from render.cameras import normalized_from_world_mat
from recon.geometry import project_to_pixels, world_to_camera
from core.errors import InputError


@pytest.fixture(scope="module")
def occnet_root(tmp_path_factory):
    return make_recon_dataset(tmp_path_factory.mktemp("occnet") / "ShapeNet", categories=("ball",), size=137,
                              n_views=4, n_points=2048, occnet_layout=True)


def test_fix_rt_camera_known_answer():
    T = look_at(30.0, 20.0, 1.5)
    R_o = T[:, :3] / SCALE
    world_mat = np.concatenate([R_o, (T[:, 3] - R_o @ LOC)[:, None]], 1)
    np.testing.assert_allclose(normalized_from_world_mat(world_mat, LOC, SCALE), T, atol=1e-12)
    # both map the same physical point to the same camera point
    x_n = np.array([0.1, -0.2, 0.3])
    np.testing.assert_allclose(world_mat[:, :3] @ (x_n * SCALE + LOC) + world_mat[:, 3], T[:, :3] @ x_n + T[:, 3])


def test_occnet_views_load_with_pixel_k_rescaled(occnet_root):
    obj = occnet_root / "ball" / "ball-00000"
    assert sorted(p.name for p in (obj / "img_choy2016").iterdir())[:2] == ["000.jpg", "001.jpg"]
    v = load_views(obj, [0, 2], image_size=64, image_folder="img_choy2016")
    assert v["images"].shape == (2, 3, 64, 64) and v["images"].dtype == torch.float32
    expected_K = intrinsics(137) * np.array([[64 / 137], [64 / 137], [1.0]])
    np.testing.assert_allclose(v["K"][0].numpy(), expected_K, rtol=1e-6)
    np.testing.assert_allclose(v["T"][1].numpy(), look_at(195.0, 35.0, 1.6), atol=1e-5)


def test_occnet_projection_lands_on_the_object(occnet_root):
    """The ball's centre projects onto a shaded (non-white) pixel, a background corner stays white."""
    v = load_views(occnet_root / "ball" / "ball-00000", [0, 1, 2, 3], image_size=137, image_folder="auto")
    centre = torch.tensor([[[0.05, 0.0, -0.05]]])
    uv, in_front = project_to_pixels(world_to_camera(centre, v["T"][None]), v["K"][None])
    assert in_front.all()
    for k in range(4):
        col, row = uv[0, k, 0].floor().long().tolist()
        assert v["images"][k, :, row, col].mean() < 0.8
        assert v["images"][k, :, 0, 0].mean() > 0.95


def test_occnet_dataset_samples_use_im2mesh_field_names(occnet_root):
    cfg = resolve_config("smoke", "3d43d", overrides={"data.root": str(occnet_root), "data.image_size": 64}).data
    ds = OccupancyDataset(list_objects(occnet_root, ("ball",), "train"), cfg)
    s = ds.sample(0, np.random.default_rng(0))
    assert s["inputs"].shape == (2, 3, 64, 64)
    assert s["inputs.camera_mat"].shape == (2, 3, 3) and s["inputs.world_mat"].shape == (2, 3, 4)
    assert s["points"].shape == (256, 3) and set(s["points.occ"].unique().tolist()) <= {0.0, 1.0}
    val = ds.validation_item(0)
    assert val["points_iou"].shape == (512, 3) and val["points_iou.occ"].shape == (512,)


def test_camera_that_is_not_opencv_is_rejected(occnet_root, tmp_path):
    import shutil

    obj = tmp_path / "obj"
    shutil.copytree(occnet_root / "ball" / "ball-00000", obj)
    cams = dict(np.load(obj / "img_choy2016" / "cameras.npz"))
    for k in range(4):
        cams[f"world_mat_{k}"] = -cams[f"world_mat_{k}"]  # camera looking away (an OpenGL-like z)
    np.savez(obj / "img_choy2016" / "cameras.npz", **cams)
    with pytest.raises(InputError, match="behind a camera"):
        load_views(obj, [0], 64, image_folder="img_choy2016")
