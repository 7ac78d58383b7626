"""Stage 10c: a branch end that stops at a hole in the scan is moved halfway across the hole.

A major branch does not stop: it tapers on as thinner wood, and its major end is where it gets
thinner than the branch forest's threshold. Where a hole in the scan swallows the last centimetres
of the major wood, the skeleton's tip sits at the last major point seen, short of the real end,
and the thin wood it tapers into shows again beyond the hole. The real end lies somewhere in the
unseen stretch between the two; halfway is the estimate that is never further off than half the
hole. Where no thin wood is seen ahead (the branch ends there, or the hole goes on), the tip stays.

Ahead means within ``reach`` of the tip, in front of it along the branch's last ``_HEADING_LENGTH``
of axis (not counting the trunk), and inside a cone of half-width ``_CONE_WIDTH + _CONE_SLOPE *
distance`` around that heading: the thin wood a branch tapers into carries straight on from it; a
neighbouring shoot off to the side is not it. Wood the skeleton cut back from a branch end (minor
points too) lies right at the new end, so such an end moves by half a point spacing at most.

Examples
--------
A branch along x ends at x = 0.30 (tip node 2); a shoot goes on from x = 0.42. The tip moves
halfway across the 12 cm hole:

>>> import numpy as np
>>> xyz = np.array([[0.0, 0, 0], [0.2, 0, 0], [0.3, 0, 0]])
>>> parent = np.array([-1, 0, 1])
>>> shoot = np.column_stack([np.linspace(0.42, 0.6, 10), np.zeros(10), np.zeros(10)])
>>> tips_across_gaps(xyz, parent, np.array([False, True, True]), np.array([True, False, False]),
...                  shoot, reach=0.25)[2].round(3).tolist()
[0.36, 0.0, 0.0]
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from treeskel.stages.leading import branch_leaves

_HEADING_LENGTH = 0.10  # m of axis back from the tip that give its heading
_CONE_WIDTH = 0.03  # m: half-width of the look-ahead cone at the tip
_CONE_SLOPE = 0.1  # its widening per metre ahead


def _heading(v: int, xyz: np.ndarray, parent: np.ndarray, is_trunk: np.ndarray) -> np.ndarray | None:
    """Unit direction into tip ``v`` from the point ``_HEADING_LENGTH`` back along its path, or from
    the branch's trunk node when the branch is shorter."""
    walked, u = 0.0, v
    back = xyz[v]
    while parent[u] >= 0 and walked < _HEADING_LENGTH and not is_trunk[u]:
        p = int(parent[u])
        step = float(np.linalg.norm(xyz[p] - xyz[u]))
        if walked + step >= _HEADING_LENGTH and step > 0:
            back = xyz[u] + (xyz[p] - xyz[u]) * ((_HEADING_LENGTH - walked) / step)
            walked = _HEADING_LENGTH
            break
        walked += step
        u = p
        back = xyz[u]
    d = xyz[v] - back
    norm = float(np.linalg.norm(d))
    return None if norm < 1e-6 else d / norm


def tips_across_gaps(
    xyz: np.ndarray,
    parent: np.ndarray,
    in_tree: np.ndarray,
    is_trunk: np.ndarray,
    ahead_xyz: np.ndarray,
    *,
    reach: float,
) -> np.ndarray:
    """Node positions with every branch tip moved halfway to the first thin wood seen ahead of it.

    Parameters
    ----------
    xyz : ndarray of shape (n, 3)
        Node positions (levelled frame).
    parent : ndarray of shape (n,), int64
        Parent node, -1 for the root and nodes out of the tree.
    in_tree, is_trunk : ndarray of shape (n,), bool
    ahead_xyz : ndarray of shape (m, 3)
        Points of the wood the skeleton does not hold (minor-branch points), same frame.
    reach : float
        How far ahead of a tip the thin wood is looked for, m; 0 leaves every tip where it is.

    Returns
    -------
    ndarray of shape (n, 3)
        A copy of ``xyz`` with the tips that had thin wood ahead moved.
    """
    out = np.array(xyz, float, copy=True)
    if reach <= 0 or len(ahead_xyz) == 0:
        return out
    tips = np.flatnonzero(branch_leaves(parent, in_tree, is_trunk))
    if len(tips) == 0:
        return out
    ahead_xyz = np.asarray(ahead_xyz, float)
    near = cKDTree(ahead_xyz).query_ball_point(out[tips], reach)
    for v, idx in zip(tips, near, strict=True):
        if not idx:
            continue
        heading = _heading(int(v), out, parent, is_trunk)
        if heading is None:
            continue
        d = ahead_xyz[idx] - out[v]
        along = d @ heading
        across = np.linalg.norm(d - np.outer(along, heading), axis=1)
        seen = (along > 0) & (across < _CONE_WIDTH + _CONE_SLOPE * along)
        if seen.any():
            out[v] = out[v] + 0.5 * float(along[seen].min()) * heading
    return out
