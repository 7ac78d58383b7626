"""Stage 10d: points standing off a branch's bark are not the branch.

Photogrammetry of thin wood seen against the sky leaves a fringe a few millimetres to a few
centimetres off the bark. With colour, the colour-noise forest removes most of it; without, the
branch forest calls it by its neighbourhood, which is the branch, so the fringe takes the branch's
label. The bark itself says where the branch ends: a circle fitted to a node's points in the plane
across the branch is its cross-section, and a point further than ``tolerance`` outside it (or
``_SCATTER_FACTOR`` robust standard deviations of the bark about the circle, where that is more: a
noisier scan) is off the bark. Such points are not the branch: where they touch minor wood (within ``_SHOOT_REACH`` of a
minor-branch point) they are the base of a shoot and become minor wood, otherwise noise.

Only nodes on a plain stretch of branch are read (one child, a branch or trunk parent): at a fork
the other arm's bark lies outside the first arm's circle. A fit is trusted only when it covers at
least ``_MIN_COVERAGE_DEG`` of the circumference with at least ``_MIN_POINTS`` inliers, and a node
whose own points would lose more than ``_MAX_SHARE`` loses none: more means the fit took the wrong
circle, or the node holds a second branch's bark (the base of a spur folded into it, or a slice
across both arms just past a fork). A second branch with fewer points than that share is still
taken for fringe; on the synthetic trees shares of 0.1, 0.15 and 0.3 scored the same.

Examples
--------
A 2 cm branch along x with a fringe 1.5-3 cm off its top side: the fringe is called noise.

>>> import numpy as np
>>> rng = np.random.default_rng(0)
>>> a = rng.uniform(0, 2 * np.pi, 400)
>>> x = rng.uniform(0.1, 0.2, 400)
>>> bark = np.c_[x, 0.02 * np.cos(a), 0.02 * np.sin(a)]
>>> fringe = np.c_[rng.uniform(0.1, 0.2, 20), np.zeros(20), rng.uniform(0.035, 0.05, 20)]
>>> pts = np.vstack([bark, fringe])
>>> nodes = np.array([[0.0, 0, 0], [0.15, 0, 0], [0.3, 0, 0]])
>>> off = off_bark(pts, np.full(len(pts), 1), nodes, np.array([-1, 0, 1]), np.array([True, False, False]),
...                np.ones(3, bool), tolerance=0.008)
>>> int(off[:400].sum()), int(off[400:].sum())
(0, 20)
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from treeskel import labels as L
from treeskel.geometry.circle import fit_circle, plane_basis
from treeskel.geometry.radius import points_by_node

_MIN_POINTS = 20
_MIN_COVERAGE_DEG = 180.0
_MAX_SHARE = 0.15
_SCATTER_FACTOR = 3.0  # off the bark: further out than this many times the bark's own scatter
_SHOOT_REACH = 0.01  # m: an off-bark point this close to minor wood is a shoot's base


def off_bark(
    xyz: np.ndarray,
    node_of_point: np.ndarray,
    node_xyz: np.ndarray,
    parent: np.ndarray,
    is_trunk: np.ndarray,
    in_tree: np.ndarray,
    *,
    tolerance: float,
    tested_node: np.ndarray | None = None,
) -> np.ndarray:
    """Mask of the points further than ``tolerance`` outside their node's fitted cross-section.

    Parameters
    ----------
    xyz : ndarray of shape (m, 3)
        Points (levelled frame).
    node_of_point : ndarray of shape (m,), int64
        Node of each point, -1 for none.
    node_xyz, parent, is_trunk, in_tree : ndarray of shape (n, ...)
        The final nodes.
    tolerance : float
        m; 0 marks nothing. Where the bark's own scatter about the fit is wider (a noisier scan), the
        threshold is ``_SCATTER_FACTOR`` times that scatter (a robust standard deviation) instead.
    tested_node : ndarray of shape (m,), int64, optional
        Points that build no node but are tested against one (the sparse halo, by the node of its
        nearest skeleton point), -1 elsewhere. They are not used in the fits.

    Returns
    -------
    ndarray of shape (m,), bool
    """
    off = np.zeros(len(xyz), bool)
    n = len(node_xyz)
    if tolerance <= 0 or n == 0:
        return off
    member = in_tree & (parent >= 0)
    n_children = np.bincount(parent[member], minlength=n)
    child = np.full(n, -1, np.int64)
    child[parent[member]] = np.flatnonzero(member)
    plain = member & ~is_trunk & (n_children == 1)
    # point indices grouped by node: node v's are order[bounds[v]:bounds[v + 1]]
    order, bounds = points_by_node(np.arange(len(xyz)), node_of_point, n)
    if tested_node is None:
        tested_node = np.full(len(xyz), -1, np.int64)
    t_order, t_bounds = points_by_node(np.arange(len(xyz)), tested_node, n)
    for v in np.flatnonzero(plain):
        mine = order[bounds[v] : bounds[v + 1]]
        if len(mine) < _MIN_POINTS:
            continue
        axis = node_xyz[child[v]] - node_xyz[parent[v]]
        norm = float(np.linalg.norm(axis))
        if norm < 1e-6:
            continue
        basis = plane_basis(axis / norm)
        uv = (xyz[mine] - node_xyz[v]) @ basis.T
        fit = fit_circle(uv, seed=int(v))
        if fit is None or fit.coverage_deg < _MIN_COVERAGE_DEG or fit.n_inliers < _MIN_POINTS:
            continue
        res = np.linalg.norm(uv - fit.centre, axis=1) - fit.radius
        scatter = 1.4826 * float(np.median(np.abs(res - np.median(res))))  # the bark's own noise, robustly
        limit = max(tolerance, _SCATTER_FACTOR * scatter)
        out = res > limit
        if out.mean() > _MAX_SHARE:
            continue
        off[mine[out]] = True
        extra = t_order[t_bounds[v] : t_bounds[v + 1]]
        if len(extra):
            e_uv = (xyz[extra] - node_xyz[v]) @ basis.T
            off[extra[np.linalg.norm(e_uv - fit.centre, axis=1) - fit.radius > limit]] = True
    return off


def relabel_off_bark(xyz: np.ndarray, labels: np.ndarray, off: np.ndarray) -> np.ndarray:
    """Labels with the leading-branch points of ``off`` made minor wood where minor wood touches them, else noise.

    Examples
    --------
    >>> import numpy as np
    >>> xyz = np.array([[0.0, 0, 0], [0.005, 0, 0], [0.5, 0, 0], [0.6, 0, 0]])
    >>> relabel_off_bark(xyz, np.array([3, 11, 11, 11]), np.array([False, True, True, False])).tolist()
    [3, 3, 1, 11]
    """
    out = labels.copy()
    where = np.flatnonzero(off & (labels >= L.LEADING_BASE))
    if len(where) == 0:
        return out
    out[where] = L.NOISE
    minor = np.flatnonzero(labels == L.MINOR)
    if len(minor):
        dist, _ = cKDTree(xyz[minor]).query(xyz[where], distance_upper_bound=_SHOOT_REACH)
        out[where[np.isfinite(dist)]] = L.MINOR
    return out
