"""Stage 9: the tree graph over trunk and branch nodes.

Nodes are the trunk slices (ids 0..t-1, bottom to top) and the branch clusters (ids t..). Two nodes
are adjacent when the minimum distance between their points is at most ``max_gap`` (paper: 30 mm).
A multi-source Dijkstra from all trunk nodes gives every reachable node the trunk node nearest by
graph distance and its parent on that shortest path, which is the paper's "one graph per trunk
node, overlapping nodes go to the nearest"; the trunk nodes are chained along z.

With ``edge_weight="centroid"`` the path length is measured between cluster centres instead of by
the (near-zero, for touching clusters) minimum point distance, so shortest paths follow the branches
instead of zig-zagging through touching clusters. With ``bridge_holes`` a second pass attaches the
components that are still disconnected (a hole in the cloud cut the branch) across gaps of up to
``bridge_max_gap``, smallest gaps first, preferring links along the component's own direction. With
``hole_reach``, branch ends that the paths reach the long way round, through a touch with another
branch, while a node reached by a much shorter route lies just across a hole, are linked to it
(:mod:`treeskel.stages.hole_links`), once before the bridging and once after it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree

from treeskel.params import GraphParams
from treeskel.stages.hole_links import leaf_hole_links

_EPS = 1e-9  # csgraph drops explicit zeros: touching clusters still need an edge


@dataclass(frozen=True)
class Adjacency:
    """Unordered node pairs (i < j) closer than the query gap and their minimum point distance."""

    i: np.ndarray
    j: np.ndarray
    distance: np.ndarray


@dataclass(frozen=True)
class NodeTree:
    """The rooted tree over nodes.

    Attributes
    ----------
    parent : ndarray of shape (n_nodes,), int64
        Parent node, -1 for the root and for nodes left out (not reached).
    reached : ndarray of shape (n_nodes,), bool
        Nodes that are part of the tree.
    bridges : int
        Number of links made across holes to pieces nothing reached.
    adjacency : Adjacency
        The node pairs within ``max_gap`` (trunk-trunk pairs excluded).
    hole_links : int
        Number of branch ends linked across a hole to cut a detour short (``hole_reach``).
    """

    parent: np.ndarray
    reached: np.ndarray
    bridges: int
    adjacency: Adjacency
    hole_links: int = 0


def min_distance_pairs(xyz: np.ndarray, node: np.ndarray, max_gap: float, chunk: int = 20_000) -> Adjacency:
    """Minimum point distance between every two nodes whose points come within ``max_gap``.

    Parameters
    ----------
    xyz : ndarray of shape (n, 3)
    node : ndarray of shape (n,), int64
        Node of each point.
    max_gap : float
    chunk : int
        Points per slab (bounds memory: about ``chunk * neighbours`` pairs at a time).

    Returns
    -------
    Adjacency

    Examples
    --------
    >>> import numpy as np
    >>> pts = np.array([[0, 0, 0], [0.01, 0, 0], [0.03, 0, 0], [1, 0, 0]], float)
    >>> a = min_distance_pairs(pts, np.array([0, 0, 1, 2]), 0.05)
    >>> a.i.tolist(), a.j.tolist(), a.distance.round(3).tolist()
    ([0], [1], [0.02])
    """
    n = len(xyz)
    n_nodes = int(node.max()) + 1 if n else 0
    if n == 0:
        return Adjacency(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))
    pts = xyz - xyz.mean(axis=0)
    # Slabs along x bound the memory of the pair list. A pair belongs to the slab whose core holds
    # its lower-x point; both points lie in that slab's core widened by max_gap.
    order = np.argsort(pts[:, 0], kind="stable")
    xs = pts[order, 0]
    keys, dists = [], []
    for a0 in range(0, n, chunk):
        a1 = min(a0 + chunk, n)
        lo, hi = xs[a0], xs[a1 - 1]
        e1 = np.searchsorted(xs, hi + max_gap, side="right")
        ext = order[a0:e1]
        pairs = cKDTree(pts[ext]).query_pairs(max_gap, output_type="ndarray")
        if len(pairs) == 0:
            continue
        p, q = ext[pairs[:, 0]], ext[pairs[:, 1]]
        ni, nj = node[p], node[q]
        cross = ni != nj
        p, q, ni, nj = p[cross], q[cross], ni[cross], nj[cross]
        low_x = np.minimum(pts[p, 0], pts[q, 0])
        mine = (low_x >= lo) & ((low_x < xs[a1]) if a1 < n else True)
        p, q, ni, nj = p[mine], q[mine], ni[mine], nj[mine]
        if len(p) == 0:
            continue
        dist = np.linalg.norm(pts[p] - pts[q], axis=1)
        key = np.minimum(ni, nj) * n_nodes + np.maximum(ni, nj)
        key, dist = _reduce_min(key, dist)
        keys.append(key)
        dists.append(dist)
    if not keys:
        return Adjacency(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))
    key, dist = _reduce_min(np.concatenate(keys), np.concatenate(dists))
    return Adjacency(key // n_nodes, key % n_nodes, dist)


def _reduce_min(key: np.ndarray, value: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Smallest value per distinct key (keys sorted)."""
    order = np.argsort(key)
    key, value = key[order], value[order]
    start = np.flatnonzero(np.concatenate([[True], key[1:] != key[:-1]]))
    return key[start], np.minimum.reduceat(value, start)


