"""One shape check for numpy arrays and torch tensors (kornia's ``KORNIA_CHECK_SHAPE`` is the model).

A shape is written as words separated by spaces, one per dimension::

    check_shape("K", K, "3 3")            # exactly (3, 3)
    check_shape("points", points, "N 3")  # any N, then 3
    check_shape("T", T, "* 3 4")          # any leading batch dimensions, then (3, 4)

* a number is that size;
* a name (``N``, ``H``, ``B``...) is any size; the same name twice in one shape, or in several
  checks sharing one ``sizes`` dict, must be the same size each time (``N`` views of ``K`` and
  ``T``);
* ``*`` (first word only) is any number of leading dimensions, none included.

The error names the array, the shape it must have (with the sizes its names are bound to) and
the shape it has: ``T must have shape (N=4, 3, 4), got (5, 3, 4)``.
"""

from __future__ import annotations

from typing import TypeVar

A = TypeVar("A")


def _parse(spec: str) -> tuple[bool, list[str]]:
    words = spec.split()
    batched = bool(words) and words[0] == "*"
    dims = words[1:] if batched else words
    if "*" in dims:
        raise ValueError(f"shape spec {spec!r}: '*' may only be the first word")
    return batched, dims


def _want(batched: bool, dims: list[str], sizes: dict[str, int]) -> str:
    shown = [f"{d}={sizes[d]}" if d in sizes else d for d in dims]
    return "(" + ", ".join((["..."] if batched else []) + shown) + ")"


def check_shape(name: str, array: A, spec: str, sizes: dict[str, int] | None = None,
                error: type[Exception] = ValueError) -> A:
    """``array`` (anything with ``.shape``) when its shape matches ``spec`` (module docstring), else
    ``error`` (ValueError; pass :class:`core.errors.InputError` for user input) naming ``name``,
    the wanted and the actual shape. ``sizes`` binds the named dimensions across calls: names
    already in it must match, new ones are added."""
    batched, dims = _parse(spec)
    shape = tuple(int(s) for s in getattr(array, "shape"))
    bound: dict[str, int] = {} if sizes is None else sizes
    before = dict(bound)
    fits = len(shape) >= len(dims) if batched else len(shape) == len(dims)
    if fits:
        tail = shape[len(shape) - len(dims):]
        for word, size in zip(dims, tail):
            if word.isdigit():
                fits = int(word) == size
            elif bound.setdefault(word, size) != size:
                fits = False
            if not fits:
                break
    if not fits:
        bound.clear()
        bound.update(before)  # a failed check binds nothing
        raise error(f"{name} must have shape {_want(batched, dims, before)}, got {shape}")
    return array

