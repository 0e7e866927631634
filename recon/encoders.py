"""Image encoders: a U-Net with a ResNet encoder (pixel-aligned features) and a global ResNet.

Both take images in ``[0, 1]`` and apply ImageNet normalization themselves. Weights are random by
default; :func:`load_encoder_weights` loads a local file (safetensors or a ``weights_only``
PyTorch state dict), never an unpickled object.
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn as nn
import torchvision

from core.errors import InputError

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)


def normalize_imagenet(images: torch.Tensor) -> torch.Tensor:
    """ImageNet normalization of (..., 3, H, W) images in [0, 1]."""
    if images.dim() < 3 or images.shape[-3] != 3:
        raise ValueError(f"images must be (..., 3, H, W), got {tuple(images.shape)}")
    mean = images.new_tensor(IMAGENET_MEAN)[:, None, None]
    std = images.new_tensor(IMAGENET_STD)[:, None, None]
    return (images - mean) / std


def read_state_dict(path: str | Path) -> dict[str, torch.Tensor]:
    """Tensors of a local weights file: ``.safetensors``, or a ``torch.save``d state dict.

    A PyTorch file is read with ``weights_only=True``; a checkpoint that nests the state dict
    under ``"state_dict"`` or ``"model"`` is unwrapped.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError("no such weights file", path)
    try:
        if path.suffix == ".safetensors":
            from safetensors.torch import load_file

            return load_file(str(path))
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any reader failure is a bad file
        reason = type(exc).__name__ + (f": {str(exc).splitlines()[0]}" if str(exc) else "")
        raise InputError(f"cannot read weights (not a safetensors file or a torch state dict; {reason})", path) from None
    for key in ("state_dict", "model"):
        if isinstance(state, dict) and isinstance(state.get(key), dict):
            state = state[key]
    if not isinstance(state, dict):
        raise InputError("weights file holds no state dict", path)
    return state


def load_encoder_weights(backbone: nn.Module, path: str | Path) -> None:
    """Load a local ResNet state dict into ``backbone``; missing/unexpected keys are an error.

    The classifier (``fc.*``) of an ImageNet checkpoint is ignored.
    """
    state = {k: v for k, v in read_state_dict(path).items() if not k.startswith("fc.")}
    own = backbone.state_dict()
    missing = [k for k in own if k not in state and not k.startswith("fc.")]
    unexpected = [k for k in state if k not in own]
    if missing or unexpected:
        raise InputError(
            f"weights do not fit the encoder: {len(missing)} missing (e.g. {missing[:2]}), "
            f"{len(unexpected)} unexpected (e.g. {unexpected[:2]})", path,
        )
    bad = [k for k in state if state[k].shape != own[k].shape]
    if bad:
        raise InputError(f"weights have wrong shapes for {bad[:3]}", path)
    backbone.load_state_dict(state, strict=False)


class UNetFeatureEncoder(nn.Module):
    """U-Net (ResNet encoder, skip connections) → C-channel feature map at input resolution.

    Args:
        backbone: a ResNet name known to segmentation_models_pytorch (``resnet18``, ``resnet50``…).
        channels: C, the output channels.
        decoder_channels: U-Net decoder widths, one per stage (5 stages).
        weights: optional local file with ResNet weights for the encoder.
    """

    def __init__(self, backbone: str, channels: int, decoder_channels: tuple[int, ...], weights: str = ""):
        super().__init__()
        import segmentation_models_pytorch as smp

        self.net = smp.Unet(
            encoder_name=backbone, encoder_depth=len(decoder_channels), encoder_weights=None,
            decoder_channels=tuple(decoder_channels), classes=channels, activation=None,
        )
        self.channels = channels
        self.stride = 2 ** len(decoder_channels)
        if weights:
            load_encoder_weights(self.net.encoder, weights)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """(N, 3, H, W) in [0, 1] → (N, C, H, W); H and W must be multiples of ``stride``."""
        if images.dim() != 4 or images.shape[1] != 3:
            raise ValueError(f"images must be (N, 3, H, W), got {tuple(images.shape)}")
        H, W = images.shape[-2:]
        if H % self.stride or W % self.stride:
            raise ValueError(f"image size must be a multiple of {self.stride}, got {H}x{W}")
        return self.net(normalize_imagenet(images))


def group_norm(channels: int) -> nn.GroupNorm:
    """GroupNorm with 32 groups (fewer when ``channels`` is not a multiple of 32)."""
    groups = 32
    while channels % groups:
        groups //= 2
    return nn.GroupNorm(groups, channels)


class GlobalEncoder(nn.Module):
    """OccNet's image encoder: a ResNet whose pooled 512/2048-d feature maps to ``out_dim``.

    Args:
        backbone: resnet18, resnet34 or resnet50 (torchvision), or mobilenet_v3_small (a 1M-parameter
            encoder for smoke runs; its pooled 576-d feature maps to ``out_dim``).
        out_dim: size of the global feature.
        weights: optional local file with (batch-norm) ResNet weights.
        norm: 'batch' (torchvision's ResNet) or 'group' (GroupNorm in place of every batch norm).
    """

    def __init__(self, backbone: str, out_dim: int, weights: str = "", norm: str = "batch"):
        super().__init__()
        factories = {"resnet18": torchvision.models.resnet18, "resnet34": torchvision.models.resnet34,
                     "resnet50": torchvision.models.resnet50, "mobilenet_v3_small": torchvision.models.mobilenet_v3_small}
        if backbone not in factories:
            raise InputError(f"global encoder must be one of {sorted(factories)}, got {backbone!r}")
        if norm not in ("batch", "group"):
            raise ValueError(f"norm must be 'batch' or 'group', got {norm!r}")
        if weights and norm == "group":
            raise InputError("ResNet weights are for batch norm; a group-norm encoder cannot load them", weights)
        self.net = factories[backbone](weights=None, norm_layer=group_norm if norm == "group" else None)
        if weights:
            load_encoder_weights(self.net, weights)
        if backbone.startswith("mobilenet"):  # the classifier head becomes one linear map
            self.net.classifier = nn.Linear(self.net.classifier[0].in_features, out_dim)
        else:
            self.net.fc = nn.Linear(self.net.fc.in_features, out_dim)

    def forward(self, images: torch.Tensor) -> torch.Tensor:
        """(N, 3, H, W) in [0, 1] → (N, out_dim)."""
        if images.dim() != 4 or images.shape[1] != 3:
            raise ValueError(f"images must be (N, 3, H, W), got {tuple(images.shape)}")
        return self.net(normalize_imagenet(images))
