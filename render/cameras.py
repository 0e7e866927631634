"""Camera conventions in numpy (see docs/conventions.md, "Cameras").

* OpenCV camera frame: x right, y down, z forward.  ``T = [R | t]`` (3, 4) maps world to camera,
  ``x_cam = R @ x_world + t``; the camera centre is ``C = -R^T t``.
* ``K`` (3, 3) in pixels; the centre of pixel (column i, row j) is ``(i + 0.5, j + 0.5)``.
* Mitsuba's perspective sensor: local +X left, +Y up, +Z forward; ``fov`` along x;
  ``principal_point_offset_x/y`` shift the film sample position in units of the image width/height,
  so ``cx = W/2 - offset_x * W`` and ``cy = H/2 - offset_y * H``.
* OpenGL/Blender (nerfstudio ``transforms.json``): x right, y up, z backwards, camera-to-world.

All functions take and return float64 numpy arrays and check their shapes (:func:`core.checks.check_shape`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from core.checks import check_shape

#: OpenCV camera axes expressed in Mitsuba's camera axes (and back): flip x and y.
OPENCV_TO_MITSUBA = np.diag([-1.0, -1.0, 1.0, 1.0])
#: OpenCV camera axes to OpenGL camera axes: flip y and z.
OPENCV_TO_OPENGL = np.diag([1.0, -1.0, -1.0, 1.0])



def intrinsics_from_fov(
    fov_deg: float, width: int, height: int, fov_axis: str = "x",
    principal_point: tuple[float, float] | None = None,
) -> np.ndarray:
    """Pixel K (3, 3) of a square-pixel camera with field of view ``fov_deg`` along ``fov_axis``.

    The principal point defaults to the image centre ``(W/2, H/2)``.
    """
    if not 0.0 < fov_deg < 180.0:
        raise ValueError(f"fov_deg must be in (0, 180), got {fov_deg}")
    if fov_axis not in ("x", "y"):
        raise ValueError(f"fov_axis must be 'x' or 'y', got {fov_axis!r}")
    extent = width if fov_axis == "x" else height
    focal = 0.5 * extent / np.tan(np.radians(fov_deg) / 2.0)
    cx, cy = principal_point if principal_point is not None else (width / 2.0, height / 2.0)
    return np.array([[focal, 0.0, cx], [0.0, focal, cy], [0.0, 0.0, 1.0]])


def fov_from_intrinsics(K: np.ndarray, width: int, height: int, fov_axis: str = "x") -> float:
    """Field of view in degrees along ``fov_axis`` of pixel intrinsics ``K`` (3, 3)."""
    K = check_shape("K", np.asarray(K, float), "3 3")
    if fov_axis == "x":
        return float(np.degrees(2.0 * np.arctan(0.5 * width / K[0, 0])))
    if fov_axis == "y":
        return float(np.degrees(2.0 * np.arctan(0.5 * height / K[1, 1])))
    raise ValueError(f"fov_axis must be 'x' or 'y', got {fov_axis!r}")


def look_at(eye: np.ndarray, target: np.ndarray = (0.0, 0.0, 0.0), up: np.ndarray = (0.0, 1.0, 0.0)) -> np.ndarray:
    """OpenCV world-to-camera ``T`` (3, 4) of a camera at ``eye`` (3,) looking at ``target`` (3,).

    Image "up" (-y of the camera) points along ``up`` projected on the image plane; when the view
    direction is parallel to ``up``, world +z is used to fix the image x axis instead.
    """
    return look_at_batch(check_shape("eye", np.asarray(eye, float), "3")[None], target, up)[0]


def look_at_batch(eyes: np.ndarray, target: np.ndarray = (0.0, 0.0, 0.0), up: np.ndarray = (0.0, 1.0, 0.0)) -> np.ndarray:
    """:func:`look_at` for many cameras: ``eyes`` (N, 3) -> ``T`` (N, 3, 4)."""
    eyes = check_shape("eyes", np.asarray(eyes, float), "N 3")
    target = check_shape("target", np.asarray(target, float), "3")
    up = check_shape("up", np.asarray(up, float), "3")
    forward = target - eyes
    norm = np.linalg.norm(forward, axis=1, keepdims=True)
    if np.any(norm < 1e-12):
        raise ValueError("look_at: eye and target coincide")
    z = forward / norm
    x = np.cross(z, up)  # camera x (right) = forward x up
    degenerate = np.linalg.norm(x, axis=1) < 1e-9 * max(1.0, float(np.linalg.norm(up)))
    x[degenerate] = np.cross(z[degenerate], np.array([0.0, 0.0, 1.0]))
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    y = np.cross(z, x)  # camera y (down)
    R = np.stack([x, y, z], axis=1)
    t = -np.einsum("nij,nj->ni", R, eyes)
    return np.concatenate([R, t[:, :, None]], axis=2)


def spherical_to_position(azimuth_deg: np.ndarray, elevation_deg: np.ndarray, distance: np.ndarray) -> np.ndarray:
    """Camera positions (N, 3): azimuth around +y (0 on +z, towards +x), elevation above xz."""
    az, el = np.radians(np.asarray(azimuth_deg, float)), np.radians(np.asarray(elevation_deg, float))
    d = np.asarray(distance, float)
    return np.stack([d * np.cos(el) * np.sin(az), d * np.sin(el), d * np.cos(el) * np.cos(az)], axis=-1)


def position_to_spherical(position: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`spherical_to_position`: (azimuth_deg in [0, 360), elevation_deg, distance)."""
    p = check_shape("position", np.asarray(position, float), "N 3")
    d = np.linalg.norm(p, axis=1)
    el = np.degrees(np.arcsin(np.clip(p[:, 1] / np.maximum(d, 1e-300), -1.0, 1.0)))
    az = np.degrees(np.arctan2(p[:, 0], p[:, 2])) % 360.0
    return az, el, d


