"""Stage 10b: trunk points that stand out from the stem are the bases of the branches leaving it.

The paper takes every point within 5 cm of the trunk cylinder as trunk, and so does stage 7: the
cylinder has to reach that far to hold a stem that is not quite round or straight. Where a scaffold
leaves the stem, its first centimetres lie inside that shell and are labelled trunk, and so are the
branch clusters folded into the trunk as stubs. On the held-out synthetic trees 2.8 % of the scored
points were leading-branch points labelled trunk, the largest single loss of point accuracy after
the branch numbering; half of them lie more than 1-3 cm outside the radius of their trunk slice,
where 99 % of the true trunk points lie within 1.6-2.5 cm of it.

So a trunk point further than ``margin`` outside the radius of its nearest trunk slice (measured
across the trunk axis) takes the label of the nearest leading-branch point within ``reach``. Only
the labels change; the point still counts for its trunk node (``n_points``, the trunk diameters).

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
        Trunk slice centres and radii.
    axis : ndarray of shape (3,)
        Unit direction of the trunk axis.
    margin : float
        Trunk points more than this outside their slice's radius are relabelled, m; 0 keeps all.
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
    outside = np.flatnonzero(across - radii[s] > margin)
    if len(outside) == 0:
        return out
    d, j = cKDTree(xyz[branch]).query(xyz[trunk[outside]], distance_upper_bound=reach)
    hit = np.isfinite(d)
    out[trunk[outside[hit]]] = out[branch[j[hit]]]
    return out
