"""Predicting one object: posed views in, mesh out (MISE extraction of the decoded field).

:func:`reconstruct` is the one prediction path of the project: ``3d43d evaluate``, the study
figures (:mod:`pipelines.figures`) and ``3d43d reconstruct`` all go through it;
:func:`predict_stored` feeds it from an object folder (:class:`recon.data.StoredViews`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from recon.data import StoredViews
from recon.extraction import ExtractionConfig, ExtractionResult, extract_mesh


def reconstruct(
    model: torch.nn.Module, images: torch.Tensor, K: torch.Tensor, T: torch.Tensor,
    config: ExtractionConfig, device: torch.device,
) -> ExtractionResult:
    """Mesh of one object from its posed views: images (V, 3, H, W) in [0, 1], K (V, 3, 3), T (V, 3, 4)."""
    if images.ndim != 4 or K.shape != (len(images), 3, 3) or T.shape != (len(images), 3, 4):
        raise ValueError(f"expected images (V, 3, H, W), K (V, 3, 3), T (V, 3, 4); got "
                         f"{tuple(images.shape)}, {tuple(K.shape)}, {tuple(T.shape)}")
    model.eval()
    with torch.no_grad():
        code = model.encode(images[None].to(device), K[None].to(device), T[None].to(device))

    def field(points: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return model.decode(code, points[None].to(device))[0].float().cpu()

    return extract_mesh(field, config)


def predict_stored(
    model: torch.nn.Module, stored: StoredViews, view_ids: list[int], image_size: int,
    config: ExtractionConfig, device: torch.device, T_given: np.ndarray | None = None,
) -> tuple[ExtractionResult, dict[str, Any]]:
    """Mesh from views ``view_ids`` of a stored object at the model's ``image_size``.

    ``T_given`` (V, 3, 4): the cameras the model is told (e.g. noisy ones), instead of the stored.
    Returns the extraction and the inputs (``images``, ``K``, ``T`` as given to the model).
    """
    inputs = stored.select(view_ids, image_size)
    if T_given is not None:
        inputs["T"] = torch.from_numpy(np.asarray(T_given, np.float64)).float()
    return reconstruct(model, inputs["images"], inputs["K"], inputs["T"], config, device), inputs
