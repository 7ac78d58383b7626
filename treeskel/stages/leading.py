"""Stage 10: leading branches (the subtrees on the trunk) and a label for every point.

Every branch node whose parent is a trunk node starts a subtree; each subtree is a leading branch.
A tiny subtree that touches a bigger leading branch is usually a piece of that branch which
happened to reach the trunk first through a neighbouring cluster, so (``merge_small_leading``) it
is re-hung from the nearest node of the bigger branch; a tiny subtree touching nothing else stays
a leading branch of its own (the paper's "small trunk branches"), unless it reaches less than
``min_length`` from its base: then it is bark of the trunk or the stub of a scaffold base inside the
trunk tube, and its nodes are folded into the trunk. Where the stem goes on above its last tube
slice and divides into scaffolds there, that piece of stem is trunk too (``split_share``), so the
last scaffolds are leading branches of their own instead of one. Ids are k = 1.. by size
(points), largest first, ties by azimuth of the base around the trunk.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # graph imports hole_links, which uses the tree helpers here
    from treeskel.stages.graph import Adjacency


@dataclass(frozen=True)
class LeadingBranches:
    """Leading-branch membership of the nodes.

    Attributes
    ----------
    parent : ndarray of shape (n_nodes,), int64
        Parents after merging small subtrees (-1: root or not in the tree).
    branch_of_node : ndarray of shape (n_nodes,), int64
        Leading branch k >= 1 of each branch node in the tree, 0 for trunk nodes and left-out nodes.
    base_nodes : ndarray of shape (n_branches,), int64
        Base node of leading branch k at index k - 1.
    trunk_stub : ndarray of shape (n_nodes,), int64
        For nodes of stubs folded into the trunk, the trunk node they join; -1 elsewhere.
    stem_top : int
        Where the stem was found to divide into scaffolds above its top slice, that fork node; else -1.
    """

    parent: np.ndarray
    branch_of_node: np.ndarray
    base_nodes: np.ndarray
    trunk_stub: np.ndarray
    stem_top: int = -1


def _reroot(parent: np.ndarray, new_root: int, attach_to: int) -> None:
    """Make ``new_root`` the top of its subtree (reversing the path to the old top), then hang it on ``attach_to``."""
    path = [new_root]
    while parent[path[-1]] >= 0:  # the old top's parent was set to -2 by the caller
        path.append(int(parent[path[-1]]))
    for child, up in zip(path[:-1], path[1:], strict=True):
        parent[up] = child
    parent[new_root] = attach_to


def depth_order(parent: np.ndarray, members: np.ndarray) -> np.ndarray:
    """Nodes of ``members`` (bool mask) sorted so that every parent comes before its children."""
    n = len(parent)
    depth = np.full(n, -1, np.int64)
    roots = members & ((parent < 0) | ~members[np.maximum(parent, 0)])
    depth[roots] = 0
    frontier = np.nonzero(roots)[0]
    children = [np.asarray(k, np.int64) for k in children_lists(parent, members)]
    d = 0
    while len(frontier):
        d += 1
        nxt = np.concatenate([children[f] for f in frontier]) if len(frontier) else np.zeros(0, np.int64)
        depth[nxt] = d
        frontier = nxt
    order = np.nonzero(members & (depth >= 0))[0]
    return order[np.lexsort((order, depth[order]))]


def branch_leaves(parent: np.ndarray, in_tree: np.ndarray, is_trunk: np.ndarray) -> np.ndarray:
    """Mask of the branch nodes in the tree that have a parent and no child: the branch ends.

    >>> branch_leaves(np.array([-1, 0, 1, 1]), np.ones(4, bool), np.array([True, False, False, False])).tolist()
    [False, False, True, True]
    """
    has_child = np.zeros(len(parent), bool)
    has_child[parent[in_tree & (parent >= 0)]] = True
    return in_tree & ~is_trunk & ~has_child & (parent >= 0)


def children_lists(parent: np.ndarray, members: np.ndarray) -> list[list[int]]:
    """Every node's children among ``members`` (bool mask), in index order."""
    kids: list[list[int]] = [[] for _ in parent]
    for c in np.flatnonzero(members & (parent >= 0)):
        kids[int(parent[c])].append(int(c))
    return kids


