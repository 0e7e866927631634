"""The r2n2 framing rule (docs/conventions.md, "Viewpoints"): distances relative to each object's
bounding-box diagonal, never nearer than the distance at which its bounding sphere fits."""

from __future__ import annotations


import numpy as np
import pytest

from render import cameras, shapes
from render.renderer import RenderConfig, Renderer, bounding_box_diagonal
from render.viewpoints import ViewpointConfig

SIZE = 48


def _config(framing: str, count: int = 6) -> RenderConfig:
    return RenderConfig(width=SIZE, height=SIZE, spp=1,
                        views=ViewpointConfig(kind="r2n2", count=count, r2n2_framing=framing))


def _corners(vertices: np.ndarray) -> np.ndarray:
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


@pytest.mark.parametrize("category", shapes.CATEGORIES)
def test_every_r2n2_view_keeps_the_bounding_box_in_the_image(category):
    renderer = Renderer(_config("object", count=200))
    for seed in range(4):
        prepared = renderer.prepare(shapes.generate(category, seed))
        views, sampler = renderer.sample_views(prepared, seed)
        assert sampler["object_diagonal"] == pytest.approx(bounding_box_diagonal(prepared.vertices))
        for T in views.T:
            uv, z = cameras.project(_corners(prepared.vertices), renderer.default_K, T)
            assert (z > 0).all()
            assert uv.min() >= -1e-6 and uv.max() <= SIZE + 1e-6, f"{category} seed {seed}: box leaves the image"


def test_fit_distance_known_answer():
    K = cameras.intrinsics_from_fov(90.0, 64, 64)  # half-angle 45 degrees to every edge
    assert cameras.fit_distance(K, (64, 64), 1.0) == pytest.approx(2 ** 0.5)
    off_centre = K.copy()
    off_centre[0, 2] = 16.0  # nearest edge now at atan(16 / 32)
    assert cameras.fit_distance(off_centre, (64, 64), 1.0) == pytest.approx(1 / np.sin(np.arctan(0.5)))
    off_centre[0, 2] = -1.0
    with pytest.raises(ValueError, match="principal point"):
        cameras.fit_distance(off_centre, (64, 64), 1.0)


def test_object_framing_grows_coverage_as_the_distance_ratio_predicts():
    """Same seeds, same directions: only the distance differs, so the mask area should scale with
    (d_fixed / d_object)^2 (pinhole, small object), and the median coverage grows by about 2x."""
    renderers = {f: Renderer(_config(f)) for f in ("object", "fixed")}
    coverage = {f: [] for f in renderers}
    predicted, measured = [], []
    for category in shapes.CATEGORIES:
        mesh = shapes.generate(category, 0)
        results = {f: r.render(mesh, seed=7) for f, r in renderers.items()}
        for f, result in results.items():
            coverage[f].extend(result.mask.mean(axis=(1, 2)))
        fixed, framed = results["fixed"], results["object"]
        np.testing.assert_allclose(framed.viewpoints.azimuth_deg, fixed.viewpoints.azimuth_deg)
        predicted.extend((fixed.viewpoints.distance / framed.viewpoints.distance) ** 2)
        measured.extend(framed.mask.mean(axis=(1, 2)) / np.maximum(fixed.mask.mean(axis=(1, 2)), 1e-9))
        assert framed.sampler["r2n2_framing"] == "object" and "object_diagonal" in framed.sampler
        assert fixed.sampler["r2n2_framing"] == "fixed"
    ratio = np.asarray(measured) / np.asarray(predicted)
    assert 0.8 < np.median(ratio) < 1.25, np.median(ratio)
    growth = np.median(coverage["object"]) / np.median(coverage["fixed"])
    assert growth > 1.6, growth
