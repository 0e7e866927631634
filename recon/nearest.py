"""Exact nearest neighbours among surface samples, for the metrics' 100k x 100k queries.

A KD-tree's pruning bound is the distance to a node's axis-aligned box. For points sampled on a
surface that box is loose by about its own size wherever the surface is tilted to the axes, and
on a poor prediction (a blob around the object, a small blob far from most of it) thousands of
samples lie within that slack of each query: pykdtree and scipy then compare each query with
thousands of points. Here the leaves (:data:`LEAF_SIZE` consecutive points in Morton order) also
keep an *oriented* bound: their best-fit plane, the extent of their points along its normal and
their radius within it. A query facing a patch of surface is then bounded to within the patch's
thickness, and only the few leaves that can hold its nearest point are searched.

The answers are exact: distances are ``sqrt((dx² + dy²) + dz²)`` in float64, bit for bit those
of scipy's ``cKDTree`` and pykdtree (checked in ``tests/test_metrics.py``); of points at exactly
the same distance (duplicates) the first met is returned. Bounds are shrunk by a relative 1e-9
before pruning, so rounding never prunes a leaf that holds the nearest point.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from core.checks import check_shape
from render.groundtruth import spatial_order

#: Points per leaf (consecutive in Morton order).
LEAF_SIZE = 32
#: Relative shrink of every lower bound before it prunes (rounding of the bounds' arithmetic).
BOUND_SLACK = 1e-9


@dataclass(frozen=True)
class SurfaceTree:
    """Reference points (M, 3) sorted in Morton order, with per-leaf and per-node bounds."""

    points: np.ndarray
    """(M, 3) float64 reference points in Morton order."""
    index: np.ndarray
    """(M,) int64: ``points[i]`` is the caller's point ``index[i]``."""
    box_lo: np.ndarray
    """(2 * L, 3) lower corners of the nodes' boxes; node 1 is the root, node k's children 2k, 2k + 1,
    the leaves are nodes L..2L-1 (L a power of two; missing leaves have empty boxes, +inf / -inf)."""
    box_hi: np.ndarray
    """(2 * L, 3) upper corners."""
    centre: np.ndarray
    """(L, 3) leaf centroids."""
    normal: np.ndarray
    """(L, 3) unit normals of the leaves' best-fit planes."""
    slab: np.ndarray
    """(L, 2) min and max of ``normal · (p - centre)`` over a leaf's points."""
    radius: np.ndarray
    """(L,) largest distance of a leaf's points from ``centre`` within the plane."""
    leaves: int
    """L: number of leaf slots (a power of two)."""


