"""The one shape check: what passes, what fails, and what the message says."""

import re

import numpy as np
import pytest
import torch

from core.checks import check_shape
from core.errors import InputError


@pytest.mark.parametrize("shape, spec", [
    ((3, 3), "3 3"), ((7, 3), "N 3"), ((0, 3), "N 3"), ((3, 4), "* 3 4"), ((2, 5, 3, 4), "* 3 4"),
    ((4, 4), "N N"), ((), ""),
])
def test_matching_shapes_pass_and_return_the_array(shape, spec):
    array = np.zeros(shape)
    assert check_shape("a", array, spec) is array


@pytest.mark.parametrize("shape, spec, want", [
    ((3, 4), "3 3", "(3, 3)"), ((7,), "N 3", "(N, 3)"), ((7, 3, 1), "N 3", "(N, 3)"), ((7, 2), "N 3", "(N, 3)"),
    ((4,), "* 3 4", "(..., 3, 4)"), ((2, 3, 3), "* 3 4", "(..., 3, 4)"), ((3, 4), "N N", "(N, N)"),
])
def test_other_shapes_fail_naming_the_array_and_both_shapes(shape, spec, want):
    with pytest.raises(ValueError, match=re.escape(f"points must have shape {want}, got {shape}")):
        check_shape("points", np.zeros(shape), spec)


def test_torch_tensors_and_the_error_type():
    check_shape("images", torch.zeros(2, 5, 3, 8, 8), "B V 3 H W")
    with pytest.raises(InputError, match=re.escape("vertices must have shape (V, 3), got (4, 2)")):
        check_shape("vertices", torch.zeros(4, 2), "V 3", error=InputError)


def test_shared_sizes_bind_names_across_checks():
    sizes: dict[str, int] = {}
    check_shape("K", np.zeros((4, 3, 3)), "N 3 3", sizes)
    check_shape("T", np.zeros((4, 3, 4)), "N 3 4", sizes)
    assert sizes == {"N": 4}
    with pytest.raises(ValueError, match=re.escape("masks must have shape (N=4, H, W), got (5, 8, 8)")):
        check_shape("masks", np.zeros((5, 8, 8)), "N H W", sizes)
    assert sizes == {"N": 4}  # the failed check bound nothing
    check_shape("masks", np.zeros((4, 8, 6)), "N H W", sizes)
    with pytest.raises(ValueError, match=re.escape("depth must have shape (N=4, H=8, W=6), got (4, 6, 8)")):
        check_shape("depth", np.zeros((4, 6, 8)), "N H W", sizes)


def test_a_star_after_the_first_word_is_a_bad_spec():
    with pytest.raises(ValueError, match="first word"):
        check_shape("a", np.zeros((3, 3)), "3 * 3")
