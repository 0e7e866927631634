"""3d43d's rendering layer: conventions (cameras, layout, viewpoints), Mitsuba rendering, differentiable rendering.

``import render`` stays light (no Mitsuba, no torch); the notebook API is loaded on first use::

    import render
    result = render.render_views("chair.obj", render.RenderConfig(width=128, height=128))
    result.rgb, result.mask, result.depth, result.normal, result.K, result.T
"""

from __future__ import annotations

import importlib
from typing import Any

#: public name -> module that defines it (imported lazily).
_LAZY = {
    "RenderConfig": "render.renderer",
    "RenderResult": "render.renderer",
    "Renderer": "render.renderer",
    "render_views": "render.renderer",
    "object_seed": "render.renderer",
    "ViewpointConfig": "render.viewpoints",
    "Viewpoints": "render.viewpoints",
    "sample_viewpoints": "render.viewpoints",
    "PreparedMesh": "render.meshes",
    "prepare_mesh": "render.meshes",
    "find_meshes": "render.meshes",
    "write_object_folder": "render.writer",
    "write_render_outputs": "render.writer",
    "is_complete": "render.layout",
    "InputError": "core.errors",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'render' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(list(globals()) + __all__)
