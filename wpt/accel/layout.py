"""What the host build (:mod:`wpt.accel.build`, :mod:`wpt.accel.bvh_binned`) and the Warp
traversal (:mod:`wpt.accel.traverse`) agree on: the binary BVH record, its leaf encoding, the
convexity classes and the traversal's stack size."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LEAF_SIZE = 4
#: traversal stack entries (wpt.accel.traverse); :func:`build` checks the need (:func:`stack_need`)
STACK = 64
MAX_DEPTH = 40  # past this depth a node becomes a leaf as soon as it fits one (<= 7 triangles)

#: how a mesh lies relative to its own face planes (see :func:`wpt.accel.build.convexity`)
CONVEX_NONE, CONVEX_OUT, CONVEX_IN, CONVEX_FLAT = 0, 1, -1, 2


@dataclass
class Blas:
    lo0: np.ndarray  # (n, 3) child-0 box of each inner node
    hi0: np.ndarray
    lo1: np.ndarray
    hi1: np.ndarray
    child: np.ndarray  # (n, 2) int: >= 0 inner node; < 0 leaf: -1 - (first << 3 | count)
    tri_order: np.ndarray  # (m,) triangle index (into this mesh's faces) in leaf order


def _leaf_ref(first: int, count: int) -> int:
    return -1 - ((first << 3) | count)
