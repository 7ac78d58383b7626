"""Stage 9d: side branches the branch forest itself is unsure of are folded into minor wood.

The major/minor forest gives every voxel a probability of being major wood, and the points over
one half build nodes. Real branches are called with confidence: their points' mean probability is
high all along. A twig or a strand of sky fringe that the forest let through is called major only
just: its mean probability stays near one half. A *side branch* is the subtree hanging from a
fork other than the child carrying most points (the parent's continuation), and its *confidence*
is the mean major probability of all its points. Side branches under ``min_confidence`` times the
tree's *typical* confidence (the median probability of the branch points that build nodes) are cut
with everything they carry; their points become minor wood.

On the held-out synthetic trees (full pipeline, after :mod:`treeskel.stages.thin_tips`) the side
branches that lie off the true skeleton have a median confidence of 0.67 (nine in ten under
0.75); those on major wood a median of 0.94 (one in ten under 0.84); the typical confidence is
0.97-1.0. The threshold is relative because the forest is trained on synthetic trees: on the 17 real
clouds in the project's test data that give a skeleton its typical confidence is 0.51-0.95 (median
0.58), and a fixed 0.7 cut most of their branches (one tree from 155 segments to 11).

Examples
--------
>>> import numpy as np
>>> parent = np.array([-1, 0, 1, 2, 1, 4])        # trunk node 0; a branch 1-2-3 with a side branch 4-5
>>> points = np.array([100, 50, 50, 40, 10, 10])
>>> confidence = np.array([1.0, 0.95, 0.9, 0.9, 0.62, 0.66])
>>> unsure_branches(parent, np.ones(6, bool), 1, confidence, points, min_confidence=0.7).tolist()
[False, False, False, False, True, True]
>>> unsure_branches(parent, np.ones(6, bool), 1, confidence, points, min_confidence=0.7, typical=0.6).tolist()
[False, False, False, False, False, False]
"""

from __future__ import annotations

import numpy as np

from treeskel.stages.leading import children_lists, depth_order


def node_confidence(graph_node: np.ndarray, probability: np.ndarray, n_nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """Mean major probability and point count of every node (1 and 0 for a node without points)."""
    count = np.bincount(graph_node, minlength=n_nodes).astype(float)
    total = np.bincount(graph_node, weights=probability, minlength=n_nodes)
    return np.divide(total, count, out=np.ones(n_nodes), where=count > 0), count


def typical_confidence(probability: np.ndarray) -> float:
    """The median major probability of the points that build branch nodes (1 when there are none)."""
    return float(np.median(probability)) if len(probability) else 1.0


def unsure_branches(
    parent: np.ndarray,
    reached: np.ndarray,
    n_trunk: int,
    confidence: np.ndarray,
    points: np.ndarray,
    *,
    min_confidence: float,
    typical: float = 1.0,
) -> np.ndarray:
    """Mask of the nodes of side branches whose point-weighted confidence is under ``min_confidence * typical``.

    Parameters
    ----------
    parent, reached : ndarray of shape (n,)
        The node tree (trunk nodes are ``0 .. n_trunk-1``; trunk nodes are never cut).
    n_trunk : int
    confidence : ndarray of shape (n,)
        Mean major probability of each node's points (:func:`node_confidence`).
    points : ndarray of shape (n,)
        Points of each node: the weights of the mean.
    min_confidence : float
        Share of ``typical``; 0 cuts nothing.
    typical : float
        The tree's typical confidence (:func:`typical_confidence`).

    Returns
    -------
    ndarray of shape (n,), bool
    """
    n = len(parent)
    cut = np.zeros(n, bool)
    if min_confidence <= 0 or n == 0:
        return cut
    threshold = min_confidence * typical
    member = reached & (parent >= 0)
    member[member] &= reached[parent[member]]
    children = children_lists(parent, member)
    order = depth_order(parent, reached)
    weight = np.asarray(points, float).copy()
    mass = weight * np.asarray(confidence, float)
    for v in reversed(order):
        p = parent[v]
        if member[v]:
            weight[p] += weight[v]
            mass[p] += mass[v]
    for v in order:
        if cut[v] or len(children[v]) < 2:
            continue
        carrier = max(children[v], key=lambda c: (weight[c], -c))
        for c in children[v]:
            if c == carrier or c < n_trunk or weight[c] <= 0 or mass[c] >= threshold * weight[c]:
                continue
            stack = [c]
            while stack:
                u = stack.pop()
                cut[u] = True
                stack.extend(children[u])
    return cut
