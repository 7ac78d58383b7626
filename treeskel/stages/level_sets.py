"""Stage 8, alternative: branch nodes as slices of equal geodesic distance from the trunk.

k-means cuts the branch points into blobs that ignore where a branch forks: near a fork one blob
holds the parent and the bases of both children, and blobs of two close branches touch, so the
graph over them forks too far out or jumps between branches. Here every branch point gets its
distance from the trunk *along the points* (Dijkstra over a neighbour graph that links points at
most ``level_link`` apart), the distances are cut into bins ``level_width`` wide, and each
connected piece of one bin is a node. A slice follows the branch across its whole girth, so its
centre is on the axis, and where a branch divides the slice falls apart into one piece per child:
the fork appears where the children separate, by construction (Verroust & Lazarus, 2000; Xu et
al., 2007).

Pieces the trunk cannot reach (a hole cut the branch off) get distances from their own point
nearest to the reached points, continued from there, so they are sliced the same way and the
graph's hole bridging attaches them.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import cKDTree

from treeskel.params import NodeParams


def neighbour_graph(xyz: np.ndarray, link: float, k: int) -> coo_matrix:
    """Symmetric sparse graph joining every point to its ``k`` nearest neighbours within ``link``, weighted by distance."""
    n = len(xyz)
    d, j = cKDTree(xyz).query(xyz, k=min(k + 1, n), distance_upper_bound=link)
    i = np.repeat(np.arange(n), d.shape[1]).reshape(d.shape)
    keep = np.isfinite(d) & (j != i)
    # csgraph drops explicit zeros: coincident points still need their link.
    w = np.maximum(d[keep], 1e-9)
    return coo_matrix((w, (i[keep], j[keep])), shape=(n, n))


def geodesic_distance(graph: coo_matrix, sources: np.ndarray) -> np.ndarray:
    """Distance along ``graph`` from the nearest of ``sources`` (inf where none is reachable)."""
    if len(sources) == 0:
        return np.full(graph.shape[0], np.inf)
    return dijkstra(graph.tocsr(), directed=False, indices=sources, min_only=True)


#: Search radii of :func:`_nearest_reached`, m; pieces still without a point within the last are bounded approximately.
_GAP_LEVELS = (0.05, 0.2)


def _nearest_reached(tree: cKDTree, pts: np.ndarray, comp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each point's distance to, and index of, its nearest point in ``tree``, exact for every point as
    near as the nearest of its piece ``comp``; the others may get ``inf`` (index ``tree.n``).

    Only each piece's nearest point is used. An unbounded search from points far from every tree
    point is slow (40 k points of pieces cut off by holes took 1.2 s at 2M input points), so the
    search grows: pieces with a point within a radius are done at that radius, and only the rest are
    searched again wider. The far rest first get an approximate distance (within twice the true
    one), which bounds each piece's minimum, and only points that may reach it are searched exactly,
    within that bound. Each piece's minimum and the points attaining it are an unbounded search's.
    """
    gap = np.full(len(pts), np.inf)
    near = np.full(len(pts), tree.n, np.int64)
    todo = np.arange(len(pts))
    n_comp = int(comp.max()) + 1 if len(comp) else 0
    for radius in _GAP_LEVELS:
        if len(todo) == 0:
            return gap, near
        gap[todo], near[todo] = tree.query(pts[todo], distance_upper_bound=radius)
        found = np.zeros(n_comp, bool)
        found[comp[todo][np.isfinite(gap[todo])]] = True
        todo = todo[~found[comp[todo]]]
    approx, _ = tree.query(pts[todo], eps=1.0)  # at most twice the true distance
    bound = np.full(n_comp, np.inf)
    np.minimum.at(bound, comp[todo], approx)
    could = approx / 2 <= bound[comp[todo]]  # the true distance is at least half the approximate one
    for c in np.unique(comp[todo]):
        cand = todo[could & (comp[todo] == c)]
        gap[cand], near[cand] = tree.query(pts[cand], distance_upper_bound=bound[c] * (1 + 1e-9) + 1e-12)
    return gap, near


def _continue_cut_off(xyz: np.ndarray, graph: coo_matrix, dist: np.ndarray, start: np.ndarray) -> np.ndarray:
    """Distances for the points no source reaches: each cut-off piece measured from its point nearest
    to the reached points, starting at that reached point's distance plus the gap."""
    dist = dist.copy()
    lost = ~np.isfinite(dist)
    if not lost.any():
        return dist
    idx = np.nonzero(lost)[0]
    sub = graph.tocsr()[idx][:, idx]
    _, comp = connected_components(sub, directed=False)
    reached = np.nonzero(~lost & start)[0]
    if len(reached):
        gap, near = _nearest_reached(cKDTree(xyz[reached]), xyz[idx], comp)
    else:
        gap = xyz[idx, 2] - xyz[idx, 2].min()  # nothing reached at all: measure from each piece's lowest point
    order = np.lexsort((gap, comp))
    first = order[np.r_[True, comp[order][1:] != comp[order][:-1]]]
    local = geodesic_distance(sub, first)
    offset = np.empty(comp.max() + 1)
    # each piece starts at its nearest point's reached neighbour's distance plus the gap (exact there)
    offset[comp[first]] = dist[reached[near[first]]] + gap[first] if len(reached) else 0.0
    dist[idx] = local + offset[comp]
    return dist