def find_leading_branches(
    parent: np.ndarray,
    reached: np.ndarray,
    n_trunk: int,
    centres: np.ndarray,
    node_points: np.ndarray,
    adjacency: Adjacency,
    merge_small: float = 0.15,
    min_length: float = 0.0,
    split_share: float = 0.0,
    split_reach: float = 0.3,
    in_stem: np.ndarray | None = None,
    stem_axis: np.ndarray | None = None,
) -> LeadingBranches:
    """Split the node tree into leading branches.

    Parameters
    ----------
    parent : ndarray of shape (n_nodes,), int64
        From :func:`treeskel.stages.graph.build_tree`; trunk nodes are 0..n_trunk-1.
    reached : ndarray of shape (n_nodes,), bool
    n_trunk : int
    centres : ndarray of shape (n_nodes, 3)
    node_points : ndarray of shape (n_nodes,)
        Points per node (the size used for ordering and for "small").
    adjacency : Adjacency
        Node pairs within the graph's ``max_gap`` (where a small subtree may be re-hung).
    merge_small : float
        A subtree with fewer than this fraction of the points of a leading branch it touches is merged into it.
    min_length : float
        A subtree reaching less than this from its base is bark of the trunk (or the stub of a scaffold
        base inside the trunk tube), not a branch: its nodes are folded into the trunk node it hangs from.
    split_share, split_reach : float
        Where the stem ends by dividing into scaffolds: a subtree on the top trunk node whose first fork,
        within ``split_reach`` m (of rise along ``stem_axis`` when given, else of path), has two or more
        children each carrying at least ``split_share`` of it is
        the end of the stem, not one branch: the nodes up to that fork become trunk and each child
        starts its own leading branch (0: off).
    in_stem : ndarray of shape (n_nodes,), bool, optional
        Nodes inside the stem's tube extended above the top slice (the chain must stay inside it).
    stem_axis : ndarray of shape (3,), optional
        The trunk's unit direction (up): ``split_reach`` is the chain's rise along it, since the nodes of
        a thick stem zigzag and their path is much longer than the stem.

    Returns
    -------
    LeadingBranches

    Examples
    --------
    >>> import numpy as np
    >>> from treeskel.stages.graph import Adjacency
    >>> parent = np.array([-1, 0, 1, 1])   # trunk 0, 1; branch 2 on trunk 1, branch 3 on trunk 1
    >>> lb = find_leading_branches(parent, np.ones(4, bool), 2, np.eye(4, 3), np.array([0, 0, 5, 9]),
    ...                            Adjacency(np.zeros(0, int), np.zeros(0, int), np.zeros(0)), 0.0)
    >>> lb.branch_of_node.tolist(), lb.base_nodes.tolist()
    ([0, 0, 2, 1], [3, 2])
    """
    parent = parent.copy()
    n = len(parent)
    branch = reached.copy()
    branch[:n_trunk] = False

    def label_subtrees():
        top = np.full(n, -1, np.int64)
        for v in depth_order(parent, branch):
            p = parent[v]
            top[v] = v if p < n_trunk else top[p]
        return top

    top = label_subtrees()
    total = node_points[branch].sum()
    if merge_small > 0 and total > 0 and adjacency is not None and len(adjacency.i):
        bases = np.unique(top[branch])
        size = np.bincount(top[branch], weights=node_points[branch], minlength=n)
        small = list(bases)
        for b in sorted(small, key=lambda b: (size[b], b)):
            members = top == b
            if not members.any():
                continue
            # Adjacency pairs from this subtree into a bigger leading branch.
            i, j, d = adjacency.i, adjacency.j, adjacency.distance
            side_i = members[i] & branch[j] & (top[j] >= 0) & ~members[j]
            side_j = members[j] & branch[i] & (top[i] >= 0) & ~members[i]
            own = np.concatenate([i[side_i], j[side_j]])
            other = np.concatenate([j[side_i], i[side_j]])
            dist = np.concatenate([d[side_i], d[side_j]])
            # Only into a branch this one is a small piece of.
            bigger = size[b] < merge_small * size[top[other]]
            if not bigger.any():
                continue
            k = np.nonzero(bigger)[0][np.argmin(dist[bigger])]
            target_top = top[other[k]]
            parent[b] = -2  # marks the old top for _reroot
            _reroot(parent, int(own[k]), int(other[k]))
            size[target_top] += size[b]
            size[b] = 0
            top[members] = target_top

    trunk_stub = np.full(n, -1, np.int64)
    stem_top = -1
    if split_share > 0:
        stem_top = _split_top_fork(
            parent, branch, n_trunk, centres, node_points, trunk_stub, split_share, split_reach,
            np.ones(n, bool) if in_stem is None else in_stem, stem_axis,
        )
        branch &= trunk_stub < 0
    top = label_subtrees()
    if min_length > 0 and branch.any():
        members = np.nonzero(branch)[0]
        reach = np.zeros(n)
        np.maximum.at(reach, top[members], np.linalg.norm(centres[members] - centres[top[members]], axis=1))
        stub_base = np.unique(top[members])
        stub_base = stub_base[reach[stub_base] < min_length]
        is_stub = np.isin(top, stub_base) & branch
        trunk_stub[is_stub] = parent[top[is_stub]]
        branch = branch & ~is_stub
    bases = np.unique(top[branch])
    size = np.bincount(top[branch], weights=node_points[branch], minlength=n)[bases]
    trunk_c = centres[parent[bases]] if len(bases) else np.zeros((0, 3))
    rel = centres[bases] - trunk_c
    azimuth = np.mod(np.arctan2(rel[:, 1], rel[:, 0]), 2 * np.pi)
    order = np.lexsort((bases, azimuth, -size))
    bases = bases[order]
    k_of_base = np.zeros(n, np.int64)
    k_of_base[bases] = np.arange(1, len(bases) + 1)
    branch_of_node = np.zeros(n, np.int64)
    branch_of_node[branch] = k_of_base[top[branch]]
    return LeadingBranches(
        parent=parent, branch_of_node=branch_of_node, base_nodes=bases, trunk_stub=trunk_stub, stem_top=stem_top
    )