def surface_tree(reference: np.ndarray) -> SurfaceTree:
    """The :class:`SurfaceTree` of reference points (M, 3), M >= 1."""
    reference = check_shape("reference", np.asarray(reference), "M 3")
    if len(reference) == 0:
        raise ValueError("surface_tree needs at least one reference point")
    index = spatial_order(reference)
    points = np.ascontiguousarray(reference[index], dtype=np.float64)
    m = len(points)
    used = -(-m // LEAF_SIZE)
    leaves = 1 << max(0, int(used - 1).bit_length())
    # the last leaf is filled up with copies of the last point (bounds stay those of real points;
    # the search never reads past point m - 1)
    groups = np.concatenate([points, np.repeat(points[-1:], used * LEAF_SIZE - m, axis=0)]).reshape(used, LEAF_SIZE, 3)
    lo, hi, centre = groups.min(axis=1), groups.max(axis=1), groups.mean(axis=1)
    offsets = groups - centre[:, None, :]
    normal = np.linalg.eigh(np.einsum("lpi,lpj->lij", offsets, offsets))[1][:, :, 0]  # the direction of least spread
    along = np.einsum("lpi,li->lp", offsets, normal)
    slab = np.stack([along.min(axis=1), along.max(axis=1)], axis=1)
    in_plane = offsets - along[..., None] * normal[:, None, :]
    radius = np.sqrt((in_plane**2).sum(axis=2).max(axis=1))
    empty = leaves - used  # leaf slots past the points: empty boxes, never entered
    lo = np.concatenate([lo, np.full((empty, 3), np.inf)])
    hi = np.concatenate([hi, np.full((empty, 3), -np.inf)])
    centre = np.concatenate([centre, np.zeros((empty, 3))])
    normal = np.concatenate([normal, np.zeros((empty, 3))])
    slab = np.concatenate([slab, np.zeros((empty, 2))])
    radius = np.concatenate([radius, np.zeros(empty)])
    box_lo, box_hi = np.empty((2 * leaves, 3)), np.empty((2 * leaves, 3))
    box_lo[leaves:], box_hi[leaves:] = lo, hi
    for level in range(int(np.log2(leaves)) - 1, -1, -1):  # parents from their two children
        start = 1 << level
        nodes = np.arange(start, 2 * start)
        box_lo[nodes] = np.minimum(box_lo[2 * nodes], box_lo[2 * nodes + 1])
        box_hi[nodes] = np.maximum(box_hi[2 * nodes], box_hi[2 * nodes + 1])
    box_lo[0], box_hi[0] = np.inf, -np.inf
    return SurfaceTree(points, index.astype(np.int64), box_lo, box_hi, np.ascontiguousarray(centre),
                       np.ascontiguousarray(normal), np.ascontiguousarray(slab), radius, leaves)


def query(tree: SurfaceTree, query_points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Nearest reference point of each query point (N, 3) -> (distances (N,), indices (N,) into the
    caller's reference array). Queries run in Morton order; answers come back in the given order."""
    query_points = check_shape("query", np.asarray(query_points), "N 3")
    n = len(query_points)
    if n == 0:
        return np.zeros(0), np.zeros(0, dtype=np.int64)
    order = spatial_order(query_points)
    sorted_queries = np.ascontiguousarray(query_points[order], dtype=np.float64)
    d2, found = _query(sorted_queries, tree.points, tree.box_lo, tree.box_hi, tree.centre, tree.normal, tree.slab,
                       tree.radius, tree.leaves, len(tree.points), LEAF_SIZE, 1.0 - BOUND_SLACK)
    dist, idx = np.empty(n), np.empty(n, dtype=np.int64)
    dist[order], idx[order] = np.sqrt(d2), tree.index[found]
    return dist, idx


@numba.njit(cache=True, inline="always")
def _box_d2(q0, q1, q2, lo, hi):
    d0 = max(lo[0] - q0, q0 - hi[0], 0.0)
    d1 = max(lo[1] - q1, q1 - hi[1], 0.0)
    d2 = max(lo[2] - q2, q2 - hi[2], 0.0)
    return d0 * d0 + d1 * d1 + d2 * d2


@numba.njit(cache=True, parallel=True, fastmath=False)
def _query(queries, points, box_lo, box_hi, centre, normal, slab, radius, leaves, m, leaf_size, shrink):
    n = queries.shape[0]
    best_d2 = np.empty(n)
    best_i = np.empty(n, dtype=np.int64)
    depth = 2 * int(np.log2(leaves)) + 2
    chunk = 512
    for first in numba.prange((n + chunk - 1) // chunk):
        stack = np.empty(depth, dtype=np.int64)
        bounds = np.empty(depth)
        found = 0
        for j in range(first * chunk, min(n, (first + 1) * chunk)):
            q0, q1, q2 = queries[j, 0], queries[j, 1], queries[j, 2]
            # warm start: the previous query's nearest point (queries in Morton order are close)
            dx = q0 - points[found, 0]
            dy = q1 - points[found, 1]
            dz = q2 - points[found, 2]
            best = dx * dx + dy * dy + dz * dz
            stack[0] = 1
            bounds[0] = 0.0
            top = 1
            while top > 0:
                top -= 1
                node = stack[top]
                if bounds[top] * shrink >= best:
                    continue
                if node >= leaves:
                    leaf = node - leaves
                    c0, c1, c2 = q0 - centre[leaf, 0], q1 - centre[leaf, 1], q2 - centre[leaf, 2]
                    h = c0 * normal[leaf, 0] + c1 * normal[leaf, 1] + c2 * normal[leaf, 2]
                    dn = max(slab[leaf, 0] - h, h - slab[leaf, 1], 0.0)
                    w0 = c0 - h * normal[leaf, 0]  # the in-plane part, formed explicitly: no cancellation
                    w1 = c1 - h * normal[leaf, 1]
                    w2 = c2 - h * normal[leaf, 2]
                    par = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
                    dp = max(par - radius[leaf], 0.0)
                    if (dn * dn + dp * dp) * shrink >= best:
                        continue
                    for i in range(leaf * leaf_size, min((leaf + 1) * leaf_size, m)):
                        dx = q0 - points[i, 0]
                        dy = q1 - points[i, 1]
                        dz = q2 - points[i, 2]
                        d2 = dx * dx + dy * dy + dz * dz
                        if d2 < best:
                            best = d2
                            found = i
                    continue
                left, right = 2 * node, 2 * node + 1
                bl = _box_d2(q0, q1, q2, box_lo[left], box_hi[left])
                br = _box_d2(q0, q1, q2, box_lo[right], box_hi[right])
                if bl > br:  # the nearer child goes on top: searched first
                    left, right, bl, br = right, left, br, bl
                if br * shrink < best:
                    stack[top], bounds[top] = right, br
                    top += 1
                if bl * shrink < best:
                    stack[top], bounds[top] = left, bl
                    top += 1
            best_d2[j] = best
            best_i[j] = found
    return best_d2, best_i
