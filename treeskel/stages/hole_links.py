"""Stage 9a: a branch end beside a short hole is linked across it when that saves a long detour.

A hole in the scan a few centimetres long (an occluded stretch, or bark the forest called minor) cuts
a branch in two. Where the outer piece touches a neighbouring branch, the shortest paths from the
trunk reach it through that touch, not across the hole (the hole bridging only links pieces that
nothing reaches), and it hangs from the neighbour: its points are labelled with the neighbour's
leading branch and its lowest stretch hangs back toward its own base. Most often the hole lies at a
fork, where the piece's lowest end sits beside the other arm, not ahead of it, so the tests of
:mod:`treeskel.stages.contacts`, which want two tips heading at each other, do not see it.

The sign is in the route: the piece's lowest end, a leaf of the tree, lies within ``reach`` of a
node the tree reaches by a much shorter route. An end whose route to the trunk is at least
``min_detour`` and :data:`ROUTE_RATIO` times the gap longer than through its nearest such node is
given a link to that node, weighted as a hole bridge of that gap, and the shortest paths are taken
again: the piece now comes from its own base where that is shorter, and stays where it was where
the touch is still the shorter way. Two branches that merely pass close (a lateral's end beside the
base of another) gain little route from a link and are left alone.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from treeskel.stages.leading import branch_leaves, depth_order

#: The route an end saves must be at least this many times the gap it is linked across: a link
#: across 10 cm pays only for a detour of 40 cm or more.
ROUTE_RATIO = 4.0


def route_lengths(parent: np.ndarray, reached: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Path length from the root to each reached node along the tree (NaN where not reached).

    >>> import numpy as np
    >>> route_lengths(np.array([-1, 0, 1, -1]), np.array([True, True, True, False]),
    ...               np.array([[0, 0, 0], [0.3, 0, 0], [0.3, 0.4, 0], [9, 9, 9]], float)).tolist()
    [0.0, 0.3, 0.7, nan]
    """
    out = np.full(len(parent), np.nan)
    for v in depth_order(parent, reached):
        p = parent[v]
        out[v] = 0.0 if p < 0 else out[p] + float(np.linalg.norm(centres[v] - centres[p]))
    return out


def leaf_hole_links(
    parent: np.ndarray,
    reached: np.ndarray,
    centres: np.ndarray,
    n_trunk: int,
    *,
    reach: float,
    min_detour: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Links from branch ends to the nearest node whose route makes theirs a long detour.

    Parameters
    ----------
    parent : ndarray of shape (n,), int64
        The shortest-path tree; trunk nodes ``0..n_trunk-1`` may have -1 (they are chained here).
    reached : ndarray of shape (n,), bool
    centres : ndarray of shape (n, 3)
    n_trunk : int
    reach : float
        Largest gap between node centres linked, m.
    min_detour : float
        Shortest route saved, m.

    Returns
    -------
    i, j, gap : ndarray
        Node pairs (i < j) and their centre distance, one per end linked.

    Examples
    --------
    A branch 1-2 from trunk node 0 stops at a hole; its part beyond, 5-6, is reached the long way
    round, through branch 3-4 that touches its far end. End 5 is 10 cm from 2 and 2.6 m from it
    along the tree:

    >>> import numpy as np
    >>> centres = np.array([[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0],
    ...                     [0, 0, 1.0], [0.6, 0, 1.0], [0.3, 0, 0], [0.6, 0, 0.1]])
    >>> parent = np.array([-1, 0, 1, 0, 3, 6, 4])
    >>> i, j, gap = leaf_hole_links(parent, np.ones(7, bool), centres, 1, reach=0.15, min_detour=1.0)
    >>> i.tolist(), j.tolist(), gap.round(2).tolist()
    ([2], [5], [0.1])
    """
    n = len(parent)
    tree_parent = parent.copy()
    tree_parent[:n_trunk] = np.arange(-1, n_trunk - 1)
    route = route_lengths(tree_parent, reached, centres)
    ends = np.flatnonzero(branch_leaves(tree_parent, reached, np.arange(n) < n_trunk))
    links: dict[tuple[int, int], float] = {}
    if len(ends) == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)
    nodes = cKDTree(centres)
    for v, near in zip(ends, nodes.query_ball_point(centres[ends], reach), strict=True):
        best, best_gap = -1, np.inf
        for k in near:
            if k == v or not reached[k]:
                continue
            gap = float(np.linalg.norm(centres[k] - centres[v]))
            saved = route[v] - route[k]
            if saved - gap >= min_detour and saved >= ROUTE_RATIO * gap and gap < best_gap:
                best, best_gap = k, gap
        if best >= 0:
            links[(min(v, best), max(v, best))] = best_gap
    pairs = sorted(links)
    return (np.array([p[0] for p in pairs], np.int64), np.array([p[1] for p in pairs], np.int64),
            np.array([links[p] for p in pairs], float))
