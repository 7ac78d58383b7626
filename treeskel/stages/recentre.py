"""Branch nodes moved onto the branch axis by a circle fit to each node's cross-section.

A node is the mean of its cluster's bark points, which lies on the axis only when the bark was seen
all the way round. A cloud with holes, or one scanned from one side, sees part of the circumference,
and the mean drifts towards the seen side: on synthetic trees with a hole rate of 0.5 the nodes lay
a median 0.38 radii off the true axis, one in ten over 0.9 radii (on the bark). The fork and
junction placement fits lines through these nodes (:mod:`treeskel.stages.finish`), so a centimetre
off the axis on a scaffold tilts an arm's line and moves its fork by several centimetres.

:func:`recentre_nodes` fits a robust circle (:func:`treeskel.geometry.circle.fit_circle`) to each
chain node's points in the plane normal to the local axis (the line through the nodes about
``span`` up and down the chain) and moves the node to the circle's centre in that plane when the
fit covers enough of the circumference to pin the centre. Forks, branch ends and trunk slices stay
where they are: a fork's points belong to two or more branches, an end's to a cap, and the trunk
slices have their own circles.
"""

from __future__ import annotations

import numpy as np

from treeskel.geometry.circle import fit_circle, plane_basis
from treeskel.geometry.radius import points_by_node
from treeskel.stages.leading import children_lists

#: A fitted centre further than this many fitted radii from the node's mean is a fit to something
#: else than the branch's own bark (a neighbouring shoot, a piece of the next branch).
MAX_SHIFT_RADII = 1.5
#: Fewer points than this in a node make no circle worth trusting.
MIN_POINTS = 12


def _local_axis(v: int, centres: np.ndarray, parent: np.ndarray, kids: list[list[int]], span: float) -> np.ndarray | None:
    """Unit direction of the chain through v, from the nodes about ``span`` up and down it."""
    up, d = v, 0.0
    while d < span and parent[up] >= 0:
        d += float(np.linalg.norm(centres[parent[up]] - centres[up]))
        up = int(parent[up])
    down, d = v, 0.0
    while d < span and len(kids[down]) == 1:
        d += float(np.linalg.norm(centres[kids[down][0]] - centres[down]))
        down = kids[down][0]
    axis = centres[down] - centres[up]
    norm = float(np.linalg.norm(axis))
    return axis / norm if norm > 1e-9 else None


def recentre_nodes(
    centres: np.ndarray,
    xyz: np.ndarray,
    node_of_point: np.ndarray,
    parent: np.ndarray,
    reached: np.ndarray,
    n_trunk: int,
    *,
    span: float = 0.1,
    min_coverage_deg: float = 90.0,
) -> tuple[np.ndarray, int]:
    """Move each branch chain node to the centre of the circle fitted to its points.

    Parameters
    ----------
    centres : ndarray of shape (n, 3)
        Node positions: trunk slices ``0..n_trunk-1``, then branch clusters.
    xyz : ndarray of shape (m, 3)
        Points, levelled frame.
    node_of_point : ndarray of shape (m,)
        Node of each point, -1 for none.
    parent, reached : ndarray of shape (n,)
        The node tree (parent -1 at a root) and the nodes in it.
    n_trunk : int
        Number of trunk slices.
    span : float
        The local axis of a node runs through the chain nodes about this far up and down from it, m.
    min_coverage_deg : float
        A fit whose inliers cover less of the circumference than this leaves the node where it is
        (an arc narrower than about 90 degrees does not pin its centre).

    Returns
    -------
    centres : ndarray of shape (n, 3)
        A copy, with the chain nodes that had a trustworthy fit moved (within the plane normal to
        their axis, so a node keeps its place along the branch).
    moved : int
        How many nodes moved.

    Examples
    --------
    A branch along x whose bark is seen from above only: the node means sit above the axis.

    >>> rng = np.random.default_rng(0)
    >>> t = rng.uniform(0, np.pi, 3000); x = rng.uniform(0, 0.3, 3000)
    >>> bark = np.c_[x, 0.04 * np.cos(t), 0.04 * np.sin(t)]
    >>> node = np.minimum((x / 0.05).astype(int), 5)
    >>> means = np.array([bark[node == k].mean(axis=0) for k in range(6)])
    >>> parent, reached = np.arange(-1, 5), np.ones(6, bool)
    >>> out, moved = recentre_nodes(means, bark, node, parent, reached, 0)
    >>> round(float(means[2, 2]), 3), round(float(out[2, 2]), 3), moved
    (0.025, 0.0, 4)
    """
    centres = np.asarray(centres, float)
    out = centres.copy()
    n = len(centres)
    kids = children_lists(parent, reached)
    pts, bounds = points_by_node(np.asarray(xyz, float), node_of_point, n)
    moved = 0
    for v in range(n_trunk, n):
        if not reached[v] or parent[v] < 0 or len(kids[v]) != 1:
            continue
        p = pts[bounds[v] : bounds[v + 1]]
        if len(p) < MIN_POINTS:
            continue
        axis = _local_axis(v, centres, parent, kids, span)
        if axis is None:
            continue
        basis = plane_basis(axis)
        fit = fit_circle((p - centres[v]) @ basis.T, seed=v)
        if fit is None or fit.coverage_deg < min_coverage_deg:
            continue
        if np.linalg.norm(fit.centre) > MAX_SHIFT_RADII * fit.radius:
            continue
        out[v] = centres[v] + fit.centre @ basis
        moved += 1
    return out, moved
