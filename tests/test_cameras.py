"""Camera conventions: known answers, round trips, and the Mitsuba sensor itself."""

from __future__ import annotations

import numpy as np
import pytest

from render import cameras


def _random_pose(rng: np.random.Generator) -> np.ndarray:
    eye = rng.normal(size=3) * 2.0
    return cameras.look_at(eye, rng.normal(size=3) * 0.1)


def test_intrinsics_known_answer_and_roundtrip():
    K = cameras.intrinsics_from_fov(90.0, 64, 48)
    np.testing.assert_allclose(K, [[32, 0, 32], [0, 32, 24], [0, 0, 1]], atol=1e-12)
    assert cameras.fov_from_intrinsics(K, 64, 48, "x") == pytest.approx(90.0)
    Ky = cameras.intrinsics_from_fov(60.0, 64, 48, fov_axis="y", principal_point=(30.0, 20.0))
    assert Ky[1, 1] == pytest.approx(24.0 / np.tan(np.radians(30.0)))
    assert cameras.fov_from_intrinsics(Ky, 64, 48, "y") == pytest.approx(60.0)
    assert tuple(Ky[:2, 2]) == (30.0, 20.0)


def test_look_at_opencv_axes():
    T = cameras.look_at([0.0, 0.0, 2.0])
    np.testing.assert_allclose(T[:, :3], np.diag([1.0, -1.0, -1.0]), atol=1e-12)
    np.testing.assert_allclose(cameras.camera_center(T), [0, 0, 2], atol=1e-12)
    K = cameras.intrinsics_from_fov(60.0, 64, 64)
    uv, z = cameras.project(np.array([[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]], float), K, T)
    np.testing.assert_allclose(uv[0], [32, 32])
    assert uv[1, 0] > 32 and uv[2, 1] < 32  # world +x is right, world +y (up) is up in the image
    np.testing.assert_allclose(z, 2.0)


