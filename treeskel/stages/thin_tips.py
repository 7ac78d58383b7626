"""Stage 9c: branch ends that run on into shoots are cut back to where the major wood ends.

A major branch does not stop: it thins into a shoot, and the major/minor forest decides where one
becomes the other point by point, voxel by voxel. Along the shoot its calls are mixed, so a few
major-labelled patches string the branch on past its real end (a tip too far out) or grow a short
side spur of shoot. Around such nodes most of the wood the scan saw was called minor; around real
branch wood nearly all of it is major. A node's *major share* is its own (major) points over those
plus the minor points within ``radius`` of them. From every tip, the nodes of the leaf chain are
cut while their share is under ``min_share``, up to ``max_length`` back and never past a fork or
into the trunk; their points become minor wood.

On the held-out synthetic trees the leaf nodes of the graph that lie on shoots (beyond the major
axes) have a median share of 0.51 and half of them are under 0.5; the leaf nodes on major wood
have a median of 0.79 and one in ten is under 0.5.

Examples
--------
>>> import numpy as np
>>> parent = np.array([-1, 0, 1, 2, 3])          # trunk node 0, a branch 1-2-3-4
>>> share = np.array([1.0, 1.0, 0.9, 0.3, 0.2])  # its last two nodes are mostly shoot
>>> centres = np.c_[np.arange(5) * 0.05, np.zeros(5), np.zeros(5)]
>>> thin_tips(parent, np.ones(5, bool), 1, share, centres, min_share=0.5, max_length=0.5).tolist()
[False, False, False, True, True]
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def major_share(
    graph_xyz: np.ndarray, graph_node: np.ndarray, minor_xyz: np.ndarray, n_nodes: int, radius: float
) -> np.ndarray:
    """Per node: its points over its points plus the minor points whose nearest graph point is its own.

    Parameters
    ----------
    graph_xyz : ndarray of shape (m, 3)
        The points that build nodes (major wood).
    graph_node : ndarray of shape (m,)
        Node of each of them.
    minor_xyz : ndarray of shape (k, 3)
        Points the branch forest called minor.
    n_nodes : int
    radius : float
        Minor points further than this from every graph point count for no node, m.

    Returns
    -------
    ndarray of shape (n_nodes,)
        1 for a node with no minor points near it (and for a node with no points).
    """
    own = np.bincount(graph_node, minlength=n_nodes).astype(float)
    near = np.zeros(n_nodes)
    if len(minor_xyz) and len(graph_xyz):
        d, j = cKDTree(graph_xyz).query(minor_xyz, distance_upper_bound=radius)
        hit = np.isfinite(d)
        near = np.bincount(graph_node[j[hit]], minlength=n_nodes).astype(float)
    total = own + near
    return np.divide(own, total, out=np.ones(n_nodes), where=total > 0)


def thin_tips(
    parent: np.ndarray,
    reached: np.ndarray,
    n_trunk: int,
    share: np.ndarray,
    centres: np.ndarray,
    *,
    min_share: float,
    max_length: float,
) -> np.ndarray:
    """Mask of the nodes cut from the ends of leaf chains (see module docstring).

    Parameters
    ----------
    parent, reached : ndarray of shape (n,)
        The node tree (trunk nodes are ``0 .. n_trunk-1``).
    n_trunk : int
    share : ndarray of shape (n,)
        :func:`major_share` of every node.
    centres : ndarray of shape (n, 3)
    min_share : float
        Cut nodes under this share; 0 cuts nothing.
    max_length : float
        Cut at most this far back from a tip, m.

    Returns
    -------
    ndarray of shape (n,), bool
    """
    n = len(parent)
    cut = np.zeros(n, bool)
    member = reached & (parent >= 0)
    n_children = np.bincount(parent[member], minlength=n)
    is_branch = np.arange(n) >= n_trunk
    if min_share <= 0:
        return cut
    for tip in np.flatnonzero(reached & is_branch & (n_children == 0)):
        v, walked = int(tip), 0.0
        while is_branch[v] and share[v] < min_share and n_children[v] == 0:
            p = int(parent[v])
            if p < 0 or not is_branch[p]:
                break  # the chain's base, hanging from the trunk, stays
            walked += float(np.linalg.norm(centres[v] - centres[p]))
            if walked > max_length:
                break
            cut[v] = True
            n_children[p] -= 1
            v = p
    return cut