def _weights(adj: Adjacency, centres: np.ndarray, params: GraphParams, n_trunk: int = 0) -> np.ndarray:
    if params.edge_weight == "min_distance":
        return adj.distance + _EPS
    # The trunk is reached anywhere on its bark, not at its slice centre (ids below n_trunk are trunk slices).
    trunk_edge = adj.i < n_trunk
    # Squared centre distance: a path through an intermediate node is always cheaper than a jump over it
    # (a^2 + b^2 < (a + b)^2), so paths step from cluster to neighbouring cluster and no cluster is left
    # hanging beside the path as a false side branch. The squared gap makes a gap cost more than a touch,
    # weighted so that a path does not cut across from one branch to a neighbouring one it nearly touches.
    w = np.sum((centres[adj.i] - centres[adj.j]) ** 2, axis=1)
    w[trunk_edge] = 0.0
    return w + params.gap_weight * adj.distance**2 + _EPS



def _shortest_tree(n_nodes, i, j, w, n_trunk):
    g = coo_matrix((w, (i, j)), shape=(n_nodes, n_nodes)).tocsr()
    dist, pred, _ = dijkstra(g, directed=False, indices=np.arange(n_trunk), min_only=True, return_predecessors=True)
    parent = np.where(pred < 0, -1, pred).astype(np.int64)
    reached = np.isfinite(dist)
    return parent, reached, dist


def build_tree(
    xyz: np.ndarray,
    node: np.ndarray,
    centres: np.ndarray,
    n_trunk: int,
    params: GraphParams | None = None,
) -> NodeTree:
    """Rooted tree over trunk and branch nodes.

    Parameters
    ----------
    xyz : ndarray of shape (n, 3)
        Points of the trunk and branch nodes, levelled frame.
    node : ndarray of shape (n,), int64
        Node of each point: trunk slices are 0..n_trunk-1 (bottom to top), branch clusters follow.
    centres : ndarray of shape (n_nodes, 3)
    n_trunk : int
        Number of trunk nodes (>= 1).
    params : GraphParams

    Returns
    -------
    NodeTree
        Trunk node s > 0 has parent s - 1; node 0 is the root.

    Examples
    --------
    >>> import numpy as np
    >>> x = np.linspace(0, 0.3, 61)
    >>> pts = np.column_stack([x, np.zeros(61), np.zeros(61)])
    >>> node = np.minimum((x / 0.1).astype(int), 2)
    >>> centres = np.array([[0.05, 0, 0], [0.15, 0, 0], [0.25, 0, 0]])
    >>> build_tree(pts, node, centres, 1).parent.tolist()
    [-1, 0, 1]
    """
    params = params or GraphParams()
    n_nodes = len(centres)
    adj = min_distance_pairs(xyz, node, params.max_gap)
    # Trunk nodes are chained separately; a trunk-trunk edge would let paths run up the trunk.
    branch_edge = adj.j >= n_trunk
    adj = Adjacency(adj.i[branch_edge], adj.j[branch_edge], adj.distance[branch_edge])
    edges = (adj.i, adj.j, _weights(adj, centres, params, n_trunk))
    parent, reached, _ = _shortest_tree(n_nodes, *edges, n_trunk)
    n_links = 0
    if params.hole_reach > 0:
        edges, parent, reached, n_links = _link_holes(edges, parent, reached, centres, n_trunk, params)

    n_bridges = 0
    if params.bridge_holes and not reached.all():
        bi, bj, bd = _bridge(xyz, node, centres, parent, reached, adj, params)
        n_bridges = len(bi)
        if n_bridges:
            edges = _with_gaps(edges, bi, bj, bd, centres, params, n_trunk)
            parent, reached, _ = _shortest_tree(n_nodes, *edges, n_trunk)
            if params.hole_reach > 0:  # the bridged pieces have ends of their own
                edges, parent, reached, more = _link_holes(edges, parent, reached, centres, n_trunk, params)
                n_links += more
    parent[:n_trunk] = np.arange(-1, n_trunk - 1)
    reached[:n_trunk] = True
    return NodeTree(parent=parent, reached=reached, bridges=n_bridges, adjacency=adj, hole_links=n_links)


