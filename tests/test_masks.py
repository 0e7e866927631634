"""Issue 41, "Masks from the images": soft masks derived from the images (render/inverse/masks.py).

Known answers: a synthetic box-filtered composite of known coverage; our own renders (the exact
pixel-centre masks the renderer stores, and the true coverage of the same colour pass, its alpha).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import binary_erosion, distance_transform_edt

from core.errors import InputError
from helpers_refine import procedural
from render.images import MaskKeying
from render.inverse.masks import MaskConfig, border_background, coverage_from_background, derive_mask
from render.meshes import srgb_to_linear

SIZE = 64


def iou(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a > 0.5, b > 0.5
    return float((a & b).sum() / max((a | b).sum(), 1))


def srgb(linear: np.ndarray) -> np.ndarray:
    """Linear values to sRGB in [0, 1], through 8 bits (what a PNG stores)."""
    from render.renderer import linear_to_srgb8

    return linear_to_srgb8(linear).astype(np.float32) / 255.0


def disc_coverage(size: int = SIZE, radius: float = 18.0, samples: int = 8) -> np.ndarray:
    """(size, size) exact-ish area coverage of a disc (samples² sub-pixel samples per pixel)."""
    offsets = (np.arange(samples) + 0.5) / samples
    y, x = np.mgrid[0:size, 0:size].astype(np.float64)
    inside = np.zeros((size, size))
    for dy in offsets:
        for dx in offsets:
            inside += np.hypot(x + dx - size / 2, y + dy - size / 2) < radius
    return inside / samples**2


def composite(coverage: np.ndarray, colour, background) -> np.ndarray:
    """The box-filtered image of an object of (linear) ``colour`` over ``background`` (sRGB), sRGB 8-bit."""
    back = srgb_to_linear(np.asarray(background, np.float64))
    linear = coverage[..., None] * np.asarray(colour) + (1 - coverage[..., None]) * back
    return srgb(linear)


# ---------------------------------------------------------------------------------------------
# Known answers on synthetic composites
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("colour", [(0.05, 0.05, 0.05), (0.6, 0.1, 0.05), (0.1, 0.5, 0.9)])
def test_coverage_of_a_box_filtered_disc_is_its_area_fraction(colour):
    truth = disc_coverage()
    image = composite(truth, colour, (1.0, 1.0, 1.0))
    derived = derive_mask(image, None, np.ones(3)).coverage
    edge = (truth > 0.05) & (truth < 0.95)
    assert edge.sum() > 50
    assert np.abs(derived - truth)[edge].mean() < 0.05  # 8-bit rounding only
    assert (derived[truth >= 1.0] == 1.0).all() and (derived[truth <= 0.0] == 0.0).all()
    # soft: the edge pixels are strictly between 0 and 1, not thresholded
    mid = (truth > 0.2) & (truth < 0.8)
    assert ((derived[mid] > 0) & (derived[mid] < 1)).mean() > 0.9


def test_alpha_is_the_coverage_and_wins_over_a_background():
    truth = disc_coverage()
    image = composite(truth, (0.2, 0.3, 0.4), (1, 1, 1))
    derived = derive_mask(image, truth.astype(np.float32), np.ones(3))
    assert derived.source == "alpha" and derived.background is None
    assert np.array_equal(derived.coverage, truth.astype(np.float32))


def test_the_border_gives_the_background_of_a_photo():
    truth = disc_coverage()
    grey = (0.35, 0.55, 0.45)
    image = composite(truth, (0.8, 0.2, 0.1), grey)
    noisy = np.clip(image + np.random.default_rng(0).normal(0, 0.01, image.shape), 0, 1).astype(np.float32)
    derived = derive_mask(noisy, None, None)
    assert derived.source == "border"
    assert np.abs(derived.background - np.asarray(grey)).max() < 0.01
    assert iou(derived.coverage, truth) > 0.97
    colour, noise = border_background(noisy)
    assert 0.005 < noise < 0.02  # the added noise (sigma 0.01), measured robustly


def test_a_background_that_is_not_uniform_is_one_line_saying_what_to_pass():
    ramp = np.repeat(np.linspace(0, 1, SIZE, dtype=np.float32)[None, :, None], SIZE, axis=0).repeat(3, axis=2)
    with pytest.raises(InputError) as caught:
        derive_mask(ramp, None, None, where="photo.png")
    message = str(caught.value)
    assert "\n" not in message and "photo.png" in message
    for needed in ("--masks", "alpha", "--mask-background R,G,B"):
        assert needed in message


def test_bad_settings_are_refused():
    with pytest.raises(InputError, match="border_fraction"):
        MaskConfig(border_fraction=0.2)


def test_an_image_of_only_background_has_no_object():
    image = np.ones((16, 16, 3), np.float32)
    assert not coverage_from_background(image, np.ones(3)).any()


# ---------------------------------------------------------------------------------------------
# Our renders: procedural objects at 64², studio light on white
# ---------------------------------------------------------------------------------------------


def render(category: str, seed: int, views: int = 4):
    """(images (N, H, W, 3) sRGB, exact pixel-centre masks (N, H, W), true coverage (N, H, W)) of a
    procedural object rendered as ``dataset make`` does (r2n2 views, 16 spp, box filter, studio)."""
    from render.renderer import view_seed

    renderer = _renderer(views)
    result = renderer.render(procedural(category, seed), seed=seed)
    alpha = np.stack([renderer.colour_pass(result.K[k], result.T[k], view_seed(seed, k))[..., 3]
                      for k in range(len(result.K))])  # the same samples: the true box-filtered coverage
    return result.rgb.astype(np.float32) / 255.0, result.mask, np.clip(alpha, 0, 1)


_RENDERERS: dict = {}


def _renderer(views: int):
    from render.renderer import RenderConfig, Renderer
    from render.viewpoints import ViewpointConfig

    if views not in _RENDERERS:
        _RENDERERS[views] = Renderer(RenderConfig(width=SIZE, height=SIZE, spp=16,
                                                  views=ViewpointConfig(kind="r2n2", count=views)))
    return _RENDERERS[views]


@pytest.mark.parametrize("category,seed", [("car", 0), ("sofa", 1), ("telephone", 0)])
def test_derived_masks_match_the_exact_masks_of_our_renders(category, seed):
    images, exact, _ = render(category, seed)
    derived = [derive_mask(image, None, np.ones(3)).coverage for image in images]
    assert np.mean([iou(d, e) for d, e in zip(derived, exact)]) >= 0.98, category


@pytest.mark.parametrize("category,seed,bound", [("chair", 0, 0.96), ("bench", 0, 0.96), ("lamp", 1, 0.96), ("cabinet", 1, 0.93)])
def test_thin_and_bright_parts_follow_the_true_coverage(category, seed, bound):
    """Thin parts (chair legs, lamp stems) are a pixel wide at 64²: coverage > 0.5 and a pixel-centre
    hit differ there even for the exact coverage, so the derived masks are held to the true coverage
    of the same render, and must beat the fixed-tolerance keying of --mask-background. The cabinet's
    top face is clipped to white under the studio light (bright faces): its pixels that are exactly
    the background cannot be told apart from it near the face's far edge, hence its lower bound."""
    images, exact, alpha = render(category, seed)
    derived = [derive_mask(image, None, np.ones(3)).coverage for image in images]
    keyed = [MaskKeying((1.0, 1.0, 1.0)).mask(image) for image in images]
    ours = np.mean([iou(d, a) for d, a in zip(derived, alpha)])
    assert ours >= bound, (category, ours)
    ours, theirs = (np.mean([iou(m, e) for m, e in zip(masks, exact)]) for masks in (derived, keyed))
    assert ours >= theirs - 0.01, (category, ours, theirs)


def test_render_edges_are_soft_interior_one_background_zero():
    images, exact, alpha = render("car", 0, views=2)
    for image, mask, truth in zip(images, exact, alpha):
        coverage = derive_mask(image, None, np.ones(3)).coverage
        assert (coverage[binary_erosion(mask, iterations=2)] == 1).all()
        assert (coverage[distance_transform_edt(~mask) > 2] == 0).all()
        edge = (truth > 0.25) & (truth < 0.75)
        assert ((coverage[edge] > 0) & (coverage[edge] < 1)).mean() > 0.5
        assert np.abs(coverage - truth)[edge].mean() < 0.2
