"""Rigid camera corrections: their parametrization, their effect on T, and camera noise.

A correction of view k is a rotation vector ``omega`` (3,) and a translation ``tau`` (3,), both in
the camera frame, applied after the given extrinsics::

    T' = [Q R | t + tau],   Q = rotation(omega)

that is, the object (the world origin, at ``t`` in the camera frame) turns about itself by ``Q`` and
moves by ``tau``.  Pivoting about the object rather than the camera centre keeps rotation and
translation nearly independent (a turn about the camera centre shifts the image almost exactly as a
sideways move does), which is what lets a few dozen Adam steps separate them.

``rotation`` maps ``omega`` through the unit quaternion ``(omega / 2, 1) / |(omega / 2, 1)|``:
smooth everywhere (no singularity at 0, where the gradient of |omega| would be undefined), a
rotation about ``omega`` by ``2 atan(|omega| / 2)`` (≈ |omega| for small corrections).

Mitsuba's sensor pose is not differentiable, so the renderer keeps the given camera and moves the
vertices instead: the mesh seen by ``T'`` looks exactly like the moved mesh
``x' = R^T (Q (R x + t) + tau - t)`` seen by ``T`` (:func:`move_vertices`).
"""

from __future__ import annotations

import numpy as np

from render.cameras import camera_center


def quaternion(omega: np.ndarray) -> np.ndarray:
    """Unit quaternion (x, y, z, w) of the rotation vector ``omega`` (3,) (module docstring)."""
    q = np.concatenate([0.5 * np.asarray(omega, np.float64), [1.0]])
    return q / np.linalg.norm(q)


def rotation(omega: np.ndarray) -> np.ndarray:
    """(3, 3) rotation matrix of the correction ``omega`` (3,)."""
    x, y, z, w = quaternion(omega)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def correct(T: np.ndarray, omega: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """Corrected extrinsics ``[Q R | t + tau]`` (3, 4) of ``T`` (3, 4)."""
    Q = rotation(omega)
    return np.concatenate([Q @ T[:, :3], (T[:, 3] + np.asarray(tau, np.float64))[:, None]], axis=1)


def rotation_error_deg(T_a: np.ndarray, T_b: np.ndarray) -> float:
    """Angle (degrees) of the relative rotation between the cameras ``T_a`` and ``T_b`` (3, 4).

    From ``||R_a - R_b||_F = 2 sqrt(2) sin(angle / 2)``, which stays accurate near 0 (the arccos of
    the trace turns float32 rounding of R into hundredths of a degree there).
    """
    chord = np.linalg.norm(np.asarray(T_a, np.float64)[:, :3] - np.asarray(T_b, np.float64)[:, :3])
    return float(np.degrees(2.0 * np.arcsin(min(1.0, chord / (2.0 * np.sqrt(2.0))))))


def centre_error(T_a: np.ndarray, T_b: np.ndarray) -> float:
    """Distance between the camera centres ``-R^T t`` of ``T_a`` and ``T_b`` (normalized units)."""
    return float(np.linalg.norm(camera_center(T_a) - camera_center(T_b)))


def perturb(T: np.ndarray, rotation_deg: float, translation_fraction: float, rng: np.random.Generator) -> np.ndarray:
    """``T`` (3, 4) with camera noise: a rotation by exactly ``rotation_deg`` about a random axis
    (about the camera centre) and a move of the centre by ``translation_fraction`` × its distance
    to the origin in a random direction."""
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    angle = np.radians(rotation_deg)
    skew = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    Q = np.eye(3) + np.sin(angle) * skew + (1 - np.cos(angle)) * skew @ skew
    centre = camera_center(T)
    step = rng.normal(size=3)
    step *= translation_fraction * np.linalg.norm(centre) / np.linalg.norm(step)
    R = Q @ T[:, :3]
    return np.concatenate([R, (-R @ (centre + step))[:, None]], axis=1)


def move_vertices(mi, dr, points, T: np.ndarray, omega, tau):
    """Vertices ``points`` (``mi.Point3f``) moved so that camera ``T`` sees them as ``correct(T, omega, tau)``
    sees the original ones; ``omega``/``tau`` are ``mi.Vector3f`` (may carry derivatives)."""
    half = omega * 0.5
    norm = dr.sqrt(dr.squared_norm(half) + 1.0)
    q = mi.Quaternion4f(half.x / norm, half.y / norm, half.z / norm, 1.0 / norm)
    Q = dr.quat_to_matrix(mi.Matrix3f, q)
    R = mi.Matrix3f(np.asarray(T[:, :3], np.float32))
    R_inverse = mi.Matrix3f(np.ascontiguousarray(T[:, :3].T, np.float32))
    return mi.Point3f(R_inverse @ (Q @ (R @ mi.Vector3f(points)) + tau))