def _with_gaps(edges, i, j, gap, centres, params: GraphParams, n_trunk):
    """The edge list with links across holes added; a link costs its gap twice (once as a gap, once more)."""
    w = _weights(Adjacency(i, j, gap), centres, params, n_trunk) + gap**2
    return tuple(np.concatenate([a, b]) for a, b in zip(edges, (i, j, w), strict=True))


def _link_holes(edges, parent, reached, centres, n_trunk, params: GraphParams):
    """Edges, tree and count after linking the ends that make a detour (:mod:`treeskel.stages.hole_links`)."""
    i, j, gap = leaf_hole_links(parent, reached, centres, n_trunk, reach=params.hole_reach,
                                min_detour=params.hole_min_detour)
    if len(i) == 0:
        return edges, parent, reached, 0
    edges = _with_gaps(edges, i, j, gap, centres, params, n_trunk)
    parent, reached, _ = _shortest_tree(len(centres), *edges, n_trunk)
    return edges, parent, reached, len(i)


def _component_axes(xyz, comp_of_point, n_comp):
    """Principal direction and linearity of each component's points (vectorised covariances)."""
    cnt = np.bincount(comp_of_point, minlength=n_comp).astype(float)
    safe = np.maximum(cnt, 1)
    mean = np.column_stack([np.bincount(comp_of_point, xyz[:, d], n_comp) for d in range(3)]) / safe[:, None]
    rel = xyz - mean[comp_of_point]
    cov = np.empty((n_comp, 3, 3))
    for a in range(3):
        for b in range(a, 3):
            cov[:, a, b] = cov[:, b, a] = np.bincount(comp_of_point, rel[:, a] * rel[:, b], n_comp) / safe
    val, vec = np.linalg.eigh(cov)
    axis = vec[:, :, 2]
    lin = np.where(val[:, 2] > 0, (val[:, 2] - val[:, 1]) / np.maximum(val[:, 2], 1e-18), 0.0)
    return axis, lin


def _end_probes(xyz, point_comp, todo, axis, lin, level):
    """Both end points of every elongated fragment and a probe point half a level ahead of each, along its axis."""
    comp = point_comp[todo]
    proj = (xyz[todo] * axis[comp]).sum(axis=1)
    ends, probes = [], []
    for sign in (1.0, -1.0):
        order = np.lexsort((-sign * proj, comp))  # per component, its extreme point along +-axis first
        first = np.ones(len(order), bool)
        first[1:] = comp[order[1:]] != comp[order[:-1]]
        idx = order[first]
        idx = idx[lin[comp[idx]] >= 0.5]
        ends.append(todo[idx])
        probes.append(xyz[todo[idx]] + sign * axis[comp[idx]] * (level / 2))
    return np.concatenate(ends), np.vstack(probes) if probes else np.zeros((0, 3))


