"""Which input views an evaluation gives each model: viewpoint regimes, the shared seeded choice, camera noise.

Viewpoint regimes (``viewpoints``), chosen among an object's stored views:

* ``all``: any view;
* ``elevation:LO:HI``: views whose elevation (degrees above the xz-plane) lies in [LO, HI];
* ``within:DEG``: all chosen views within DEG degrees (angle between viewing directions from the
  origin) of the first one, a narrow baseline;
* ``elevation:LO:HI+within:DEG``: both, a narrow baseline inside an elevation band (the views
  within DEG of the first are sought among the band's only);
* any of these followed by ``+noise:DEG:FRACTION`` (e.g. ``all+noise:3:0.01``): the cameras given
  to the model (and to refinement) are perturbed, views 1.. by a rotation of DEG degrees about a
  random axis and a move of FRACTION × their distance (:func:`render.inverse.poses.perturb`); view 0 stays
  exact, as the reference frame of the user's cameras.

A noise regime is paired with its base regime: both the view choice and the noise's random axes
and directions are seeded by the base regime (``all`` for ``all+noise:3:0.01``), so ``all``,
``all+noise:1:0.01`` and ``all+noise:3:0.01`` give the same views, and the two noisy cells move
each camera about the same axis, by 1 and by 3 degrees. A difference between these cells is the
noise's, not another draw of views.
"""

from __future__ import annotations

import dataclasses
import zlib
from dataclasses import dataclass

import numpy as np

from core.errors import InputError
from render import cameras
from render.cameras import position_to_spherical
from render.inverse.poses import perturb


@dataclass(frozen=True)
class ViewpointRegime:
    kind: str
    """'all', 'elevation' or 'within'."""
    low: float = -90.0
    """Elevation range start (degrees), for 'elevation'."""
    high: float = 90.0
    """Elevation range end (degrees), for 'elevation'."""
    degrees: float = 0.0
    """Largest angle to the first view (degrees), for 'within' or an elevation band's '+within:DEG'
    modifier; 0: no such constraint."""
    noise_deg: float = 0.0
    """Camera rotation noise (degrees) of views 1.., from a '+noise:DEG:FRACTION' suffix."""
    noise_fraction: float = 0.0
    """Camera centre noise as a fraction of its distance to the origin, views 1.."""


NOISE_DRAWS = 2
"""How noise regimes draw views and noise, recorded in their cached evaluation stages: 1 seeded
both by the whole regime string (other views than the base regime's), 2 by the base regime."""


def base_regime(spec: str) -> str:
    """The regime without its camera noise: ``'all+noise:3:0.01'`` -> ``'all'``,
    ``'elevation:15:40+within:45+noise:1:0.01'`` -> ``'elevation:15:40+within:45'``."""
    return "+".join(part for part in spec.split("+") if not part.startswith("noise:"))


def parse_regime(spec: str) -> ViewpointRegime:
    """'all' | 'elevation:LO:HI' | 'within:DEG', optionally '+within:DEG' (after an elevation band)
    and '+noise:DEG:FRACTION' -> :class:`ViewpointRegime`."""
    base, *modifiers = spec.split("+")
    parts = base.split(":")
    regime = None
    try:
        if parts == ["all"]:
            regime = ViewpointRegime("all")
        if parts[0] == "elevation" and len(parts) == 3:
            low, high = float(parts[1]), float(parts[2])
            if low <= high:
                regime = ViewpointRegime("elevation", low=low, high=high)
        if parts[0] == "within" and len(parts) == 2 and float(parts[1]) > 0:
            regime = ViewpointRegime("within", degrees=float(parts[1]))
        if [m.split(":")[0] for m in modifiers] not in ([], ["within"], ["noise"], ["within", "noise"]):
            regime = None  # each modifier once, a narrow baseline before the noise
        for modifier in modifiers if regime is not None else ():
            kind, *values = modifier.split(":")
            if kind == "within" and regime.kind == "elevation" and len(values) == 1 and float(values[0]) > 0:
                regime = dataclasses.replace(regime, degrees=float(values[0]))
            elif kind == "noise" and len(values) == 2 and float(values[0]) >= 0 and 0 <= float(values[1]) < 1:
                regime = dataclasses.replace(regime, noise_deg=float(values[0]), noise_fraction=float(values[1]))
            else:
                regime = None
                break
    except ValueError:
        regime = None
    if regime is None:
        raise InputError(f"viewpoint regime {spec!r} is not 'all', 'elevation:LO:HI' (LO <= HI) or 'within:DEG', "
                         "optionally followed by '+within:DEG' (after an elevation band) and then "
                         "'+noise:DEG:FRACTION' (FRACTION in [0, 1))")
    return regime