def camera_center(T: np.ndarray) -> np.ndarray:
    """Camera centre in the world, ``C = -R^T t``, of ``T`` (..., 3, 4) -> (..., 3).

    The torch twin is :func:`recon.geometry.camera_centres` (tested against this one)."""
    T = check_shape("T", np.asarray(T, float), "* 3 4")
    return -np.einsum("...ji,...j->...i", T[..., :3], T[..., 3])


def resize_intrinsics(K: np.ndarray, old_size: tuple[int, int], new_size: tuple[int, int]) -> np.ndarray:
    """Intrinsics (..., 3, 3) of an image resized from ``old_size`` to ``new_size`` (both (W, H)).

    Pixel edges at 0 and W (docs/conventions.md), so resizing scales u and v: ``K' = diag(sx, sy, 1) K``.
    The torch twin is :func:`recon.geometry.resize_intrinsics`."""
    K = check_shape("K", np.asarray(K, float), "* 3 3")
    S = np.diag([new_size[0] / old_size[0], new_size[1] / old_size[1], 1.0])
    return S @ K


def rotation_problem(T: np.ndarray) -> str | None:
    """What is wrong with the rotation of extrinsics ``T`` (3, 4), or None (finite, orthonormal, det +1)."""
    if not np.isfinite(T).all():
        return "non-finite T"
    R = T[:, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-4):
        return "the rotation of T is not orthonormal (R R^T != I)"
    if np.linalg.det(R) < 0:
        return "the rotation of T is a reflection (det R = -1): not a right-handed OpenCV camera"
    return None


def intrinsics_problem(K: np.ndarray) -> str | None:
    """What is wrong with pixel intrinsics ``K`` (3, 3), or None (finite, fx and fy > 0, last row [0, 0, 1])."""
    if not np.isfinite(K).all():
        return "non-finite K"
    if not (K[0, 0] > 0 and K[1, 1] > 0):
        return f"the focal lengths must be > 0 pixels, got fx = {K[0, 0]:g}, fy = {K[1, 1]:g}"
    if not np.allclose(K[2], [0.0, 0.0, 1.0]) or abs(K[1, 0]) > 1e-9 * K[1, 1]:
        return f"K must be [[fx, s, cx], [0, fy, cy], [0, 0, 1]], got {np.asarray(K).tolist()}"
    return None