def _bridge(xyz, node, centres, parent, reached, adj, params: GraphParams):
    """Links across holes: for every still-unreached component, the best link into the reached tree.

    Gap levels grow from ``max_gap`` to ``bridge_max_gap``; at each level every component whose best
    link is within the level is attached (then it counts as reached for the others), so components
    are attached smallest gaps first and a chain of fragments is followed fragment by fragment.
    """
    n_nodes = len(centres)
    # Components of the unreached nodes under the max_gap adjacency.
    keep = ~reached[adj.i] & ~reached[adj.j]
    g = coo_matrix((np.ones(keep.sum()), (adj.i[keep], adj.j[keep])), shape=(n_nodes, n_nodes))
    _, raw = connected_components(g, directed=False)
    comp_ids, renum = np.unique(raw[~reached], return_inverse=True)
    comp_of_node = np.full(n_nodes, -1, np.int64)
    comp_of_node[~reached] = renum
    n_comp = len(comp_ids)
    if n_comp == 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0)

    point_comp = comp_of_node[node]
    un = point_comp >= 0
    axis, lin = _component_axes(xyz[un], point_comp[un], n_comp)

    # Direction of the reached tree at each node: from its parent's centre to its own.
    node_dir = np.zeros((n_nodes, 3))
    has_parent = parent >= 0
    node_dir[has_parent] = centres[has_parent] - centres[parent[has_parent]]
    norm = np.linalg.norm(node_dir, axis=1)
    node_dir[norm > 0] /= norm[norm > 0, None]

    attached = reached.copy()
    comp_done = np.zeros(n_comp, bool)
    bi, bj, bd = [], [], []
    levels = list(np.geomspace(params.max_gap * 1.5, params.bridge_max_gap, 6))
    # Last, a large piece of crown cut off by a big occlusion (a stem hidden behind foliage) is
    # linked at any gap up to bridge_large_gap: leaving it out would lose a whole branch.
    comp_points = np.bincount(point_comp[un], minlength=n_comp)
    large = comp_points >= params.bridge_large_fraction * len(xyz)
    if params.bridge_large_gap > params.bridge_max_gap and large.any():
        levels.append(params.bridge_large_gap)
    for li, level in enumerate(levels):
        only_large = li == len(levels) - 1 and level == params.bridge_large_gap and level > params.bridge_max_gap
        while True:
            tree_pts = np.nonzero(attached[node])[0]
            eligible = ~comp_done & (large if only_large else True)
            todo = np.nonzero(un & eligible[np.maximum(point_comp, 0)])[0]
            if len(todo) == 0 or len(tree_pts) == 0:
                break
            reached_tree = cKDTree(xyz[tree_pts])
            dist, near = reached_tree.query(xyz[todo], distance_upper_bound=level)
            ok = np.isfinite(dist)
            p, q = todo[ok], tree_pts[near[ok]]
            # The nearest reached point of a fragment is often a neighbouring branch beside it; also
            # look ahead of each end of the fragment, along its axis, where the branch it continues is.
            ends, probes = _end_probes(xyz, point_comp, todo, axis, lin, level)
            if len(ends):
                pd, pn = reached_tree.query(probes, distance_upper_bound=level / 2)
                hit = np.isfinite(pd)
                p = np.concatenate([p, ends[hit]])
                q = np.concatenate([q, tree_pts[pn[hit]]])
            if len(p) == 0:
                break
            dd = np.linalg.norm(xyz[p] - xyz[q], axis=1)
            keep = dd <= level
            p, q, dd = p[keep], q[keep], dd[keep]
            if len(p) == 0:
                break
            link = xyz[p] - xyz[q]
            link /= np.maximum(np.linalg.norm(link, axis=1), 1e-12)[:, None]
            c = point_comp[p]
            along_comp = np.abs((link * axis[c]).sum(axis=1))
            along_tree = np.abs((link * node_dir[node[q]]).sum(axis=1))
            wgt = params.bridge_direction_weight
            cost = dd * (1 + wgt * lin[c] * (1 - along_comp) + 0.5 * wgt * (1 - along_tree))
            # Levels apply to the cost, so a link along the fragment's direction at a larger gap beats a
            # sideways link to a neighbouring branch at a smaller one.
            order = np.lexsort((cost, c))
            first = np.ones(len(order), bool)
            first[1:] = c[order[1:]] != c[order[:-1]]
            best = order[first]
            best = best[cost[best] <= level]
            if len(best) == 0:
                break
            for b in best:
                comp_done[c[b]] = True
                attached[comp_of_node == c[b]] = True
                bi.append(node[q[b]])
                bj.append(node[p[b]])
                bd.append(dd[b])
    return np.asarray(bi, np.int64), np.asarray(bj, np.int64), np.asarray(bd, float)
