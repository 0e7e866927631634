"""Data-parallel training under ``torchrun`` (PyTorch's DistributedDataParallel).

``torchrun --nproc-per-node N -m pipelines.cli train ...`` starts N processes with ``RANK``,
``WORLD_SIZE``, ``LOCAL_RANK`` and ``MASTER_ADDR``/``MASTER_PORT`` set; :class:`Distributed`
reads them (one process without them: nothing changes). Every rank builds the same global batch
of step ``s`` (the trainer's batches depend only on the seed and the step) and keeps its own
contiguous slice of ``batch_size / N`` objects, so N processes train the same model as one
process with the same global batch: DDP averages the gradients of equal slices, which is the
gradient of the batch mean (OccNet's loss). Only rank 0 writes checkpoints, metrics and logs.
Backends: ``gloo`` on CPU, ``nccl`` on CUDA (one GPU per local rank).

Batch norms compute their statistics per rank (per slice), as DDP does by default; with
``train.sync_batch_norm`` they are SyncBatchNorm (CUDA only). Group norm
(``model.global_norm = "group"``) is independent of the batch, hence of the split.
"""

from __future__ import annotations

import datetime as _dt
import os
from dataclasses import dataclass
from typing import Any

from core.errors import InputError


@dataclass(frozen=True)
class Distributed:
    """This process's place in a torchrun world (rank 0 of 1 without torchrun)."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @classmethod
    def from_env(cls, environ: dict[str, str] | os._Environ = os.environ) -> "Distributed":
        """The world torchrun describes in the environment; InputError when it is inconsistent."""
        if "WORLD_SIZE" not in environ:
            return cls()
        try:
            world = int(environ["WORLD_SIZE"])
            rank = int(environ.get("RANK", "-1"))
            local = int(environ.get("LOCAL_RANK", environ.get("RANK", "0")))
        except ValueError:
            raise InputError("RANK, WORLD_SIZE and LOCAL_RANK must be integers (start with torchrun)") from None
        if world < 1 or not 0 <= rank < world:
            raise InputError(f"RANK {rank} is not in a world of WORLD_SIZE {world} (start with torchrun)")
        return cls(rank, world, local)

    def shard(self, n: int) -> slice:
        """This rank's contiguous part of a global batch of ``n`` objects."""
        if n % self.world_size:
            raise InputError(f"train.batch_size {n} must be a multiple of the {self.world_size} processes")
        per = n // self.world_size
        return slice(self.rank * per, (self.rank + 1) * per)

    def start(self, device: Any, timeout_s: float | None = None) -> None:
        """Join the process group (gloo on CPU, nccl on CUDA); a missing rank fails after ``timeout_s``
        (default: ``$TORCH_DIST_TIMEOUT_S`` or 300)."""
        if not self.enabled:
            return
        timeout_s = float(os.environ.get("TORCH_DIST_TIMEOUT_S", 300.0)) if timeout_s is None else timeout_s
        import torch.distributed as dist

        if dist.is_initialized():
            return
        backend = "nccl" if device.type == "cuda" else "gloo"
        try:
            dist.init_process_group(backend, rank=self.rank, world_size=self.world_size,
                                    timeout=_dt.timedelta(seconds=timeout_s))
        except (RuntimeError, ValueError) as exc:
            raise InputError(f"cannot join the torchrun world as rank {self.rank} of {self.world_size} "
                             f"({backend}): {str(exc).splitlines()[0]}") from None

    def mean(self, value: Any) -> float:
        """The mean over the ranks of a scalar tensor (a collective: every rank calls it); NaN or
        inf on any rank makes it non-finite, so every rank sees the same verdict."""
        total = value.detach().float().reshape(1).clone()
        if self.enabled:
            import torch.distributed as dist

            dist.all_reduce(total)
        return float(total.item()) / self.world_size

    def stop(self) -> None:
        if self.enabled:
            import torch.distributed as dist

            if dist.is_initialized():
                dist.destroy_process_group()


def _global_batch_norm_function() -> Any:
    """An autograd Function: batch-norm statistics over every rank's slice (sums all-reduced),
    forward and backward (made here so torch is imported only when it is used)."""
    import torch
    import torch.distributed as dist

    class Function(torch.autograd.Function):
        @staticmethod
        def forward(ctx, x, weight, bias, eps):
            dims = [0] + list(range(2, x.dim()))
            shape = [1, -1] + [1] * (x.dim() - 2)
            count = torch.tensor([x.numel() / x.shape[1]], dtype=x.dtype)
            stats = torch.cat([x.sum(dims), (x * x).sum(dims), count])
            dist.all_reduce(stats)
            c = x.shape[1]
            n = stats[-1]
            mean = stats[:c] / n
            var = (stats[c:2 * c] / n - mean * mean).clamp_min(0.0)
            invstd = torch.rsqrt(var + eps)
            xhat = (x - mean.view(shape)) * invstd.view(shape)
            ctx.save_for_backward(xhat, invstd, weight, n)
            ctx.dims, ctx.shape = dims, shape
            out = xhat * weight.view(shape) + bias.view(shape) if weight is not None else xhat
            return out, mean, var * n / (n - 1).clamp_min(1.0)

        @staticmethod
        def backward(ctx, dy, _dmean, _dvar):
            xhat, invstd, weight, n = ctx.saved_tensors
            dims, shape = ctx.dims, ctx.shape
            w = weight if weight is not None else torch.ones_like(invstd)
            dxhat = dy * w.view(shape)
            local = torch.cat([dxhat.sum(dims), (dxhat * xhat).sum(dims)])
            sums = local.clone()
            dist.all_reduce(sums)
            c = xhat.shape[1]
            sum_dxhat, sum_dxhat_xhat = sums[:c].view(shape), sums[c:].view(shape)
            dx = invstd.view(shape) / n * (n * dxhat - sum_dxhat - xhat * sum_dxhat_xhat)
            grad_w = (dy * xhat).sum(dims) if weight is not None else None
            grad_b = dy.sum(dims) if weight is not None else None
            return dx, grad_w, grad_b, None

    return Function


def global_batch_norm(model: Any, device: Any) -> Any:
    """``model`` with every batch norm computing its statistics over the global batch under
    torchrun: PyTorch's SyncBatchNorm on CUDA, an all-reduce of sums on CPU (gloo)."""
    import torch

    if device.type == "cuda":
        return torch.nn.SyncBatchNorm.convert_sync_batchnorm(model)
    function = _global_batch_norm_function()

    def forward(self, x):  # replaces _BatchNorm.forward on the instances below
        if not self.training:
            return torch.nn.functional.batch_norm(x, self.running_mean, self.running_var, self.weight, self.bias,
                                                  False, 0.0, self.eps)
        out, mean, var = function.apply(x, self.weight, self.bias, self.eps)
        if self.track_running_stats:
            with torch.no_grad():
                self.num_batches_tracked += 1
                m = self.momentum if self.momentum is not None else 1.0 / float(self.num_batches_tracked)
                self.running_mean.mul_(1 - m).add_(mean.detach(), alpha=m)
                self.running_var.mul_(1 - m).add_(var.detach(), alpha=m)
        return out

    import types

    for module in model.modules():
        if isinstance(module, torch.nn.modules.batchnorm._BatchNorm):
            module.forward = types.MethodType(forward, module)
    return model
