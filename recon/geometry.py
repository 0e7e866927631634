"""Camera geometry for pixel-aligned features (OpenCV frame, pixel K; see docs/conventions.md).

Conventions: ``T = [R | t]`` (3×4) maps world to camera, ``x_cam = R x + t``; the camera centre in
the world is ``-R^T t``; ``K`` is in pixels and the centre of pixel (column i, row j) is
``(i + 0.5, j + 0.5)``, so the image spans ``[0, W] x [0, H]`` and ``grid_sample`` with
``align_corners=False`` takes ``2u/W - 1``.

Points behind a camera (``z <= min_depth``) or projecting outside its image get a **zero feature**
and ``valid = False``; bilinear taps that fall outside the image read zeros
(``padding_mode="zeros"``), so a point within half a pixel of the border gets a partly faded
feature, as ``grid_sample`` defines it.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from kornia.geometry.camera import project_points as kornia_project_points

#: depth (normalized units) below which a point counts as behind the camera.
MIN_DEPTH = 1e-4


def _check(name: str, tensor: torch.Tensor, tail: tuple[int, ...]) -> None:
    if tensor.shape[-len(tail):] != tail:
        raise ValueError(f"{name} must have shape (..., {', '.join(map(str, tail))}), got {tuple(tensor.shape)}")


def world_to_camera(points: torch.Tensor, T: torch.Tensor) -> torch.Tensor:
    """Points in each view's camera frame.

    Args:
        points: (B, N, 3) world (normalized object frame).
        T: (B, V, 3, 4) world→camera extrinsics.
    Returns:
        (B, V, N, 3) ``R p + t`` per view.
    """
    _check("points", points, (3,))
    _check("T", T, (3, 4))
    if points.dim() != 3 or T.dim() != 4 or points.shape[0] != T.shape[0]:
        raise ValueError(f"expected points (B, N, 3) and T (B, V, 3, 4), got {tuple(points.shape)} and {tuple(T.shape)}")
    R, t = T[..., :3], T[..., 3]
    return torch.einsum("bvij,bnj->bvni", R, points) + t[:, :, None, :]


def camera_centres(T: torch.Tensor) -> torch.Tensor:
    """Camera centres in the world, ``-R^T t``: (..., 3, 4) → (..., 3)."""
    _check("T", T, (3, 4))
    R, t = T[..., :3], T[..., 3:]
    return -(R.transpose(-1, -2) @ t)[..., 0]


def project_to_pixels(points_cam: torch.Tensor, K: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Pixel coordinates of camera-frame points (kornia's pinhole projection).

    Args:
        points_cam: (B, V, N, 3) camera-frame points.
        K: (B, V, 3, 3) pixel intrinsics.
    Returns:
        uv: (B, V, N, 2) pixel coordinates ``(u, v)``; points behind the camera are projected with
        their depth clamped to ``MIN_DEPTH`` (finite, flagged by ``in_front``).
        in_front: (B, V, N) bool, ``z > MIN_DEPTH``.
    """
    _check("points_cam", points_cam, (3,))
    _check("K", K, (3, 3))
    z = points_cam[..., 2:3]
    in_front = z[..., 0] > MIN_DEPTH
    safe = torch.cat([points_cam[..., :2], z.clamp_min(MIN_DEPTH)], dim=-1)
    Kb = K[:, :, None].expand(*safe.shape[:-1], 3, 3)
    return kornia_project_points(safe, Kb), in_front


def pixels_to_grid(uv: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """Pixel coordinates → ``grid_sample`` coordinates (align_corners=False): (..., 2) → (..., 2)."""
    _check("uv", uv, (2,))
    scale = uv.new_tensor([2.0 / width, 2.0 / height])
    return uv * scale - 1.0


def sample_features(
    feature_maps: torch.Tensor, uv: torch.Tensor, in_front: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Bilinearly sample per-view feature maps at pixel coordinates (differentiable).

    Args:
        feature_maps: (B, V, C, H, W).
        uv: (B, V, N, 2) pixel coordinates.
        in_front: (B, V, N) bool.
    Returns:
        features: (B, V, N, C); zero for invalid points.
        valid: (B, V, N) bool, in front of the camera and inside ``[0, W] x [0, H]``.
    """
    if feature_maps.dim() != 5:
        raise ValueError(f"feature_maps must be (B, V, C, H, W), got {tuple(feature_maps.shape)}")
    B, V, C, H, W = feature_maps.shape
    if uv.shape[:2] != (B, V) or uv.shape[-1] != 2:
        raise ValueError(f"uv must be ({B}, {V}, N, 2), got {tuple(uv.shape)}")
    grid = pixels_to_grid(uv, H, W)
    inside = (grid.abs() <= 1.0).all(dim=-1)
    valid = inside & in_front
    grid = torch.where(valid[..., None], grid, torch.full_like(grid, 2.0))  # outside → zeros
    sampled = F.grid_sample(
        feature_maps.reshape(B * V, C, H, W),
        grid.reshape(B * V, -1, 1, 2).to(feature_maps.dtype),
        mode="bilinear", padding_mode="zeros", align_corners=False,
    )  # (B*V, C, N, 1)
    features = sampled[..., 0].reshape(B, V, C, -1).permute(0, 1, 3, 2)
    return features * valid[..., None].to(features.dtype), valid


def resize_intrinsics(K: torch.Tensor, old_size: tuple[int, int], new_size: tuple[int, int]) -> torch.Tensor:
    """Intrinsics for an image resized from ``old_size`` to ``new_size`` (both ``(W, H)``).

    With pixel edges at 0 and W, resizing scales u and v: ``K' = diag(sx, sy, 1) K``.
    """
    _check("K", K, (3, 3))
    sx, sy = new_size[0] / old_size[0], new_size[1] / old_size[1]
    S = K.new_tensor([[sx, 0.0, 0.0], [0.0, sy, 0.0], [0.0, 0.0, 1.0]])
    return S @ K
