"""Side spurs that are not branches, folded into the fork they hang from.

A branch fork in the node tree is only as good as the side chain that makes it: every leaf chain off
a branch (a *spur*) is a fork and a tip in the fork graph the evaluation scores, so a spur that is a
piece of something else costs a false fork and breaks the parent's edge in two. Each rule here
names one such piece and folds it (its nodes leave the tree, their points count for the fork), only
while the fork keeps another child, so a branch end is never folded away:

- :func:`fold_short_spurs`: shorter than ``graph.min_spur_length`` (a node on a branch's flank);
- :func:`fold_sparse_spurs`: few points for its length and thickness (stray twigs, fringe);
- :func:`fold_winding_spurs`: winds back towards its fork (bark round a hole's rim);
- :func:`fold_bark_spurs`: never leaves another branch's bark (a strip of bark the slices split off).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from treeskel.geometry.support import support, typical_support


def fold_short_spurs(xyz, parent, in_tree, is_trunk, points, min_length) -> None:
    """Fold leaf chains shorter than ``min_length`` into the branch fork they hang from (in place).

    k-means slices a branch at arbitrary places, so a cluster on the flank of a branch can hang off
    the path as a stub; every such stub is a false fork in the fork graph. Spurs are folded
    shortest first and only while their fork keeps another child, so a real fork of two short
    tips keeps its longer tip.
    """
    n_children = child_counts(parent, in_tree)
    spurs = [s for s in leaf_chains(xyz, parent, in_tree, is_trunk, n_children) if s[0] < min_length]
    fold_into_forks(spurs, points, in_tree, n_children)


def refold_short_spurs(before, after, parent, in_tree, is_trunk, points, min_length) -> None:
    """:func:`fold_short_spurs` again on the placed forks (``after``; ``before``: the slice or cluster centres).

    Placing a fork (where its arms meet, or on its parent's axis) can move it out along a spur and
    leave that spur under ``min_length``: the same stub the first pass folds, measured from where the
    fork really is. A fork left with one child is no fork: it goes back to its centre (in place on
    ``after``), so the branch does not kink towards a meeting point that is gone.
    """
    was_fork = child_counts(parent, in_tree) >= 2
    fold_short_spurs(after, parent, in_tree, is_trunk, points, min_length)
    restore_lost_forks(before, after, was_fork, child_counts(parent, in_tree))


def restore_lost_forks(before, after, was_fork, n_children) -> None:
    """Put back at ``before`` the nodes that were forks (``was_fork``) and now have fewer than two
    children (in place on ``after``). Nodes beyond ``before`` (added since, such as tip nodes) are no
    forks and stay."""
    gone = np.flatnonzero(was_fork & (n_children < 2))
    gone = gone[gone < len(before)]
    after[gone] = before[gone]


def child_counts(parent, in_tree) -> np.ndarray:
    n_children = np.zeros(len(parent), np.int64)
    np.add.at(n_children, parent[np.nonzero(in_tree & (parent >= 0))[0]], 1)
    return n_children


def fold_into_forks(spurs, points, in_tree, n_children) -> None:
    """Fold ``(key, chain, fork)`` spurs into their forks, lowest key first (ties by the chain's leaf),
    while the fork keeps another child (in place)."""
    for _key, chain, fork in sorted(spurs, key=lambda s: (s[0], s[1][0])):
        if n_children[fork] < 2:
            continue
        for node in chain:
            points[fork] += points[node]
            points[node] = 0
            in_tree[node] = False
        n_children[fork] -= 1


def chain_up(start: int, parent, is_trunk, n_children) -> list[int]:
    """``start`` and the single-child branch nodes above it, up to (not including) the next fork,
    trunk node or root."""
    chain, cur = [int(start)], int(start)
    while True:
        up = int(parent[cur])
        if up < 0 or is_trunk[up] or n_children[up] != 1:
            return chain
        chain.append(up)
        cur = up


def leaf_chains(xyz, parent, in_tree, is_trunk, n_children):
    """(length, chain leaf-first, fork) of every leaf chain hanging from a branch fork."""
    leaves = np.nonzero(in_tree & ~is_trunk & (n_children == 0) & (parent >= 0))[0]
    out = []
    for leaf in leaves:
        chain = chain_up(leaf, parent, is_trunk, n_children)
        fork = int(parent[chain[-1]])
        if fork >= 0 and not is_trunk[fork]:
            out.append((sum(float(np.linalg.norm(xyz[c] - xyz[parent[c]])) for c in chain), chain, fork))
    return out


#: A spur whose tip is this far from its fork or further reaches out like a branch, however it got
#: there (a straight branch hung from its fork by a long first link winds by the measure below), m.
WINDING_SPUR_MAX_REACH = 0.15


def fold_winding_spurs(xyz, parent, in_tree, is_trunk, points, min_straightness) -> None:
    """Fold leaf chains whose tip lies closer to their fork than ``min_straightness`` of their length (in place).

    A branch runs out from its fork; a chain that winds back towards it follows something else: the
    bark round the rim of a hole, or the flank of a fork, strung into a loop by the level sets. Only
    spurs whose tip stays within ``WINDING_SPUR_MAX_REACH`` of the fork; most winding first (the
    lowest end-to-end over path length), only while the fork keeps another child.
    """
    n_children = child_counts(parent, in_tree)
    spurs = []
    for length, chain, fork in leaf_chains(xyz, parent, in_tree, is_trunk, n_children):
        reach = float(np.linalg.norm(xyz[chain[0]] - xyz[fork]))
        straightness = reach / length if length > 0 else 1.0
        if straightness < min_straightness and reach < WINDING_SPUR_MAX_REACH:
            spurs.append((straightness, chain, fork))
    fold_into_forks(spurs, points, in_tree, n_children)


#: Sparse spurs longer than this are kept, m: the ones off the true skeleton are 0.1-0.5 m (a few
#: clusters); a longer chain that carries few points is more likely a real branch the scan saw thinly
#: (density falls with height and behind other wood) than a stray.
SPARSE_SPUR_MAX_LENGTH = 0.6


def fold_sparse_spurs(xyz, parent, in_tree, is_trunk, points, radius, min_support) -> None:
    """Fold leaf chains that carry few points for their length and thickness into their fork (in place).

    Support is points per metre of axis and per metre of diameter: a scanned branch carries about as
    many as the rest of the tree, a few clusters of stray twig or fringe points strung off a branch a
    small share (on the pipeline's synthetic trees a tenth to a third). The typical value is the
    median over the tree's fork-to-fork chains; spurs up to ``SPARSE_SPUR_MAX_LENGTH`` go sparsest
    first, only while their fork keeps another child. A node of radius 0 (a cluster too small to
    measure) counts as unsupported.
    """
    n_children = child_counts(parent, in_tree)
    kids = np.nonzero(in_tree & (parent >= 0))[0]
    edge = np.zeros(len(parent))
    edge[kids] = np.linalg.norm(xyz[kids] - xyz[parent[kids]], axis=1)

    def chain_support(chain) -> float:
        return support(points, edge, chain, 2 * float(np.median(radius[chain])))

    # fork-to-fork chains: from every node that is a leaf or a fork up to the next fork
    starts = np.nonzero(in_tree & ~is_trunk & (parent >= 0) & (n_children != 1))[0]
    typical = typical_support((chain_up(s, parent, is_trunk, n_children) for s in starts), points, edge, radius)
    if typical <= 0:
        return
    spurs = [(chain_support(chain) / typical, chain, fork)
             for length, chain, fork in leaf_chains(xyz, parent, in_tree, is_trunk, n_children)
             if length <= SPARSE_SPUR_MAX_LENGTH]
    fold_into_forks([s for s in spurs if s[0] < min_support], points, in_tree, n_children)


#: Other nodes looked at for the bark nearest to a spur node: a node beside a thick branch can be
#: nearer to a thin neighbour's centre than to the thick branch's, and still lie on the thick bark.
_BARK_NEIGHBOURS = 8


def bark_radius(parent, in_tree, radius) -> np.ndarray:
    """Each node's radius as the bark test reads it: the largest of its own and its tree neighbours'.

    A slice that sees part of a branch's ring has a short covariance radius, and the slices next to it
    (parent and children) mostly see more of it. Missing radii (NaN, negative) count as 0.
    """
    reach = np.where(np.isfinite(radius), np.maximum(radius, 0.0), 0.0)
    kids = np.flatnonzero(in_tree & (parent >= 0))
    wide = reach.copy()
    np.maximum.at(wide, parent[kids], reach[kids])
    wide[kids] = np.maximum(wide[kids], reach[parent[kids]])
    return wide


def bark_clearance(xyz, in_tree, wide, chain, tree: cKDTree | None = None, live: np.ndarray | None = None) -> float:
    """How far the spur ``chain`` gets from the bark of the rest of the tree, m.

    For each node of the chain, the least over the nearest other nodes in the tree (outside the
    chain) of its distance to their centre less their radius ``wide`` (:func:`bark_radius`); the
    largest of these over the chain. ``live`` (``np.flatnonzero(in_tree)``) and ``tree`` (a KD-tree of
    ``xyz[live]``), when at hand: a caller measuring many spurs builds them once. Infinite when the
    tree has no other node.
    """
    live = np.flatnonzero(in_tree) if live is None else live
    tree = cKDTree(xyz[live]) if tree is None else tree
    k = min(len(live), len(chain) + _BARK_NEIGHBOURS)
    if k == 0:
        return float("inf")
    d, j = tree.query(xyz[chain], k=k)
    d, j = d.reshape(len(chain), -1), j.reshape(len(chain), -1)
    gap = np.where(np.isin(live[j], chain), np.inf, d - wide[live[j]])
    return float(np.max(np.min(gap, axis=1)))


def fold_bark_spurs(xyz, parent, in_tree, is_trunk, points, radius, max_clearance, *, before=None) -> None:
    """Fold leaf chains that never get further than ``max_clearance`` from another branch's bark (in place).

    Where a hole in the scan cuts a branch's ring, or a slice meets the bark at a slant, the geodesic
    slices can split a strip of bark off the branch; its clusters string into a chain that runs along
    the branch, on its bark, and hangs off it as a spur, mostly 10-30 cm long. A branch leaves its
    parent: some part of it stands clear of every other branch's bark. There is no length cap: the
    test is how far the chain gets. On the synthetic held-out, development and check trees with
    perfect pre-processing, 31 of the 53 spurs 12-30 cm long whose tip matched no reference tip stayed
    within 3 cm of the fitted bark of other nodes, against 1 of the 26 that matched one, and none of
    the 519 longer ones that matched (``graph.min_spur_clearance`` gives the scores from 3 to 12 cm).
    Clearances are measured once, on the tree as it stands; spurs closest to the bark go first, only
    while their fork keeps another child. ``radius`` is the nodes' radius, m (:func:`bark_radius`).
    With ``before`` (the node positions before the forks were placed; nodes added since, such as tip
    nodes, are not forks), a fork left with one child goes back to where it was, as after
    :func:`refold_short_spurs`: the meeting point of its arms' axes is gone with the spur.
    """
    n_children = child_counts(parent, in_tree)
    live = np.flatnonzero(in_tree)
    if len(live) == 0:
        return
    wide = bark_radius(parent, in_tree, radius)
    tree = cKDTree(xyz[live])
    spurs = []
    for _length, chain, fork in leaf_chains(xyz, parent, in_tree, is_trunk, n_children):
        clearance = bark_clearance(xyz, in_tree, wide, np.asarray(chain), tree, live)
        if clearance < max_clearance:
            spurs.append((clearance, chain, fork))
    was_fork = n_children >= 2
    fold_into_forks(spurs, points, in_tree, n_children)
    if before is not None:
        restore_lost_forks(before, xyz, was_fork, n_children)
