"""Mitsuba scenes: lighting templates from ``scenes/*.json`` plus one updatable mesh.

A template (``scenes/<name>.json``, or any JSON path) holds

* ``integrator``: a Mitsuba integrator dict for the colour pass (``path``, ``direct``...);
* ``environment``: ``{"type": "constant", "radiance": r}`` or ``{"type": "studio", "ambient": a,
  "resolution": [W, H], "softboxes": [{"azimuth_deg", "elevation_deg", "radius_deg",
  "intensity"}...]}`` (soft boxes painted into an environment map, so they light every viewpoint
  and can never be hit by a depth ray).

The object is one ``mi.Mesh`` built with the Python mesh API and filled through
``mi.traverse()``; a new object replaces its buffers (the scene is never reloaded, so memory stays
bounded over thousands of objects).  Its BSDF is two-sided diffuse with the per-vertex colour
attribute ``vertex_color``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np

from core.errors import InputError
from render.cameras import spherical_to_position
from render.meshes import PreparedMesh

#: Folder of the built-in scene templates.
SCENES_DIR = Path(__file__).resolve().parent.parent / "scenes"
#: Name of the object mesh inside the Mitsuba scene.
MESH_KEY = "object"


@dataclass(frozen=True)
class SceneTemplate:
    """A lighting set-up read from JSON."""

    name: str
    """Template name (file stem)."""
    description: str
    """What the lighting looks like."""
    integrator: dict[str, Any]
    """Mitsuba integrator dict of the colour pass."""
    environment: dict[str, Any]
    """Environment description (see module docstring)."""


def available_templates() -> list[str]:
    """Names of the built-in templates in ``scenes/``."""
    return sorted(p.stem for p in SCENES_DIR.glob("*.json"))


def load_template(name: str) -> SceneTemplate:
    """The template ``name`` (built-in) or at path ``name`` (``*.json``); InputError if unknown."""
    path = Path(name) if name.endswith(".json") else SCENES_DIR / f"{name}.json"
    if not path.is_file():
        raise InputError(f"unknown scene template {name!r} (built-in: {', '.join(available_templates())})")
    try:
        data = json.loads(path.read_text())
        template = SceneTemplate(
            name=path.stem, description=data.get("description", ""),
            integrator=dict(data["integrator"]), environment=dict(data["environment"]),
        )
    except KeyError as exc:
        raise InputError(f"scene template has no {exc.args[0]!r} (a template needs 'integrator' and "
                         "'environment', see scenes/studio.json)", path) from None
    except (json.JSONDecodeError, TypeError, ValueError) as exc:
        raise InputError(f"bad scene template: {exc}", path) from None
    if template.environment.get("type") not in ("constant", "studio"):
        raise InputError(f"environment.type must be 'constant' or 'studio', got {template.environment.get('type')!r}", path)
    return template


def studio_environment(env: dict[str, Any]) -> np.ndarray:
    """Latitude-longitude radiance map (H, W, 3) float32 of a ``studio`` environment.

    Texel (u, v) looks along Mitsuba's envmap direction ``(sin t sin p, cos t, -sin t cos p)``
    with ``p = 2 pi u``, ``t = pi v``.
    """
    width, height = env.get("resolution", (256, 128))
    u = (np.arange(width) + 0.5) / width
    v = (np.arange(height) + 0.5) / height
    phi, theta = np.meshgrid(2 * np.pi * u, np.pi * v)
    dirs = np.stack([np.sin(theta) * np.sin(phi), np.cos(theta), -np.sin(theta) * np.cos(phi)], axis=-1)
    radiance = np.full((height, width), float(env.get("ambient", 0.3)))
    for box in env.get("softboxes", []):
        centre = spherical_to_position(box["azimuth_deg"], box["elevation_deg"], 1.0)
        angle = np.degrees(np.arccos(np.clip(dirs @ centre, -1.0, 1.0)))
        radius = float(box["radius_deg"])
        edge = np.clip((radius - angle) / (0.5 * radius) + 0.5, 0.0, 1.0)
        radiance += float(box["intensity"]) * edge * edge * (3 - 2 * edge)  # smoothstep edge
    return np.repeat(radiance[..., None], 3, axis=-1).astype(np.float32)


def emitter_dict(mi: ModuleType, template: SceneTemplate) -> dict[str, Any]:
    """Mitsuba emitter dict of ``template``'s environment."""
    env = template.environment
    if env["type"] == "constant":
        return {"type": "constant", "radiance": {"type": "rgb", "value": float(env.get("radiance", 1.0))}}
    return {"type": "envmap", "bitmap": mi.Bitmap(studio_environment(env))}


def create_mesh(mi: ModuleType, mesh: PreparedMesh) -> Any:
    """A ``mi.Mesh`` (two-sided diffuse, per-vertex colour) holding ``mesh``."""
    props = mi.Properties()
    props["bsdf"] = mi.load_dict({
        "type": "twosided",
        "bsdf": {"type": "diffuse", "reflectance": {"type": "mesh_attribute", "name": "vertex_color"}},
    })
    shape = mi.Mesh(MESH_KEY, len(mesh.vertices), len(mesh.faces), props=props)
    float_buffer = type(mi.traverse(shape)["vertex_positions"])  # mi.Float, or an ArrayXf in scalar variants
    shape.add_attribute("vertex_color", 3, float_buffer(np.zeros(3 * len(mesh.vertices), np.float32)))
    return shape


