"""Point-wise MLPs: ResNet blocks, and the occupancy decoder with conditional batch norm.

Layout: point features are channels-last, (B, N, D), so every 1×1 layer is one matrix product
(``nn.Linear``); OccNet's Conv1d decoders compute the same function on (B, D, N) at up to 3× the
cost on a CPU (``benchmarks/bench_decoder.py``). Conditioning codes are (B, N, Dc) for per-point
conditioning or (B, 1, Dc) for one code per object (broadcast over the points). Checkpoints written
when these layers were ``Conv1d`` (weights (out, in, 1)) still load: see ``load_conv1d_weights``.
"""

from __future__ import annotations

from typing import Any

import torch
import torch.nn as nn
import torch.nn.functional as F


class ResnetBlockFC(nn.Module):
    """Fully connected ResNet block on (..., D) features: ``x + fc1(relu(fc0(relu(x))))``."""

    def __init__(self, dim: int):
        super().__init__()
        self.fc0 = nn.Linear(dim, dim)
        self.fc1 = nn.Linear(dim, dim)
        nn.init.zeros_(self.fc1.weight)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.fc1(F.relu(self.fc0(F.relu(x))))


class PointFeatureMLP(nn.Module):
    """The paper's g: a linear layer ``in_dim → dim`` then ``blocks`` ResNet blocks: (..., in_dim) → (..., dim)."""

    def __init__(self, in_dim: int, dim: int, blocks: int):
        super().__init__()
        self.fc_in = nn.Linear(in_dim, dim)
        self.blocks = nn.ModuleList(ResnetBlockFC(dim) for _ in range(blocks))
        self.in_dim = in_dim

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.shape[-1] != self.in_dim:
            raise ValueError(f"expected (..., {self.in_dim}) input, got {tuple(x.shape)}")
        x = self.fc_in(x)
        for block in self.blocks:
            x = block(x)
        return x




def load_conv1d_weights(module: nn.Module, state_dict: dict[str, Any], prefix: str, *args: Any) -> None:
    """Load-state-dict pre-hook: a ``Conv1d`` 1×1 weight (out, in, 1) in ``state_dict`` becomes the
    ``Linear`` weight (out, in) that this module's layer now holds (in place, only under ``prefix``)."""
    for name, param in module.named_parameters():
        key = prefix + name
        value = state_dict.get(key)
        if isinstance(value, torch.Tensor) and value.dim() == 3 and value.shape[-1] == 1 and param.dim() == 2:
            state_dict[key] = value[..., 0]


class ConditionalBatchNorm1d(nn.Module):
    """Batch norm without affine, then ``gamma(c) * x + beta(c)`` (OccNet's CBatchNorm1d).

    The statistics are per channel over every point of every object in the batch, as a batch norm
    on (B, D, N). ``gamma`` starts at 1 and ``beta`` at 0 for every code, so a zero (or constant)
    code makes it an ordinary batch norm with a learned affine.

    Args:
        cond_dim: Dc. dim: D.
    Shapes: x (B, N, D); cond (B, N, Dc) or (B, 1, Dc) → (B, N, D).
    """

    def __init__(self, cond_dim: int, dim: int):
        super().__init__()
        self.bn = nn.BatchNorm1d(dim, affine=False)
        self.gamma = nn.Linear(cond_dim, dim)
        self.beta = nn.Linear(cond_dim, dim)
        nn.init.zeros_(self.gamma.weight)
        nn.init.ones_(self.gamma.bias)
        nn.init.zeros_(self.beta.weight)
        nn.init.zeros_(self.beta.bias)

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        if x.dim() != 3 or cond.dim() != 3 or cond.shape[0] != x.shape[0] or cond.shape[1] not in (1, x.shape[1]):
            raise ValueError(f"expected x (B, N, D) and cond (B, N|1, Dc), got {tuple(x.shape)} and {tuple(cond.shape)}")
        normed = self.bn(x.reshape(-1, x.shape[-1])).view(x.shape)
        return self.gamma(cond) * normed + self.beta(cond)