def level_set_clusters(xyz: np.ndarray, roots: np.ndarray, params: NodeParams, spacing: float = 0.0):
    """Cluster branch points into geodesic slices (see module docstring).

    Parameters
    ----------
    xyz : ndarray of shape (n, 3)
        Major-branch points that are not trunk, levelled frame.
    roots : ndarray of shape (m, 3)
        Trunk points: distances are measured from them.
    params : NodeParams
    spacing : float
        Median point spacing; the link grows to three spacings in clouds sparser than ``level_link / 3``.

    Returns
    -------
    labels : ndarray of shape (n,), int64
        Slice piece of each point, numbered from 0.
    distance : ndarray of shape (n,)
        Geodesic distance of each point from the trunk, m.

    Examples
    --------
    >>> import numpy as np
    >>> x = np.linspace(0.0, 0.3, 301)          # a 30 cm branch leaving a trunk point at x = 0
    >>> pts = np.column_stack([x[1:], np.zeros(300), np.zeros(300)])
    >>> labels, d = level_set_clusters(pts, np.zeros((1, 3)), NodeParams())
    >>> int(labels.max()) + 1, round(float(d.max()), 3)
    (10, 0.3)
    """
    n = len(xyz)
    if n == 0:
        return np.zeros(0, np.int64), np.zeros(0)
    link = max(params.level_link, 3 * spacing)
    pts = np.vstack([xyz, roots])
    graph = neighbour_graph(pts, link, params.level_neighbours)
    is_branch = np.r_[np.ones(n, bool), np.zeros(len(roots), bool)]
    dist = geodesic_distance(graph, np.arange(n, len(pts)))
    dist = _continue_cut_off(pts, graph, dist, ~is_branch | np.isfinite(dist))[:n]

    level = np.floor(dist / params.level_width).astype(np.int64)
    g = graph.tocoo()
    same = (g.row < n) & (g.col < n)
    r, c = g.row[same], g.col[same]
    same = level[r] == level[c]
    pieces = connected_components(coo_matrix((np.ones(same.sum()), (r[same], c[same])), shape=(n, n)),
                                  directed=False)[1]
    size = np.bincount(pieces)
    big = size[pieces] >= params.level_min_points
    if big.any() and not big.all():
        # A few points on their own are noise or a sliver of a ragged slice edge: they join the nearest piece.
        _, near = cKDTree(xyz[big]).query(xyz[~big])
        pieces = pieces.copy()
        pieces[~big] = pieces[big][near]
    pieces = np.unique(pieces, return_inverse=True)[1].astype(np.int64)
    return _join_split_rings(xyz, pieces, level, r, c, link), dist


def _centres_and_extents(xyz, pieces, k):
    cnt = np.bincount(pieces, minlength=k).astype(float)
    centre = np.column_stack([np.bincount(pieces, xyz[:, d], k) for d in range(3)]) / cnt[:, None]
    sq = np.bincount(pieces, ((xyz - centre[pieces]) ** 2).sum(axis=1), k) / cnt
    return centre, np.sqrt(sq)


def _join_split_rings(xyz, pieces, level, r, c, link, rounds: int = 50):
    """Merge pieces of one slice that lead into the same piece of the next slice.

    A hole across a branch splits its slices into strands that join again where the hole ends; in
    a tree a piece has one parent piece, so two pieces of one slice sharing a child are strands of
    one branch, unless their centres are further apart than their girths allow (two branches that
    touch further out). Merging cascades towards the trunk until every piece has one parent.
    """
    for _ in range(rounds):
        k = int(pieces.max()) + 1
        piece_level = np.full(k, np.iinfo(np.int64).max)
        np.minimum.at(piece_level, pieces, level)
        pr, pc = pieces[r], pieces[c]
        step = piece_level[pc] - piece_level[pr]
        pairs = np.unique(np.r_[np.column_stack([pc, pr])[step == 1], np.column_stack([pr, pc])[step == -1]], axis=0)
        if len(pairs) == 0:
            break
        order = np.argsort(pairs[:, 0], kind="stable")
        pairs = pairs[order]
        first = np.r_[True, pairs[1:, 0] != pairs[:-1, 0]]
        # Each child's first parent against every other parent of it.
        head = pairs[np.maximum.accumulate(np.where(first, np.arange(len(pairs)), 0)), 1]
        a, b = head[~first], pairs[~first, 1]
        if len(a) == 0:
            break
        centre, extent = _centres_and_extents(xyz, pieces, k)
        close = np.linalg.norm(centre[a] - centre[b], axis=1) <= extent[a] + extent[b] + link
        if not close.any():
            break
        a, b = a[close], b[close]
        merged = connected_components(coo_matrix((np.ones(len(a)), (a, b)), shape=(k, k)), directed=False)[1]
        new = np.unique(merged, return_inverse=True)[1]
        if new.max() + 1 == k:
            break
        pieces = new[pieces]
    return np.unique(pieces, return_inverse=True)[1].astype(np.int64)
