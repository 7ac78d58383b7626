"""Stage 10b: trunk points that stand out from the stem are the bases of the branches leaving it.

The paper takes every point within 5 cm of the trunk cylinder as trunk, and so does stage 7: the
cylinder has to reach that far to hold a stem that is not quite round or straight. Where a scaffold
leaves the stem, its first centimetres lie inside that shell and are labelled trunk, and so are the
branch clusters folded into the trunk as stubs. On the held-out synthetic trees 2.8 % of the scored
points were leading-branch points labelled trunk, the largest single loss of point accuracy after
the branch numbering; half of them lie more than 1-3 cm outside the radius of their trunk slice,
where 99 % of the true trunk points lie within 1.6-2.5 cm of it.

So a trunk point further than ``margin`` outside the stem's radius at its nearest trunk slice
(measured across the trunk axis) takes the label of the nearest leading-branch point within
``reach``. The stem's radius there is the smallest fitted radius of that slice and the slices next
to it: a scaffold leaving within a slice widens that slice's fitted circle by a centimetre or more,
and its base points would hide inside it (on the synthetic trees, half of the leading-branch points
still labelled trunk lay 1-3 cm outside the true bark). Only the labels change; the point still
counts for its trunk node (``n_points``, the trunk diameters).

The stem's tube also runs on past the crown base: the stem tracking stops only where the scaffolds
have clearly left (on the synthetic trees it ended 10-16 cm above the true top on most trees and
up to 41 cm above where an occlusion hole hid the last scaffold's departure), and the slices up
there are the bases of the last scaffolds. The graph already says so: the trunk ends at its highest
junction, and the slices above it are folded into that node (:mod:`treeskel.stages.finish`).
:func:`relabel_above_top` makes the labels agree with it: a trunk point more than ``margin`` above
the top junction, along the trunk axis, takes the label of the nearest leading-branch point.

Examples
--------
>>> import numpy as np
>>> axis = np.array([0.0, 0.0, 1.0])
>>> centres, radii = np.array([[0, 0, 0.5]]), np.array([0.1])
>>> xyz = np.array([[0.1, 0, 0.5], [0.14, 0, 0.5], [0.3, 0, 0.5]])  # bark, a branch base, the branch
>>> labels = np.array([2, 2, 11])
>>> relabel_branch_bases(xyz, labels, centres, radii, axis, margin=0.02, reach=0.2).tolist()
[2, 11, 11]
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import minimum_filter1d
from scipy.spatial import cKDTree

from treeskel import labels as L


def relabel_branch_bases(
    xyz: np.ndarray,
    labels: np.ndarray,
    centres: np.ndarray,
    radii: np.ndarray,
    axis: np.ndarray,
    *,
    margin: float,
    reach: float,
) -> np.ndarray:
    """Labels with the trunk points outside the stem given to the leading branch beside them.

    Parameters
    ----------
    xyz : ndarray of shape (m, 3)
        Points, levelled frame, m.
    labels : ndarray of shape (m,)
        :mod:`treeskel.labels` codes; trunk points are ``L.TRUNK``.
    centres, radii : ndarray of shape (t, 3) and (t,)
        Trunk slice centres and fitted radii, bottom to top.
    axis : ndarray of shape (3,)
        Unit direction of the trunk axis.
    margin : float
        Trunk points more than this outside the stem's radius at their slice (the smallest of its
        radius and its neighbours') are relabelled, m; 0 keeps all.
    reach : float
        Only to a leading-branch point at most this far away, m.

    Returns
    -------
    ndarray of shape (m,)
        A new label array.
    """
    out = np.asarray(labels).copy()
    trunk = np.flatnonzero(out == L.TRUNK)
    branch = np.flatnonzero(out >= L.LEADING_BASE)
    if margin <= 0 or len(trunk) == 0 or len(branch) == 0 or len(centres) == 0:
        return out
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    _, s = cKDTree(centres).query(xyz[trunk])
    rel = xyz[trunk] - centres[s]
    across = np.linalg.norm(rel - (rel @ axis)[:, None] * axis, axis=1)
    stem = minimum_filter1d(np.asarray(radii, float), size=3, mode="nearest")
    return _take_nearest_branch(xyz, out, trunk[across - stem[s] > margin], branch, reach)


def _take_nearest_branch(xyz, out, points, branch, reach) -> np.ndarray:
    """``out`` with each of ``points`` given the label of its nearest ``branch`` point within ``reach``."""
    if len(points) == 0:
        return out
    d, j = cKDTree(xyz[branch]).query(xyz[points], distance_upper_bound=reach)
    hit = np.isfinite(d)
    out[points[hit]] = out[branch[j[hit]]]
    return out


def relabel_above_top(
    xyz: np.ndarray,
    labels: np.ndarray,
    point: np.ndarray,
    axis: np.ndarray,
    top: float,
    *,
    margin: float,
    reach: float,
) -> np.ndarray:
    """Labels with the trunk points above the stem's top junction given to the leading branch beside them.

    Parameters
    ----------
    xyz : ndarray of shape (m, 3)
        Points, levelled frame, m.
    labels : ndarray of shape (m,)
        :mod:`treeskel.labels` codes.
    point, axis : ndarray of shape (3,)
        A point on the trunk axis and its unit direction (up).
    top : float
        Height of the top junction along the axis, from ``point``, m.
    margin : float
        Trunk points more than this above ``top`` are relabelled, m.
    reach : float
        Only to a leading-branch point at most this far away, m.

    Examples
    --------
    >>> import numpy as np
    >>> xyz = np.array([[0.0, 0, 1.0], [0.0, 0, 1.2], [0.1, 0, 1.3]])
    >>> relabel_above_top(xyz, np.array([2, 2, 12]), np.zeros(3), np.array([0, 0, 1.0]), 1.1,
    ...                   margin=0.0, reach=0.5).tolist()
    [2, 12, 12]
    """
    out = np.asarray(labels).copy()
    trunk = np.flatnonzero(out == L.TRUNK)
    branch = np.flatnonzero(out >= L.LEADING_BASE)
    if len(trunk) == 0 or len(branch) == 0:
        return out
    height = (xyz[trunk] - np.asarray(point, float)) @ (np.asarray(axis, float) / np.linalg.norm(axis))
    return _take_nearest_branch(xyz, out, trunk[height > top + margin], branch, reach)


def stem_top_fork(parent: np.ndarray, in_tree: np.ndarray, trunk_chain: np.ndarray) -> int:
    """The highest trunk node where the stem still divides.

    The trunk chain ends at the highest junction; when that junction carries a single branch, the
    stem does not divide there: it runs on as that branch (a scaffold leaving in line with the stem,
    whose base the trunk's tube took in), and the stem's real top is the junction below.

    Examples
    --------
    >>> import numpy as np
    >>> # trunk 0-1-2-3: node 2 carries branch 4, the top node 3 only branch 5
    >>> stem_top_fork(np.array([-1, 0, 1, 2, 2, 3]), np.ones(6, bool), np.array([0, 1, 2, 3]))
    2
    """
    chain = np.asarray(trunk_chain)
    children = np.bincount(parent[in_tree & (parent >= 0)], minlength=len(parent))
    if children[chain[-1]] == 1:
        below = [int(v) for v in chain[:-1] if children[v] >= 2]  # a trunk node with a branch and the stem above
        if below:
            return below[-1]
    return int(chain[-1])
