"""Point-wise MLPs: ResNet blocks, and the occupancy decoder with conditional batch norm.

Layout: point features are (B, D, N) (channels first, as OccNet's Conv1d decoders); conditioning
codes are (B, Dc, N) for per-point conditioning or (B, Dc, 1) for one code per object (broadcast).
"""

from __future__ import annotations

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


class ConditionalBatchNorm1d(nn.Module):
    """Batch norm without affine, then ``gamma(c) * x + beta(c)`` (OccNet's CBatchNorm1d).

    ``gamma`` starts at 1 and ``beta`` at 0 for every code, so a zero (or constant) code makes it an
    ordinary batch norm with a learned affine.

    Args:
        cond_dim: Dc. dim: D.
    Shapes: x (B, D, N); cond (B, Dc, N) or (B, Dc, 1) → (B, D, N).
    """

    def __init__(self, cond_dim: int, dim: int):
        super().__init__()
        self.bn = nn.BatchNorm1d(dim, affine=False)
        self.gamma = nn.Conv1d(cond_dim, dim, 1)
        self.beta = nn.Conv1d(cond_dim, dim, 1)
        nn.init.zeros_(self.gamma.weight)
        nn.init.ones_(self.gamma.bias)
        nn.init.zeros_(self.beta.weight)
        nn.init.zeros_(self.beta.bias)

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        if x.dim() != 3 or cond.dim() != 3 or cond.shape[0] != x.shape[0] or cond.shape[2] not in (1, x.shape[2]):
            raise ValueError(f"expected x (B, D, N) and cond (B, Dc, N|1), got {tuple(x.shape)} and {tuple(cond.shape)}")
        return self.gamma(cond) * self.bn(x) + self.beta(cond)


class ConditionalResnetBlock(nn.Module):
    """ResNet block of two 1×1 convolutions, each after a conditional batch norm and ReLU."""

    def __init__(self, cond_dim: int, dim: int):
        super().__init__()
        self.bn0 = ConditionalBatchNorm1d(cond_dim, dim)
        self.bn1 = ConditionalBatchNorm1d(cond_dim, dim)
        self.fc0 = nn.Conv1d(dim, dim, 1)
        self.fc1 = nn.Conv1d(dim, dim, 1)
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
        self.fc_in = nn.Conv1d(in_dim, dim, 1)
        self.blocks = nn.ModuleList(ConditionalResnetBlock(cond_dim, dim) for _ in range(blocks))
        self.bn_out = ConditionalBatchNorm1d(cond_dim, dim)
        self.fc_out = nn.Conv1d(dim, 1, 1)
        self.in_dim, self.cond_dim = in_dim, cond_dim

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        if x.dim() != 3 or x.shape[-1] != self.in_dim:
            raise ValueError(f"x must be (B, N, {self.in_dim}), got {tuple(x.shape)}")
        if cond.dim() != 3 or cond.shape[-1] != self.cond_dim:
            raise ValueError(f"cond must be (B, N|1, {self.cond_dim}), got {tuple(cond.shape)}")
        net = self.fc_in(x.transpose(1, 2))
        c = cond.transpose(1, 2)
        for block in self.blocks:
            net = block(net, c)
        return self.fc_out(F.relu(self.bn_out(net, c)))[:, 0]
