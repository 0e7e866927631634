"""3D43D, its ablations (P, P+C) and the OccNet baselines (OccNet, OccNet-v), chosen by config.

Every model has the same interface::

    code = model.encode(images, K, T)   # images (B, V, 3, H, W) in [0, 1]; K (B, V, 3, 3) pixels;
                                        # T (B, V, 3, 4) world→camera
    logits = model.decode(code, points) # points (B, N, 3) world (normalized object) frame → (B, N)
    logits = model(images, K, T, points)

Any V >= 1; the output does not depend on the order of the views (except OccNet-v, whose frame is
view 0's by definition). Pixel-aligned models: a point behind a camera or outside its image gets
a zero feature from that view (its p' and t are still used), see :mod:`recon.geometry`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import torch
import torch.nn as nn

from core.checks import check_shape
from recon.config import MODEL_SPECS, ModelConfig, ModelFamily
from recon.decoders import ConditionalOccupancyDecoder, PointFeatureMLP
from recon.encoders import GlobalEncoder, UNetFeatureEncoder
from recon.geometry import camera_centres, project_to_pixels, sample_features, world_to_camera


@runtime_checkable
class OccupancyModel(Protocol):
    """What training, evaluation and refinement call on every model of :data:`recon.config.MODELS`."""

    def encode(self, images: torch.Tensor, K: torch.Tensor, T: torch.Tensor) -> Any:
        """images (B, V, 3, H, W) in [0, 1], K (B, V, 3, 3) pixels, T (B, V, 3, 4) world→camera → a code."""

    def decode(self, code: Any, points: torch.Tensor) -> torch.Tensor:
        """points (B, N, 3), world (normalized object) frame → occupancy logits (B, N)."""

    def __call__(self, images: torch.Tensor, K: torch.Tensor, T: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
        """decode(encode(images, K, T), points)."""


def check_views(images: torch.Tensor, K: torch.Tensor, T: torch.Tensor) -> None:
    """Shape checks of a batch of posed views: images (B, V, 3, H, W), K (B, V, 3, 3), T (B, V, 3, 4)."""
    sizes: dict[str, int] = {}
    check_shape("images", images, "B V 3 H W", sizes)
    check_shape("K", K, "B V 3 3", sizes)
    check_shape("T", T, "B V 3 4", sizes)


def check_points(points: torch.Tensor, batch: int) -> None:
    """Query points (B, N, 3) of a batch of ``batch`` objects."""
    check_shape("points", points, "B N 3", {"B": batch})


def aggregate_views(g: torch.Tensor, variance: str) -> tuple[torch.Tensor, torch.Tensor]:
    """Mean and variance over views.

    Args:
        g: (B, V, N, D) per-view point features.
        variance: 'elementwise' → ĝ (B, N, D) = mean_i (g_i - ḡ)²;
            'norm' → ĝ (B, N, 1) = mean_i ||ḡ - g_i||₂ (the paper's Eq. 2).
    Returns:
        ḡ (B, N, D), ĝ. One view gives ĝ = 0.
    """
    mean = g.mean(dim=1)
    diff = g - mean[:, None]
    if variance == "elementwise":
        return mean, diff.square().mean(dim=1)
    if variance == "norm":
        return mean, torch.linalg.vector_norm(diff, dim=-1).mean(dim=1)[..., None]
    raise ValueError(f"variance must be 'elementwise' or 'norm', got {variance!r}")


@dataclass
class PixelAlignedCode:
    """What a pixel-aligned model keeps of its views: feature maps (B, V, C, H, W), their pooled
    mean c̄ (B, C), and the cameras K (B, V, 3, 3), T (B, V, 3, 4)."""

    features: torch.Tensor
    pooled: torch.Tensor
    K: torch.Tensor
    T: torch.Tensor


@dataclass
class GlobalCode:
    """OccNet's code: the global feature averaged over views (B, D), and view 0's T (B, 3, 4)."""

    feature: torch.Tensor
    T0: torch.Tensor


class PixelAlignedOccupancy(nn.Module):
    """3D43D (P+C+V) and its ablations P and P+C.

    Per point p and view i: c_i = C_i sampled at the projection of p; p'_i = R_i p + t_i;
    t_i = camera centre. g_i = g([c_i, p'_i]) (P) or g([c_i, p'_i, t_i]) (P+C, 3D43D).
    f gets ḡ + c̄ (c̄ = feature maps pooled over space and views, mapped to the width of g by a
    linear layer only when C differs from it) and is conditioned per point on ĝ (3D43D) or on a
    zero code (P, P+C: "mean only"; the conditional batch norms then act as ordinary ones).
    The P ablation uses p in the camera frame, p': the paper's baseline is "DISN-like but with a
    view-centric coordinate frame".
    """

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        spec = MODEL_SPECS[cfg.name]
        if spec.family != "pixel-aligned":
            raise ValueError(f"not a pixel-aligned model: {cfg.name!r}")
        self.use_camera_centre = spec.options.camera_centre
        self.use_variance = spec.options.variance
        self.variance = cfg.variance
        C, D = cfg.feature_channels, cfg.hidden_dim
        self.encoder = UNetFeatureEncoder(cfg.backbone, C, cfg.unet_decoder_channels, cfg.encoder_weights)
        self.point_mlp = PointFeatureMLP(C + 3 + (3 if self.use_camera_centre else 0), D, cfg.point_blocks)
        self.pooled_to_hidden = nn.Identity() if C == D else nn.Linear(C, D)
        cond_dim = (D if cfg.variance == "elementwise" else 1) if self.use_variance else 1
        self.decoder = ConditionalOccupancyDecoder(D, cond_dim, D, cfg.decoder_blocks)

    def encode(self, images: torch.Tensor, K: torch.Tensor, T: torch.Tensor) -> PixelAlignedCode:
        check_views(images, K, T)
        B, V = images.shape[:2]
        features = self.encoder(images.flatten(0, 1))
        features = features.reshape(B, V, *features.shape[1:])
        return PixelAlignedCode(features, features.mean(dim=(1, 3, 4)), K, T)

    def point_features(self, code: PixelAlignedCode, points: torch.Tensor) -> torch.Tensor:
        """Per-view geometry-aware features g_i: (B, N, 3) → (B, V, N, D)."""
        check_points(points, code.features.shape[0])
        p_cam = world_to_camera(points, code.T)
        uv, in_front = project_to_pixels(p_cam, code.K)
        c, _ = sample_features(code.features, uv, in_front)
        parts = [c, p_cam.to(c.dtype)]
        if self.use_camera_centre:
            centres = camera_centres(code.T).to(c.dtype)
            parts.append(centres[:, :, None, :].expand_as(p_cam))
        return self.point_mlp(torch.cat(parts, dim=-1))

    def decode(self, code: PixelAlignedCode, points: torch.Tensor) -> torch.Tensor:
        g = self.point_features(code, points)
        mean, var = aggregate_views(g, self.variance)
        x = mean + self.pooled_to_hidden(code.pooled)[:, None, :]
        cond = var if self.use_variance else x.new_zeros(x.shape[0], 1, 1)
        return self.decoder(x, cond)

    def forward(self, images: torch.Tensor, K: torch.Tensor, T: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
        return self.decode(self.encode(images, K, T), points)


class GlobalFeatureOccupancy(nn.Module):
    """OccNet (object-centric points) and OccNet-v (points in view 0's camera frame).

    A ResNet global feature per view, averaged over views; the decoder takes the point and is
    conditioned on that feature through conditional batch norm.
    """

    def __init__(self, cfg: ModelConfig):
        super().__init__()
        spec = MODEL_SPECS[cfg.name]
        if spec.family != "global-feature":
            raise ValueError(f"not an OccNet model: {cfg.name!r}")
        self.view_centric = spec.options.view_centric
        self.encoder = GlobalEncoder(cfg.global_backbone, cfg.global_dim, cfg.encoder_weights, cfg.global_norm)
        self.decoder = ConditionalOccupancyDecoder(3, cfg.global_dim, cfg.hidden_dim, cfg.decoder_blocks)

    def encode(self, images: torch.Tensor, K: torch.Tensor, T: torch.Tensor) -> GlobalCode:
        check_views(images, K, T)
        B, V = images.shape[:2]
        feature = self.encoder(images.flatten(0, 1)).reshape(B, V, -1).mean(dim=1)
        return GlobalCode(feature, T[:, 0])

    def decode(self, code: GlobalCode, points: torch.Tensor) -> torch.Tensor:
        check_points(points, code.feature.shape[0])
        if self.view_centric:
            points = world_to_camera(points, code.T0[:, None])[:, 0]
        return self.decoder(points.to(code.feature.dtype), code.feature[:, None, :])

    def forward(self, images: torch.Tensor, K: torch.Tensor, T: torch.Tensor, points: torch.Tensor) -> torch.Tensor:
        return self.decode(self.encode(images, K, T), points)


#: The network of each model family (:attr:`recon.config.ModelSpec.family`): the class that
#: :func:`build_model` builds, with the row's :class:`recon.config.ModelOptions` read in its ``__init__``.
ARCHITECTURES: dict[ModelFamily, type[nn.Module]] = {
    "pixel-aligned": PixelAlignedOccupancy,
    "global-feature": GlobalFeatureOccupancy,
}


def build_model(cfg: ModelConfig) -> nn.Module:
    """The model named by ``cfg.name``: the class of its family (:data:`ARCHITECTURES`) built from
    ``cfg`` (an ``nn.Module`` that is an :class:`OccupancyModel`)."""
    return ARCHITECTURES[MODEL_SPECS[cfg.name].family](cfg)
