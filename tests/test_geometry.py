"""Camera geometry of pixel-aligned features: frames, projection, pixel centres, sampling."""

import numpy as np
import pytest
import torch

from helpers_recon import intrinsics, look_at
from recon.geometry import (
    camera_centres, pixels_to_grid, project_to_pixels, resize_intrinsics, sample_features, world_to_camera,
)


def _cameras(n: int = 3, size: int = 32) -> tuple[torch.Tensor, torch.Tensor]:
    T = torch.tensor(np.stack([look_at(40.0 * i + 10, 15.0 * i - 10, 1.5 + 0.2 * i) for i in range(n)]), dtype=torch.float64)
    K = torch.tensor(intrinsics(size), dtype=torch.float64).expand(n, 3, 3)
    return K[None], T[None]


def test_world_to_camera_matches_loop():
    K, T = _cameras()
    points = torch.rand(1, 7, 3, dtype=torch.float64) - 0.5
    fast = world_to_camera(points, T)
    for v in range(T.shape[1]):
        for n in range(points.shape[1]):
            naive = T[0, v, :, :3] @ points[0, n] + T[0, v, :, 3]
            torch.testing.assert_close(fast[0, v, n], naive)


def test_camera_centre_maps_to_camera_origin():
    _, T = _cameras()
    centres = camera_centres(T)
    assert centres.shape == (1, 3, 3)
    in_own_frame = world_to_camera(centres, T)  # (1, V, V, 3): centre j seen from camera i
    torch.testing.assert_close(in_own_frame[0].diagonal(dim1=0, dim2=1).T, torch.zeros(3, 3, dtype=torch.float64),
                               atol=1e-12, rtol=0)
    np.testing.assert_allclose(centres.norm(dim=-1).numpy()[0], [1.5, 1.7, 1.9], rtol=1e-9)


def test_projection_known_answer():
    K = torch.tensor([[[[10.0, 0, 16], [0, 20.0, 8], [0, 0, 1]]]])
    pts = torch.tensor([[[[0.0, 0, 2], [1.0, -1.0, 2], [0.0, 0, -1.0]]]])
    uv, in_front = project_to_pixels(pts, K)
    torch.testing.assert_close(uv[0, 0, :2], torch.tensor([[16.0, 8.0], [21.0, -2.0]]))
    assert in_front[0, 0].tolist() == [True, True, False]
    assert torch.isfinite(uv).all()


def test_pixel_centre_to_grid_convention():
    uv = torch.tensor([[0.5, 0.5], [4.0, 2.0], [0.0, 0.0]])
    grid = pixels_to_grid(uv, height=4, width=8)
    torch.testing.assert_close(grid, torch.tensor([[-0.875, -0.75], [0.0, 0.0], [-1.0, -1.0]]))


def test_planted_feature_is_sampled_at_projection():
    """A feature planted at the pixel a known 3D point projects to is the one sampled."""
    size = 32
    K, T = _cameras(2, size)
    point = torch.tensor([[[0.1, -0.05, 0.12]]], dtype=torch.float64)
    uv, in_front = project_to_pixels(world_to_camera(point, T), K)
    maps = torch.zeros(1, 2, 4, size, size, dtype=torch.float64)
    for v in range(2):
        col, row = (uv[0, v, 0] - 0.5).round().long().tolist()
        maps[0, v, v + 1, row, col] = 1.0
        # move the projection to that pixel's centre: the planted value comes back exactly
        uv[0, v, 0] = torch.tensor([col + 0.5, row + 0.5], dtype=torch.float64)
    features, valid = sample_features(maps, uv, in_front)
    assert valid.all()
    torch.testing.assert_close(features[0, :, 0], torch.tensor([[0.0, 1, 0, 0], [0.0, 0, 1, 0]], dtype=torch.float64))
    # half a pixel to the right, bilinear weights are 1/2
    uv[..., 0] += 0.5
    features, _ = sample_features(maps, uv, in_front)
    torch.testing.assert_close(features[0, 0, 0, 1], torch.tensor(0.5, dtype=torch.float64))