def build_scene(mi: ModuleType, template: SceneTemplate | None, mesh: PreparedMesh) -> tuple[Any, Any]:
    """A Mitsuba scene with ``template``'s lighting (None: no emitter) and ``mesh``; returns (scene, params)."""
    scene_dict: dict[str, Any] = {"type": "scene", MESH_KEY: create_mesh(mi, mesh)}
    if template is not None:
        scene_dict["environment"] = emitter_dict(mi, template)
    scene = mi.load_dict(scene_dict)
    params = mi.traverse(scene)
    set_mesh(params, mesh)
    return scene, params


def build_textured_scene(mi: ModuleType, template: SceneTemplate | None, mesh: PreparedMesh) -> Any:
    """A scene of its own for a mesh with image textures: one shape per :class:`TextureMap` (a
    two-sided diffuse ``bitmap`` looked up per pixel at the mesh's UVs, repeat-wrapped, bilinear)
    and one shape with the remaining faces in their vertex colours."""
    shapes: dict[str, Any] = {}
    covered = np.zeros(len(mesh.faces), bool)
    for k, texture in enumerate(mesh.textures):
        (f0, f1), (v0, v1) = texture.faces, texture.vertices
        covered[f0:f1] = True
        bsdf = mi.load_dict({"type": "twosided", "bsdf": {"type": "diffuse", "reflectance": {
            "type": "bitmap", "bitmap": mi.Bitmap(np.ascontiguousarray(texture.image)), "raw": True,
            "filter_type": "bilinear", "wrap_mode": "repeat"}}})
        props = mi.Properties()
        props["bsdf"] = bsdf
        shape = mi.Mesh(f"textured_{k}", v1 - v0, f1 - f0, has_vertex_texcoords=True, props=props)
        params = mi.traverse(shape)
        uv = np.array(texture.uv, np.float32)
        uv[:, 1] = 1.0 - uv[:, 1]  # OpenGL v up -> Mitsuba's texture rows, top first
        params["vertex_positions"] = type(params["vertex_positions"])(np.ravel(mesh.vertices[v0:v1]))
        params["vertex_texcoords"] = type(params["vertex_texcoords"])(uv.ravel())
        params["faces"] = type(params["faces"])(np.ravel(mesh.faces[f0:f1] - v0).astype(np.uint32))
        params.update()
        shapes[f"textured_{k}"] = shape
    if not covered.all():
        rest = PreparedMesh(vertices=mesh.vertices, faces=mesh.faces[~covered], colors=mesh.colors,
                            loc=mesh.loc, scale=mesh.scale, source=mesh.source)
        shape = create_mesh(mi, rest)
        _set_buffers(mi.traverse(shape), rest, prefix="")
        shapes[MESH_KEY] = shape
    scene_dict: dict[str, Any] = {"type": "scene", **shapes}
    if template is not None:
        scene_dict["environment"] = emitter_dict(mi, template)
    return mi.load_dict(scene_dict)


def set_mesh(params: Any, mesh: PreparedMesh) -> None:
    """Replace the object's buffers in a scene's ``params`` (from ``mi.traverse``) and update it.

    JIT variants accept buffers of any size; scalar variants only of the current size (their
    ``SceneParameters`` cannot compare arrays of different sizes), see :func:`can_resize`.
    """
    _set_buffers(params, mesh, prefix=f"{MESH_KEY}.")


def _set_buffers(params: Any, mesh: PreparedMesh, prefix: str) -> None:
    """Vertices, faces and vertex colours of ``mesh`` into the shape ``params`` hold under ``prefix``."""
    buffers = {
        "vertex_positions": np.ascontiguousarray(mesh.vertices, np.float32),
        "faces": np.ascontiguousarray(mesh.faces, np.uint32),
        "vertex_color": np.ascontiguousarray(mesh.colors, np.float32),
    }
    for name, array in buffers.items():
        key = f"{prefix}{name}"
        params[key] = type(params[key])(array.ravel())  # the variant's own buffer type
    params.update()


def can_resize(mi: ModuleType) -> bool:
    """Whether :func:`set_mesh` can swap in a mesh of another size (JIT variants) or not (scalar)."""
    return not mi.variant().startswith("scalar")


def sensor_dict(
    width: int, height: int, fov_deg: float, spp: int, pixel_centres: bool, near_clip: float, far_clip: float,
    pixel_filter: str = "box",
) -> dict[str, Any]:
    """A Mitsuba perspective sensor dict (pose set later through ``mi.traverse``).

    ``pixel_centres``: one un-jittered sample at each pixel centre with a box filter (the AOV
    pass); otherwise ``spp`` random samples with the ``pixel_filter`` reconstruction filter ("box"
    or "gaussian", Mitsuba's default; colour pass).
    """
    film: dict[str, Any] = {"type": "hdrfilm", "width": width, "height": height, "pixel_format": "rgba"}
    if pixel_centres:
        film["rfilter"] = {"type": "box"}
        sampler = {"type": "stratified", "sample_count": 1, "jitter": False}
    else:
        film["rfilter"] = {"type": pixel_filter}
        sampler = {"type": "independent", "sample_count": spp}
    return {
        "type": "perspective", "fov": fov_deg, "fov_axis": "x", "near_clip": near_clip,
        "far_clip": far_clip, "film": film, "sampler": sampler,
    }