#: How far (rise along the stem) a node off the stem's tube may be from where its heaviest line of
#: descent comes back into it and still count as stem, m.
STEM_LOOKAHEAD = 0.1


def _split_top_fork(parent, branch, n_trunk, centres, node_points, trunk_stub, share, reach, in_stem, axis=None) -> int:
    """Turn the stem's last pieces into trunk where they divide into scaffolds (in place).

    From the top trunk slice, a chain of single nodes that stays inside the stem's tube (``in_stem``)
    and ends in a fork whose children each carry at least ``share`` of it is stem: its nodes become
    trunk and the fork's children hang from the top slice. Repeated, so a stem that sheds its
    scaffolds one by one above the last slice is followed to its end. Returns the highest such fork or -1.
    """
    best = -1
    for _ in range(32):
        members = branch & (trunk_stub < 0)
        kids = children_lists(parent, members)
        weight = node_points.astype(float).copy()
        for v in depth_order(parent, members)[::-1]:
            if parent[v] >= n_trunk:
                weight[parent[v]] += weight[v]
        carrying = [s for s in range(n_trunk) if kids[s]]
        if not carrying:
            return best
        top_slice = max(carrying)
        changed = False

        def stem_like(v, kids=kids, weight=weight):
            # A node holding a scaffold's base has its centre pulled off the axis: it still counts as
            # stem when the stem goes on inside the tube right after it, or its heaviest line of
            # descent comes back into the tube within STEM_LOOKAHEAD (a thick scaffold's base spans
            # several level-set nodes).
            if in_stem[v] or any(in_stem[g] for g in kids[v]):
                return True
            cur = v
            while kids[cur]:
                cur = max(kids[cur], key=lambda g: (weight[g], -g))
                step = centres[cur] - centres[v]
                if (float(step @ axis) if axis is not None else float(np.linalg.norm(step))) > STEM_LOOKAHEAD:
                    return False
                if in_stem[cur]:
                    return True
            return False

        for b in kids[top_slice]:
            if not stem_like(b):
                continue
            # Follow the heaviest child up the stem; small side children (stubs, misclassified twigs)
            # do not end the walk.
            chain, cur, length = [b], b, 0.0
            while True:
                big = [c for c in kids[cur] if weight[c] >= share * weight[cur]]
                if len(big) != 1 or length >= reach or not stem_like(big[0]):
                    break
                if axis is None:
                    length += float(np.linalg.norm(centres[big[0]] - centres[cur]))
                else:
                    # Rise along the stem, not path length: level-set nodes of a thick stem zigzag.
                    length = max(length, float((centres[big[0]] - centres[b]) @ axis))
                cur = big[0]
                chain.append(cur)
            if len(big) < 2 or length > reach:
                continue
            in_chain = set(chain)
            for node in chain:
                trunk_stub[node] = top_slice
                for c in kids[node]:
                    if c not in in_chain:
                        parent[c] = top_slice
            best = cur
            changed = True
        if not changed:
            return best
    return best