def test_bilinear_sampling_matches_naive():
    torch.manual_seed(0)
    H, W = 5, 7
    maps = torch.rand(1, 1, 3, H, W, dtype=torch.float64)
    uv = torch.rand(1, 1, 20, 2, dtype=torch.float64) * torch.tensor([W - 1.0, H - 1.0]) + 0.5  # within the centres
    fast, _ = sample_features(maps, uv, torch.ones(1, 1, 20, dtype=torch.bool))
    for n in range(20):
        x, y = (uv[0, 0, n] - 0.5).tolist()  # continuous pixel index
        x0, y0 = int(np.floor(x)), int(np.floor(y))
        x1, y1 = min(x0 + 1, W - 1), min(y0 + 1, H - 1)
        ax, ay = x - x0, y - y0
        m = maps[0, 0]
        naive = (m[:, y0, x0] * (1 - ax) * (1 - ay) + m[:, y0, x1] * ax * (1 - ay)
                 + m[:, y1, x0] * (1 - ax) * ay + m[:, y1, x1] * ax * ay)
        torch.testing.assert_close(fast[0, 0, n], naive)


def test_outside_and_behind_get_zero_feature():
    maps = torch.ones(1, 1, 2, 8, 8)
    uv = torch.tensor([[[[4.0, 4.0], [-0.5, 4.0], [4.0, 8.5], [4.0, 4.0]]]])
    in_front = torch.tensor([[[True, True, True, False]]])
    features, valid = sample_features(maps, uv, in_front)
    assert valid[0, 0].tolist() == [True, False, False, False]
    assert features[0, 0, 0].tolist() == [1.0, 1.0]
    assert (features[0, 0, 1:] == 0).all()


def test_sampling_is_differentiable():
    maps = torch.rand(1, 2, 3, 8, 8, requires_grad=True)
    uv = torch.rand(1, 2, 5, 2) * 8
    features, _ = sample_features(maps, uv, torch.ones(1, 2, 5, dtype=torch.bool))
    features.sum().backward()
    assert maps.grad is not None and maps.grad.abs().sum() > 0


def test_resize_intrinsics_scales_pixel_coordinates():
    K, T = _cameras(1, 32)
    point = torch.tensor([[[0.2, 0.1, -0.1]]], dtype=torch.float64)
    uv32, _ = project_to_pixels(world_to_camera(point, T), K)
    K64 = resize_intrinsics(K, (32, 32), (64, 48))
    uv64, _ = project_to_pixels(world_to_camera(point, T), K64)
    torch.testing.assert_close(uv64[..., 0], uv32[..., 0] * 2)
    torch.testing.assert_close(uv64[..., 1], uv32[..., 1] * 1.5)


def test_shape_errors():
    with pytest.raises(ValueError, match="T"):
        world_to_camera(torch.zeros(1, 4, 3), torch.zeros(1, 2, 3, 3))
    with pytest.raises(ValueError, match="K"):
        project_to_pixels(torch.zeros(1, 1, 4, 3), torch.zeros(1, 1, 3, 4))
    with pytest.raises(ValueError, match="feature_maps"):
        sample_features(torch.zeros(2, 3, 8, 8), torch.zeros(1, 1, 4, 2), torch.ones(1, 1, 4, dtype=torch.bool))


def test_torch_twins_agree_with_the_numpy_conventions():
    """recon.geometry's torch formulas are the twins of render.cameras' numpy ones."""
    import numpy as np

    from recon.geometry import camera_centres, resize_intrinsics
    from render import cameras

    rng = np.random.default_rng(0)
    eyes = rng.normal(size=(5, 3)) * 2.0
    T = cameras.look_at_batch(eyes)
    np.testing.assert_allclose(cameras.camera_center(T), eyes, atol=1e-12)
    np.testing.assert_allclose(camera_centres(torch.from_numpy(T)).numpy(), cameras.camera_center(T), atol=1e-12)
    np.testing.assert_allclose(cameras.camera_center(T[2]), eyes[2], atol=1e-12)  # unbatched too
    K = cameras.intrinsics_from_fov(40.0, 96, 64)
    ours = cameras.resize_intrinsics(K, (96, 64), (48, 48))
    np.testing.assert_allclose(resize_intrinsics(torch.from_numpy(K), (96, 64), (48, 48)).numpy(), ours)
    np.testing.assert_allclose(cameras.resize_intrinsics(np.stack([K, K]), (96, 64), (48, 48)), [ours, ours])
    # a pixel centre keeps its relative position when the image is resized
    u = np.array([10.5, 20.5, 1.0])
    moved = ours @ np.linalg.inv(K) @ u
    np.testing.assert_allclose(moved[:2], [10.5 * 48 / 96, 20.5 * 48 / 64])
    with pytest.raises(ValueError, match=r"\(\.\.\., 3, 3\)"):
        cameras.resize_intrinsics(np.eye(4), (1, 1), (1, 1))