def pose_problem(K: np.ndarray, T: np.ndarray, size: tuple[int, int], radius: float = 0.5 * 3 ** 0.5) -> str | None:
    """What is wrong with a camera ``K`` (3, 3), ``T`` (3, 4) of an image ``size`` (W, H) looking at an
    object inside the sphere of ``radius`` at the origin, or None when it can see it.

    Checked: finite values; the intrinsics (:func:`intrinsics_problem`: positive focal lengths);
    R orthonormal and right-handed (det +1); the camera centre outside the object's bounding
    sphere; the origin in front of the camera; some point of the bounding sphere (its centre, or
    one of 512 points on it and on the sphere of half its radius) projecting into the image.
    """
    K, T = np.asarray(K, np.float64), np.asarray(T, np.float64)
    if K.shape != (3, 3) or T.shape != (3, 4):
        return f"K must be 3x3 and T 3x4, got {K.shape} and {T.shape}"
    if not (np.isfinite(K).all() and np.isfinite(T).all()):
        return "non-finite K or T"
    problem = intrinsics_problem(K) or rotation_problem(T)
    if problem:
        return problem
    R = T[:, :3]
    distance = float(np.linalg.norm(camera_center(T)))
    if distance <= radius:
        return f"the camera is inside the object's bounding sphere (distance {distance:.3g} <= radius {radius:.3g})"
    if T[2, 3] <= 0:
        return "the camera has the object (the origin) behind it; is T world->camera, OpenCV?"
    probe = _sphere_probe(radius)
    cam = probe @ R.T + T[:, 3]
    front = cam[:, 2] > 1e-9
    uv = cam[front] @ K.T
    uv = uv[:, :2] / uv[:, 2:3]
    inside = (uv[:, 0] >= 0) & (uv[:, 0] <= size[0]) & (uv[:, 1] >= 0) & (uv[:, 1] <= size[1])
    if not inside.any():
        return (f"the camera does not see the object region (no point of its bounding sphere of radius {radius:.3g} "
                f"projects into the {size[0]}x{size[1]} image)")
    return None


def fit_distance(K: np.ndarray, size: tuple[int, int], radius: float) -> float:
    """Smallest distance from which a sphere of ``radius`` centred on the optical axis lies inside an
    image ``size`` (W, H) of intrinsics ``K`` (3, 3): ``radius / sin(a)``, with ``a`` the smallest
    angle from the principal point to an image edge."""
    K = check_shape("K", np.asarray(K, float), "3 3")
    (fx, _, cx), (_, fy, cy) = K[0], K[1]
    half_angle = min(np.arctan(min(cx, size[0] - cx) / fx), np.arctan(min(cy, size[1] - cy) / fy))
    if not half_angle > 0:
        raise ValueError(f"the principal point ({cx:g}, {cy:g}) is not inside the {size[0]}x{size[1]} image")
    return float(radius / np.sin(half_angle))


def _sphere_probe(radius: float, n: int = 256) -> np.ndarray:
    """The centre and ``n`` Fibonacci points on each of the spheres of radius ``radius`` and ``radius / 2``."""
    k = np.arange(n) + 0.5
    z = 1 - 2 * k / n
    phi = np.pi * (1 + 5 ** 0.5) * k
    unit = np.stack([np.sqrt(1 - z * z) * np.cos(phi), np.sqrt(1 - z * z) * np.sin(phi), z], axis=1)
    return np.concatenate([np.zeros((1, 3)), radius * unit, 0.5 * radius * unit])


def to_homogeneous(T: np.ndarray) -> np.ndarray:
    """(3, 4) -> (4, 4) with a last row ``[0, 0, 0, 1]``."""
    T = check_shape("T", np.asarray(T, float), "3 4")
    return np.concatenate([T, [[0.0, 0.0, 0.0, 1.0]]], axis=0)