class ConditionalResnetBlock(nn.Module):
    """ResNet block of two point-wise linear layers, each after a conditional batch norm and ReLU.

    Shapes: x (B, N, D); cond (B, N|1, Dc) → (B, N, D).
    """

    def __init__(self, cond_dim: int, dim: int):
        super().__init__()
        self.bn0 = ConditionalBatchNorm1d(cond_dim, dim)
        self.bn1 = ConditionalBatchNorm1d(cond_dim, dim)
        self.fc0 = nn.Linear(dim, dim)
        self.fc1 = nn.Linear(dim, dim)
        nn.init.zeros_(self.fc1.weight)

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        net = self.fc0(F.relu(self.bn0(x, cond)))
        return x + self.fc1(F.relu(self.bn1(net, cond)))


class ConditionalOccupancyDecoder(nn.Module):
    """The occupancy function f: ``in_dim → dim``, ``blocks`` conditional ResNet blocks, a final
    conditional batch norm + ReLU, and a linear layer to one logit per point.

    Shapes: x (B, N, in_dim); cond (B, N, Dc) or (B, 1, Dc) → logits (B, N).
    """

    def __init__(self, in_dim: int, cond_dim: int, dim: int, blocks: int):
        super().__init__()
        self.fc_in = nn.Linear(in_dim, dim)
        self.blocks = nn.ModuleList(ConditionalResnetBlock(cond_dim, dim) for _ in range(blocks))
        self.bn_out = ConditionalBatchNorm1d(cond_dim, dim)
        self.fc_out = nn.Linear(dim, 1)
        self.in_dim, self.cond_dim = in_dim, cond_dim
        self.register_load_state_dict_pre_hook(load_conv1d_weights)

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        if x.dim() != 3 or x.shape[-1] != self.in_dim:
            raise ValueError(f"x must be (B, N, {self.in_dim}), got {tuple(x.shape)}")
        if cond.dim() != 3 or cond.shape[-1] != self.cond_dim:
            raise ValueError(f"cond must be (B, N|1, {self.cond_dim}), got {tuple(cond.shape)}")
        net = self.fc_in(x)
        for block in self.blocks:
            net = block(net, cond)
        return self.fc_out(F.relu(self.bn_out(net, cond)))[..., 0]


class Conv1dOccupancyDecoder(nn.Module):
    """OccNet's layout of the same function: 1×1 ``Conv1d`` layers on (B, D, N), the decoder's form
    until it became channels-last. Kept as the naive reference that ``tests/test_decoders.py`` and
    ``benchmarks/bench_decoder.py`` compare :class:`ConditionalOccupancyDecoder` against; its state
    dict (same names, weights (out, in, 1)) loads into that class. Shapes as that class."""

    def __init__(self, in_dim: int, cond_dim: int, dim: int, blocks: int):
        super().__init__()

        def cbn() -> nn.ModuleDict:
            return nn.ModuleDict({"bn": nn.BatchNorm1d(dim, affine=False), "gamma": nn.Conv1d(cond_dim, dim, 1),
                                  "beta": nn.Conv1d(cond_dim, dim, 1)})

        self.fc_in = nn.Conv1d(in_dim, dim, 1)
        self.blocks = nn.ModuleList(
            nn.ModuleDict({"bn0": cbn(), "bn1": cbn(), "fc0": nn.Conv1d(dim, dim, 1), "fc1": nn.Conv1d(dim, dim, 1)})
            for _ in range(blocks))
        self.bn_out = cbn()
        self.fc_out = nn.Conv1d(dim, 1, 1)

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        def norm(m: nn.ModuleDict, t: torch.Tensor) -> torch.Tensor:
            return m["gamma"](c) * m["bn"](t) + m["beta"](c)

        net, c = self.fc_in(x.transpose(1, 2)), cond.transpose(1, 2)
        for b in self.blocks:
            h = b["fc0"](F.relu(norm(b["bn0"], net)))
            net = net + b["fc1"](F.relu(norm(b["bn1"], h)))
        return self.fc_out(F.relu(norm(self.bn_out, net)))[:, 0]