def test_look_at_straight_down_is_defined():
    T = cameras.look_at([0.0, 3.0, 0.0])
    np.testing.assert_allclose(T[:, :3] @ T[:, :3].T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(cameras.camera_center(T), [0, 3, 0], atol=1e-12)


def test_spherical_position_roundtrip_and_convention():
    np.testing.assert_allclose(cameras.spherical_to_position(0.0, 0.0, 2.0), [0, 0, 2], atol=1e-12)
    np.testing.assert_allclose(cameras.spherical_to_position(90.0, 0.0, 1.0), [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(cameras.spherical_to_position(0.0, 90.0, 1.0), [0, 1, 0], atol=1e-12)
    rng = np.random.default_rng(0)
    az, el, d = rng.uniform(0, 360, 50), rng.uniform(-89, 89, 50), rng.uniform(0.5, 3, 50)
    az2, el2, d2 = cameras.position_to_spherical(cameras.spherical_to_position(az, el, d))
    np.testing.assert_allclose(np.c_[az2, el2, d2], np.c_[az, el, d], atol=1e-9)


def test_unproject_matches_naive_loop_and_inverts_project():
    rng = np.random.default_rng(1)
    K = np.array([[40.0, 0, 13.0], [0, 40.0, 9.5], [0, 0, 1]])
    T = _random_pose(rng)
    depth = rng.uniform(1.0, 3.0, (7, 11))
    fast = cameras.unproject_depth(depth, K, T)
    R, t = T[:, :3], T[:, 3]
    for j in range(7):
        for i in range(11):
            ray = np.linalg.solve(K, [i + 0.5, j + 0.5, 1.0])
            np.testing.assert_allclose(fast[j, i], R.T @ (ray * depth[j, i] - t), atol=1e-12)
    uv, z = cameras.project(fast.reshape(-1, 3), K, T)
    np.testing.assert_allclose(uv, cameras.pixel_centers(11, 7).reshape(-1, 2), atol=1e-9)
    np.testing.assert_allclose(z, depth.ravel(), atol=1e-12)


@pytest.mark.parametrize("size,pp", [((64, 64), None), ((80, 48), (31.0, 29.5)), ((33, 57), (20.25, 21.0))])
def test_opencv_mitsuba_roundtrip(size, pp):
    w, h = size
    K = cameras.intrinsics_from_fov(50.0, w, h, principal_point=pp)
    T = _random_pose(np.random.default_rng(w))
    cam = cameras.opencv_to_mitsuba(K, T, w, h)
    K2, T2 = cameras.mitsuba_to_opencv(cam, w, h)
    np.testing.assert_allclose(K2, K, atol=1e-9)
    np.testing.assert_allclose(T2, T, atol=1e-9)
    np.testing.assert_allclose(cam.to_world[:3, 3], cameras.camera_center(T), atol=1e-12)


def test_mitsuba_sensor_rays_match_opencv():
    """Rays Mitsuba's own sensor shoots through pixel centres equal the OpenCV rays of K, T."""
    from render.variant import mitsuba_module

    mi = mitsuba_module()
    if mi.variant().startswith("scalar"):
        pytest.skip("vectorized ray query needs an llvm variant")
    w, h = 40, 24
    K = cameras.intrinsics_from_fov(55.0, w, h, principal_point=(17.0, 14.5))
    T = _random_pose(np.random.default_rng(5))
    cam = cameras.opencv_to_mitsuba(K, T, w, h)
    sensor = mi.load_dict({
        "type": "perspective", "fov": cam.fov_deg, "fov_axis": "x",
        "principal_point_offset_x": cam.principal_point_offset_x,
        "principal_point_offset_y": cam.principal_point_offset_y,
        "to_world": mi.ScalarTransform4f(cam.to_world.tolist()),
        "film": {"type": "hdrfilm", "width": w, "height": h},
    })
    uv = np.array([[0.5, 0.5], [39.5, 0.5], [20.0, 12.0], [3.5, 22.5], [17.0, 14.5]])
    pos = mi.Point2f(uv[:, 0] / w, uv[:, 1] / h)
    zeros = mi.Float(np.zeros(len(uv)))
    rays, _ = sensor.sample_ray(zeros, zeros, pos, mi.Point2f(zeros, zeros))
    d_mi, o_mi = np.array(rays.d).T, np.array(rays.o).T  # (3, N) -> (N, 3)
    d_cv = np.c_[uv, np.ones(len(uv))] @ np.linalg.inv(K).T @ T[:, :3]  # R^T K^-1 [u, v, 1]
    d_cv /= np.linalg.norm(d_cv, axis=1, keepdims=True)
    np.testing.assert_allclose(d_mi, d_cv, atol=1e-5)
    # Mitsuba starts rays on the near-clip plane, just in front of the camera centre
    centre = cameras.camera_center(T)
    assert np.linalg.norm(o_mi - centre, axis=1).max() < 0.1


def test_opengl_pose():
    T = cameras.look_at([1.0, 2.0, 3.0])
    pose = cameras.opengl_camera_to_world(T)
    np.testing.assert_allclose(pose[:3, 3], [1, 2, 3], atol=1e-12)
    forward = -np.array([1.0, 2.0, 3.0]) / np.linalg.norm([1.0, 2.0, 3.0])
    np.testing.assert_allclose(-pose[:3, 2], forward, atol=1e-12)  # OpenGL looks along -z
    assert pose[1, 1] > 0  # camera y (up) has a positive world-up component
    np.testing.assert_allclose(cameras.opencv_from_opengl(pose), T, atol=1e-12)


def test_occnet_world_mat_roundtrip():
    rng = np.random.default_rng(2)
    T = _random_pose(rng)
    loc, scale = rng.normal(size=3), 3.7
    wm = cameras.world_mat_from_normalized(T, loc, scale)
    x_orig = rng.normal(size=(10, 3)) * 3 + loc
    x_norm = (x_orig - loc) / scale
    np.testing.assert_allclose(x_orig @ wm[:, :3].T + wm[:, 3], x_norm @ T[:, :3].T + T[:, 3], atol=1e-12)
    R, t = wm[:, :3], wm[:, 3]  # OccNet's fix_Rt_camera
    np.testing.assert_allclose(np.c_[R * scale, t + R @ loc], T, atol=1e-12)
    np.testing.assert_allclose(cameras.normalized_from_world_mat(wm, loc, scale), T, atol=1e-12)


def test_shape_and_value_errors():
    with pytest.raises(ValueError, match=r"T must have shape \(\.\.\., 3, 4\)"):
        cameras.camera_center(np.eye(4))
    with pytest.raises(ValueError, match="points must have shape"):
        cameras.project(np.zeros((5, 2)), np.eye(3), np.eye(3, 4))
    with pytest.raises(ValueError, match="fov_deg"):
        cameras.intrinsics_from_fov(180.0, 10, 10)
    with pytest.raises(ValueError, match="fx == fy"):
        cameras.opencv_to_mitsuba(np.diag([10.0, 12.0, 1.0]), np.eye(3, 4), 10, 10)
    with pytest.raises(ValueError, match="coincide"):
        cameras.look_at([0.0, 0.0, 0.0])


def test_look_at_batch_is_a_rotation_facing_the_target():
    eyes = np.random.default_rng(9).normal(size=(20, 3))
    eyes[0] = [0.0, 2.0, 0.0]  # straight down: the degenerate case
    batch = cameras.look_at_batch(eyes, target=(0.1, 0.2, 0.3))
    for eye, T in zip(eyes, batch):
        forward = np.array([0.1, 0.2, 0.3]) - eye
        np.testing.assert_allclose(T[2, :3], forward / np.linalg.norm(forward), atol=1e-12)
        np.testing.assert_allclose(cameras.camera_center(T), eye, atol=1e-12)
        np.testing.assert_allclose(T[:, :3] @ T[:, :3].T, np.eye(3), atol=1e-12)
        assert T[1, 1] <= 1e-12  # camera y (down) never points up
        assert np.linalg.det(T[:, :3]) == pytest.approx(1.0)


def test_rotation_problem_names_what_is_wrong_with_R():
    T = cameras.look_at(np.array([0.0, 0.5, 2.0]))
    assert cameras.rotation_problem(T) is None
    assert "non-finite" in cameras.rotation_problem(np.full((3, 4), np.nan))
    assert "not orthonormal" in cameras.rotation_problem(np.concatenate([2 * T[:, :3], T[:, 3:]], axis=1))
    assert "reflection" in cameras.rotation_problem(np.diag([-1.0, 1.0, 1.0, 1.0])[:3] @ np.vstack([T, [0, 0, 0, 1]]))
    assert "reflection" in cameras.pose_problem(cameras.intrinsics_from_fov(50.0, 32, 32), np.diag([-1.0, 1.0, 1.0]) @ T,
                                                (32, 32))


def test_shape_errors_name_the_array_and_both_shapes():
    with pytest.raises(ValueError, match=r"T must have shape \(\.\.\., 3, 4\), got \(3, 3\)"):
        cameras.camera_center(np.eye(3))
    with pytest.raises(ValueError, match=r"points must have shape \(N, 3\), got \(4, 2\)"):
        cameras.project(np.zeros((4, 2)), np.eye(3), np.eye(3, 4))