def project(points: np.ndarray, K: np.ndarray, T: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project world ``points`` (N, 3): pixel coordinates (N, 2) ``(u, v)`` and z-depth (N,)."""
    points = check_shape("points", np.asarray(points, float), "N 3")
    K, T = check_shape("K", np.asarray(K, float), "3 3"), check_shape("T", np.asarray(T, float), "3 4")
    cam = points @ T[:, :3].T + T[:, 3]
    pix = cam @ K.T
    return pix[:, :2] / pix[:, 2:3], cam[:, 2]


def pixel_centers(width: int, height: int) -> np.ndarray:
    """Pixel-centre coordinates (H, W, 2) as ``(u, v) = (i + 0.5, j + 0.5)``."""
    u, v = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    return np.stack([u, v], axis=-1)


def pixel_rays(K: np.ndarray, width: int, height: int) -> np.ndarray:
    """Camera-frame ray directions (H, W, 3) through pixel centres, scaled to z = 1."""
    K = check_shape("K", np.asarray(K, float), "3 3")
    uv = pixel_centers(width, height)
    homo = np.concatenate([uv, np.ones_like(uv[..., :1])], axis=-1)
    return homo @ np.linalg.inv(K).T


def unproject_depth(depth: np.ndarray, K: np.ndarray, T: np.ndarray) -> np.ndarray:
    """World points (H, W, 3) of z-``depth`` (H, W) at pixel centres (background depth 0 -> camera centre)."""
    depth = check_shape("depth", np.asarray(depth, float), "H W")
    T = check_shape("T", np.asarray(T, float), "3 4")
    cam = pixel_rays(K, depth.shape[1], depth.shape[0]) * depth[..., None]
    return (cam - T[:, 3]) @ T[:, :3]  # R^T (x_cam - t)


# ---------------------------------------------------------------------------------------------
# Mitsuba <-> OpenCV.
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MitsubaCamera:
    """The parameters of a Mitsuba ``perspective`` sensor."""

    to_world: np.ndarray
    """(4, 4) camera-to-world matrix in Mitsuba's camera axes (+X left, +Y up, +Z forward)."""
    fov_deg: float
    """Field of view along x, degrees (``fov_axis = "x"``)."""
    principal_point_offset_x: float
    """Principal point shift in units of the image width (``cx = W/2 - offset_x W``)."""
    principal_point_offset_y: float
    """Principal point shift in units of the image height (``cy = H/2 - offset_y H``)."""


def opencv_to_mitsuba(K: np.ndarray, T: np.ndarray, width: int, height: int) -> MitsubaCamera:
    """Mitsuba sensor parameters of the OpenCV camera ``K`` (3, 3), ``T`` (3, 4).

    Mitsuba's perspective sensor has square pixels and no skew: ``fx != fy`` or a skew raise.
    """
    K, T = check_shape("K", np.asarray(K, float), "3 3"), check_shape("T", np.asarray(T, float), "3 4")
    if abs(K[0, 0] - K[1, 1]) > 1e-6 * K[0, 0] or abs(K[0, 1]) > 1e-9 * K[0, 0]:
        raise ValueError(f"Mitsuba's perspective sensor needs fx == fy and no skew, got K={K.tolist()}")
    cam_to_world = np.linalg.inv(to_homogeneous(T))
    return MitsubaCamera(
        to_world=cam_to_world @ OPENCV_TO_MITSUBA,
        fov_deg=fov_from_intrinsics(K, width, height, "x"),
        principal_point_offset_x=float((0.5 * width - K[0, 2]) / width),
        principal_point_offset_y=float((0.5 * height - K[1, 2]) / height),
    )


def mitsuba_to_opencv(camera: MitsubaCamera, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV ``(K (3, 3), T (3, 4))`` of Mitsuba sensor parameters (inverse of :func:`opencv_to_mitsuba`)."""
    to_world = check_shape("to_world", np.asarray(camera.to_world, float), "4 4")
    cx = width * (0.5 - camera.principal_point_offset_x)
    cy = height * (0.5 - camera.principal_point_offset_y)
    K = intrinsics_from_fov(camera.fov_deg, width, height, "x", principal_point=(cx, cy))
    cam_to_world = to_world @ OPENCV_TO_MITSUBA
    return K, np.linalg.inv(cam_to_world)[:3]


def opengl_camera_to_world(T: np.ndarray) -> np.ndarray:
    """nerfstudio / Blender pose (4, 4): camera-to-world with camera x right, y up, z backwards."""
    return np.linalg.inv(to_homogeneous(T)) @ OPENCV_TO_OPENGL


def opencv_from_opengl(camera_to_world: np.ndarray) -> np.ndarray:
    """OpenCV ``T`` (3, 4) of an OpenGL camera-to-world pose (inverse of :func:`opengl_camera_to_world`)."""
    pose = check_shape("camera_to_world", np.asarray(camera_to_world, float), "4 4")
    return np.linalg.inv(pose @ OPENCV_TO_OPENGL)[:3]


# ---------------------------------------------------------------------------------------------
# OccNet's cameras.npz: world_mat over the original mesh coordinates.
# ---------------------------------------------------------------------------------------------


def world_mat_from_normalized(T: np.ndarray, loc: np.ndarray, scale: float) -> np.ndarray:
    """OccNet ``world_mat`` (3, 4) over original coordinates, of normalized-frame ``T`` (3, 4).

    With ``x_n = (x_o - loc) / scale``: ``world_mat = [R / scale | t - R @ loc / scale]``.
    """
    T, loc = check_shape("T", np.asarray(T, float), "3 4"), check_shape("loc", np.asarray(loc, float), "3")
    R, t = T[:, :3], T[:, 3]
    return np.concatenate([R / scale, (t - R @ loc / scale)[:, None]], axis=1)


def normalized_from_world_mat(world_mat: np.ndarray, loc: np.ndarray, scale: float) -> np.ndarray:
    """Normalized-frame ``T`` (..., 3, 4) recovered as OccNet's ``fix_Rt_camera`` from its
    ``world_mat`` (..., 3, 4): ``R' = R s``, ``t' = t + R loc``."""
    world_mat = check_shape("world_mat", np.asarray(world_mat, float), "* 3 4")
    loc = check_shape("loc", np.asarray(loc, float), "3")
    R, t = world_mat[..., :3], world_mat[..., 3]
    return np.concatenate([R * scale, (t + R @ loc)[..., None]], axis=-1)


# --- capture formats: render/formats writes them, render/captures reads them ---
# Rotations as unit quaternions (w, x, y, z), the order COLMAP's images.txt writes (QW QX QY QZ).


def quaternion_from_rotation(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` (4,) of the rotation matrix ``R`` (3, 3), with ``w >= 0``.

    The branch on the largest of ``w, x, y, z`` keeps the square root away from zero (exact to
    ~1e-16 for any rotation, 180-degree turns included)."""
    R = check_shape("R", np.asarray(R, float), "3 3")
    trace = np.trace(R)
    diag = np.array([trace, R[0, 0], R[1, 1], R[2, 2]])
    i = int(np.argmax(diag))
    if i == 0:
        s = 2.0 * np.sqrt(1.0 + trace)  # 4w
        q = np.array([0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s])
    elif i == 1:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])  # 4x
        q = np.array([(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s])
    elif i == 2:
        s = 2.0 * np.sqrt(1.0 - R[0, 0] + R[1, 1] - R[2, 2])  # 4y
        q = np.array([(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s])
    else:
        s = 2.0 * np.sqrt(1.0 - R[0, 0] - R[1, 1] + R[2, 2])  # 4z
        q = np.array([(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s])
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def rotation_from_quaternion(q: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of the quaternion ``q = (w, x, y, z)`` (4,) (normalized first)."""
    q = check_shape("q", np.asarray(q, float), "4")
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def normals_to_camera(normal_world: np.ndarray, T: np.ndarray) -> np.ndarray:
    """World-frame normals (..., 3) in the OpenCV camera frame of ``T`` (3, 4): ``R n`` (zeros stay zero)."""
    T = check_shape("T", np.asarray(T, float), "3 4")
    return np.asarray(normal_world) @ T[:, :3].T


# Frames of the capture formats ``3d43d import`` reads (docs/conventions.md, "Capture formats"):
# * COLMAP ``cam_from_world``: world -> camera, OpenCV axes: it is our ``T`` as it is;
# * nerfstudio ``transform_matrix`` / NeRF-synthetic ``transform_matrix``: camera -> world, OpenGL
#   axes: :func:`opencv_from_opengl`;
# * the similarity ``capture_to_normalized`` M (4, 4): ``x_normalized = M @ [x_capture, 1]``,
#   ``M = [s R | t]`` with a scale s > 0 and a rotation R.


def opencv_from_colmap(cam_from_world: np.ndarray) -> np.ndarray:
    """Our ``T`` (3, 4) of COLMAP's ``cam_from_world`` (3, 4) matrix: the same thing (world to camera,
    OpenCV axes, pixel centres at i + 0.5), checked."""
    T = check_shape("cam_from_world", np.asarray(cam_from_world, float), "3 4")
    problem = rotation_problem(T)
    if problem:
        raise ValueError(problem)
    return T.copy()


def similarity_matrix(scale: float, rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """The 4x4 ``[scale * rotation | translation]`` (a similarity: rotation (3, 3) proper, scale > 0)."""
    R = check_shape("rotation", np.asarray(rotation, float), "3 3")
    t = check_shape("translation", np.asarray(translation, float), "3")
    if not scale > 0:
        raise ValueError(f"a similarity needs a scale > 0, got {scale}")
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = float(scale) * R, t
    return M


def similarity_parts(M: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """(scale, rotation (3, 3), translation (3,)) of a similarity ``M`` (4, 4); ValueError when it is none."""
    M = check_shape("M", np.asarray(M, float), "4 4")
    if not np.allclose(M[3], [0.0, 0.0, 0.0, 1.0]):
        raise ValueError(f"the last row of a similarity must be [0, 0, 0, 1], got {M[3].tolist()}")
    scale = float(np.cbrt(np.linalg.det(M[:3, :3])))
    if not scale > 0:
        raise ValueError("the 3x3 part of a similarity must have a positive determinant")
    R = M[:3, :3] / scale
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-6):
        raise ValueError("the 3x3 part of the matrix is not a scaled rotation")
    return scale, R, M[:3, 3].copy()


def similarity_inverse(M: np.ndarray) -> np.ndarray:
    """The inverse of a similarity ``M`` (4, 4), written out (``[R^T / s | -R^T t / s]``)."""
    scale, R, t = similarity_parts(M)
    return similarity_matrix(1.0 / scale, R.T, -R.T @ t / scale)


def transform_points(M: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``points`` (N, 3) mapped by the 4x4 ``M`` (``M @ [x, 1]``)."""
    points = check_shape("points", np.asarray(points, float), "N 3")
    M = check_shape("M", np.asarray(M, float), "4 4")
    return points @ M[:3, :3].T + M[:3, 3]


def extrinsics_through(T: np.ndarray, M: np.ndarray) -> np.ndarray:
    """World-to-camera ``T`` (..., 3, 4) of frame A expressed in frame B, where the similarity ``M``
    (4, 4) maps A to B (``x_B = s R x_A + t``): ``T_B = [R_c R^T | s t_c - R_c R^T t]``.

    The camera keeps its orientation and its image; distances in the camera frame scale by s, so
    the same pixels see the same points (``project`` is unchanged)."""
    T = check_shape("T", np.asarray(T, float), "* 3 4")
    scale, R, t = similarity_parts(M)
    Rc, tc = T[..., :3], T[..., 3]
    R_new = Rc @ R.T
    return np.concatenate([R_new, (scale * tc - np.einsum("...ij,j->...i", R_new, t))[..., None]], axis=-1)


def rotation_between(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The smallest rotation (3, 3) taking the direction ``a`` (3,) to ``b`` (3,) (Rodrigues; a half
    turn about an axis perpendicular to ``a`` when they are opposite)."""
    a = check_shape("a", np.asarray(a, float), "3")
    b = check_shape("b", np.asarray(b, float), "3")
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    v, c = np.cross(a, b), float(a @ b)
    if c < -1.0 + 1e-12:
        axis = np.cross(a, [1.0, 0.0, 0.0] if abs(a[0]) < 0.9 else [0.0, 1.0, 0.0])
        axis /= np.linalg.norm(axis)
        return 2.0 * np.outer(axis, axis) - np.eye(3)
    vx = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    return np.eye(3) + vx + vx @ vx / (1.0 + c)


def camera_up(T: np.ndarray) -> np.ndarray:
    """The world direction (..., 3) of each camera's image "up" (its -y axis, OpenCV) of ``T`` (..., 3, 4)."""
    T = check_shape("T", np.asarray(T, float), "* 3 4")
    return -T[..., 1, :3]


def distort_normalized(x: np.ndarray, y: np.ndarray, k1: float = 0.0, k2: float = 0.0, k3: float = 0.0,
                       p1: float = 0.0, p2: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV's (and COLMAP's OPENCV / RADIAL / SIMPLE_RADIAL) lens distortion of normalized image
    coordinates ``(x, y) = (X/Z, Y/Z)``: radial ``1 + k1 r^2 + k2 r^4 + k3 r^6`` and tangential
    ``p1, p2``; then ``u = fx x_d + cx``, ``v = fy y_d + cy``."""
    r2 = x * x + y * y
    radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    xd = x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x)
    yd = y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y
    return xd, yd