def camera_noise(T: np.ndarray, regime: str, seed: int, key: str) -> np.ndarray:
    """The chosen views' extrinsics T (V, 3, 4) with the regime's camera noise (views 1..; view 0 exact)."""
    spec = parse_regime(regime)
    if spec.noise_deg == 0 and spec.noise_fraction == 0:
        return T
    # seeded by the base regime, not the noise level: every level moves a view about the same axis
    rng = np.random.default_rng([seed, zlib.crc32(key.encode()), len(T), zlib.crc32(base_regime(regime).encode()), 1])
    noisy = np.array(T, np.float64)
    for k in range(1, len(T)):
        noisy[k] = perturb(noisy[k], spec.noise_deg, spec.noise_fraction, rng)
    return noisy


def noise_seed(seed: int, key: str, count: int) -> int:
    """The seed of the depth noise on ``count`` views of the object ``key`` (``sil+depth-noisy``):
    seeded like the view choice, by the evaluation's ``seed`` and the object, never by the model, so
    every model's refinement sees the same noisy depth."""
    rng = np.random.default_rng([seed, zlib.crc32(key.encode()), count, 2])
    return int(rng.integers(2**31))


def view_directions(T: np.ndarray) -> np.ndarray:
    """Unit directions (V, 3) from the origin to the camera centres ``C = -R^T t`` of T (V, 3, 4)."""
    centres = cameras.camera_center(T)
    return centres / np.linalg.norm(centres, axis=1, keepdims=True)


def choose_views(T: np.ndarray, count: int, regime: str, seed: int, key: str) -> list[int]:
    """Seeded choice of ``count`` distinct views among the V stored ones (T (V, 3, 4)).

    The generator depends only on ``seed``, ``key`` (the object), ``count`` and the base regime
    (camera noise does not change the views), never on the model, so every run gets the same views.
    InputError when the object has too few views in the regime.
    """
    spec = parse_regime(regime)
    rng = np.random.default_rng([seed, zlib.crc32(key.encode()), count, zlib.crc32(base_regime(regime).encode())])
    directions = view_directions(T)
    candidates = np.arange(len(T))
    if spec.kind == "elevation":
        _, elevation, _ = position_to_spherical(directions)
        candidates = candidates[(elevation >= spec.low - 1e-6) & (elevation <= spec.high + 1e-6)]
    if spec.degrees > 0:  # a narrow baseline among the candidates (for 'within' they are all views)
        inside = directions[candidates]
        close = np.degrees(np.arccos(np.clip(inside @ inside.T, -1, 1))) <= spec.degrees + 1e-6
        anchors = np.flatnonzero(close.sum(axis=1) >= count)
        if len(anchors) == 0:
            raise InputError(f"no {count} views of regime {regime!r} lie within {spec.degrees:g} degrees of one of them", key)
        anchor = int(rng.choice(anchors))
        others = np.setdiff1d(np.flatnonzero(close[anchor]), [anchor])
        return [int(candidates[anchor])] + [int(candidates[v]) for v in rng.choice(others, size=count - 1, replace=False)]
    if len(candidates) < count:
        raise InputError(f"{count} views wanted in regime {regime!r}, the object has {len(candidates)}", key)
    return [int(v) for v in rng.choice(candidates, size=count, replace=False)]
