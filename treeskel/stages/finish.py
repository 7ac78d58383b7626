"""Final shape of the node tree: where the trunk starts and ends, where branches meet it, where they end.

The paper's nodes are slice and cluster centres, so every end of the skeleton sits half a slice or
half a cluster short of the real one: the root is above the stem foot, a leading branch hangs from
the slice centre nearest to it instead of the height where its axis meets the trunk, and a branch
ends at the centre of its last cluster. With ``refine_trunk`` the root is the stem foot, each
leading branch gets a trunk node at its junction height (the closest approach of its first 25 cm
and the trunk axis: the axis of a cylinder fitted to those 25 cm of bark when the points are
given, else the line through its node centres; with ``junction_tangent`` the branch's direction at
its base, carried on from the turn between the axes of its first 12.5 and 25 cm, since a scaffold
curving up meets the trunk below where the chord of its first 25 cm points), and trunk slices
above the last junction (the bases of the last scaffolds, still inside the tube) are folded into
it. With ``tip_nodes`` every branch end gets a node at the far end of its last cluster.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from treeskel.geometry.cylinder import fit_cylinder
from treeskel.geometry.radius import points_by_node
from treeskel.stages.branch_nodes import BranchClusters
from treeskel.stages.leading import LeadingBranches, branch_leaves, children_lists, depth_order
from treeskel.stages.spurs import (
    fold_bark_spurs,
    fold_short_spurs,
    fold_sparse_spurs,
    fold_winding_spurs,
    refold_short_spurs,
)
from treeskel.stages.trunk import Trunk, junction_height

_DIRECTION_LENGTH = 0.25  # m of a branch used for its direction at the junction
_MERGE_JUNCTIONS = 0.02  # junctions closer than this along the trunk share a node, m
_TIP_REACH = 0.2  # a branch end's tip node is placed from its last cluster's points within this of its centre, m
_MIN_AXIS_POINTS = 60  # fewer points than this along a piece of branch fit no cylinder worth trusting
_MAX_AXIS_TURN_DEG = 30.0  # a fitted axis further than this from the nodes' line fitted something else


@dataclass(frozen=True)
class NodeSet:
    """The final nodes (levelled frame). Index = node; ``trunk_chain`` lists trunk nodes bottom to top."""

    xyz: np.ndarray
    parent: np.ndarray
    is_trunk: np.ndarray
    leading: np.ndarray
    radius: np.ndarray
    points: np.ndarray
    in_tree: np.ndarray
    trunk_chain: np.ndarray


def _fitted_axis(nodes: list[int], grouped, direction: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
    """A point on and the direction of the axis of a cylinder fitted to the points of ``nodes``.

    ``grouped`` is :func:`~treeskel.geometry.radius.points_by_node` of the points; nodes added
    since (foot, junctions) hold none. None when the nodes hold too few points or the fit is no
    cylinder: a radius outside 5 mm..0.3 m, points off its surface by more than 0.3 radii (median),
    or an axis turned more than 30 deg from ``direction`` (the fit took the bark of something else).
    """
    pts, bounds = grouped
    held = [v for v in nodes if v < len(bounds) - 1]
    if not held:
        return None
    p = np.concatenate([pts[bounds[v] : bounds[v + 1]] for v in held])
    if len(p) < _MIN_AXIS_POINTS:
        return None
    fit = fit_cylinder(p, direction, seed=int(nodes[0]))
    if fit is None or not 0.005 < fit.radius <= 0.3 or fit.residual > 0.3 * fit.radius:
        return None
    d = direction / max(float(np.linalg.norm(direction)), 1e-12)
    if fit.direction @ d < np.cos(np.radians(_MAX_AXIS_TURN_DEG)):
        return None
    return fit.point, fit.direction


def _base_tangent(full: list[int], centres, grouped, point, chord) -> tuple[np.ndarray, np.ndarray]:
    """The branch's axis line at its base, from the fitted axes of its first half span and full span.

    ``full`` is the path of nodes over the full span from the base node (the one ``point`` and
    ``chord`` were fitted to); the half span is its first part, as far as a walk of half the length goes.

    A scaffold curves (up, mostly) as it leaves the trunk, so the axis fitted to its first 25 cm
    runs along its chord, which is the branch's direction halfway out, not at its base; followed
    back it meets the trunk too low. The axis of the first half points the way the branch goes a
    quarter of the span out; carrying the turn from the full span's axis to the half span's on to
    the base node gives the direction there (first order in the curvature). Where the half span
    fits no cylinder, or the turn comes out over ``_MAX_AXIS_TURN_DEG``, the full span's axis stays.
    """
    walked = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(centres[full], axis=0), axis=1))])
    k = int(np.searchsorted(walked, _DIRECTION_LENGTH / 2))  # the first node at or past half the span
    half = full[: k + 1]
    near = _fitted_axis(half, grouped, chord) if 2 <= len(half) < len(full) else None
    if near is None:
        return point, chord
    # Each axis is the direction halfway along its own span: carry the turn on to the span's start.
    span_full, span_half = float(walked[-1]), float(walked[k])
    chord = chord / np.linalg.norm(chord)
    half_dir = near[1] * np.sign(near[1] @ chord)
    tangent = half_dir + (half_dir - chord) * span_half / (span_full - span_half)
    norm = float(np.linalg.norm(tangent))
    if norm < 1e-6 or tangent @ chord / norm < np.cos(np.radians(_MAX_AXIS_TURN_DEG)):
        return point, chord  # a turn that large is the fit's noise, not the branch's curve
    return near[0], tangent / norm


def finish_nodes(
    trunk: Trunk,
    clusters: BranchClusters,
    centres: np.ndarray,
    parent: np.ndarray,
    reached: np.ndarray,
    lead: LeadingBranches,
    radius: np.ndarray,
    points: np.ndarray,
    *,
    refine_trunk: bool = True,
    tip_nodes: bool = True,
    min_spur_length: float = 0.0,
    min_spur_support: float = 0.0,
    min_spur_straightness: float = 0.0,
    min_spur_clearance: float = 0.0,
    refold_spurs: bool = False,
    place_forks: Literal["parent_axis", "arm_meeting"] | None = "parent_axis",
    point_xyz: np.ndarray | None = None,
    node_of_point: np.ndarray | None = None,
    junction_fit: bool = True,
    fork_fit: bool = True,
    junction_tangent: bool = True,
) -> NodeSet:
    """Add the foot, junction and tip nodes (see module docstring).

    Parameters
    ----------
    trunk : Trunk
    clusters : BranchClusters
    centres : ndarray of shape (n, 3)
        Trunk slice centres then cluster centres.
    parent, reached : from the graph, after leading-branch merging (``lead.parent``).
    lead : LeadingBranches
    radius, points : ndarray of shape (n,)
        Radius and input points per node.
    refine_trunk, tip_nodes : bool
    min_spur_length : float
        Side spurs (leaf chains off a branch fork) shorter than this are folded into the fork, m;
        measured where the slices put the fork and, with ``refold_spurs``, again where
        ``place_forks`` moved it.
    min_spur_support : float
        Side spurs carrying less than this share of the tree's typical points per metre of axis and
        per metre of diameter are folded into the fork.
    min_spur_straightness : float
        Side spurs whose tip lies closer to their fork than this share of their length are folded
        into the fork.
    min_spur_clearance : float
        Side spurs none of whose nodes stands further than this outside another branch's bark (the
        nearest other nodes' centres and radii) are folded into the fork, m (:func:`fold_bark_spurs`).
    place_forks : {"parent_axis", "arm_meeting"} or None
        Move each branch fork to where its side branches' axes meet the parent's axis (for k-means
        clusters, whose centres lie off the axis near a fork), or to where the axes of all its arms
        meet (for geodesic slices, which fork beyond the real fork); None leaves them.
    point_xyz, node_of_point : ndarray of shape (m, 3) and (m,), optional
        The points and the node of each (-1: none), for ``junction_fit`` and ``fork_fit``.
    junction_fit : bool
        With the points, a leading branch's junction follows the axis of a cylinder fitted to the
        points of its first 25 cm back to the trunk's (the line through its node centres where no
        cylinder fits); else the line through the centres.
    junction_tangent : bool
        With ``junction_fit``, follow the branch back along its direction at the base, extrapolated from
        the fitted axes of its first 12.5 and 25 cm, not along the 25 cm axis itself.
    fork_fit : bool
        With the points and ``place_forks="arm_meeting"``, each arm's axis is that of a cylinder
        fitted to the points of the arm's nodes (their principal line where no cylinder fits).

    Returns
    -------
    NodeSet
    """
    n_trunk = trunk.n_slices
    n = len(centres)
    parent = lead.parent.copy()
    in_tree = reached.copy()
    in_tree[:n_trunk] = True
    xyz = [centres]
    is_trunk = np.zeros(n, bool)
    is_trunk[:n_trunk] = True
    leading = lead.branch_of_node.copy()
    radius = radius.astype(float).copy()
    points = points.astype(np.int64).copy()
    new = {"xyz": [], "parent": [], "trunk": [], "leading": [], "radius": [], "points": []}

    def add(pos, par, trunk_node, k, r):
        new["xyz"].append(pos)
        new["parent"].append(par)
        new["trunk"].append(trunk_node)
        new["leading"].append(k)
        new["radius"].append(r)
        new["points"].append(0)
        return n + len(new["xyz"]) - 1

    fits = (junction_fit and refine_trunk) or (fork_fit and place_forks == "arm_meeting")
    grouped = points_by_node(np.asarray(point_xyz, float), node_of_point, n) if point_xyz is not None and fits else None
    axis, p0 = trunk.cylinder.axis, trunk.cylinder.point
    t_slice = (trunk.centres - p0) @ axis
    chain_t = list(t_slice)
    chain_ids = list(range(n_trunk))
    if refine_trunk:
        t_foot = float((trunk.foot - p0) @ axis)
        foot = add(trunk.foot, -1, True, 0, float(trunk.radii[0]))
        chain_t.insert(0, t_foot)
        chain_ids.insert(0, foot)
        # Trunk polyline for placing junctions: foot and slice centres.
        poly_t = np.concatenate([[t_foot], t_slice])
        poly_xyz = np.vstack([trunk.foot, trunk.centres])
        poly_r = np.concatenate([[trunk.radii[0]], trunk.radii])
        # Along the child carrying the most points with everything beyond it: a side shoot's first
        # node near the base can hold more points than the branch's next one.
        _, heaviest, _ = _walkers(parent, in_tree, is_trunk, points)
        height = (trunk.top - t_foot) / n_trunk  # the slice height
        junctions: list[tuple[float, int]] = []
        for b in lead.base_nodes:
            s = int(parent[b])
            path = _walk_path(int(b), heaviest, _DIRECTION_LENGTH, centres)
            base, direction = centres[b], centres[path[-1]] - centres[b]
            fitted = None if grouped is None or not junction_fit or len(path) < 2 else _fitted_axis(path, grouped, direction)
            if fitted is not None:
                base, direction = fitted
                if junction_tangent:
                    base, direction = _base_tangent(path, centres, grouped, base, direction)
            mu = junction_height(trunk, base, direction)
            lo, hi = t_slice[s] - 2 * height, t_slice[s] + 2 * height
            if s == n_trunk - 1:
                hi = trunk.top  # the stem may go on above its last slice to where it divides (stem_top)
            mu = float(np.clip(mu, max(lo, t_foot), min(hi, trunk.top)))
            for tj, jid in junctions:
                if abs(tj - mu) < _MERGE_JUNCTIONS:
                    parent[b] = jid
                    break
            else:
                pos = np.array([np.interp(mu, poly_t, poly_xyz[:, d]) for d in range(3)])
                if mu > poly_t[-1]:
                    pos = poly_xyz[-1] + (mu - poly_t[-1]) * axis
                jid = add(pos, -1, True, 0, float(np.interp(mu, poly_t, poly_r)))
                junctions.append((mu, jid))
                parent[b] = jid
        for tj, jid in junctions:
            chain_t.append(tj)
            chain_ids.append(jid)

    order = np.argsort(np.asarray(chain_t), kind="stable")
    chain = np.asarray(chain_ids, np.int64)[order]
    total = n + len(new["xyz"])
    parent = np.concatenate([parent, np.asarray(new["parent"], np.int64)]) if new["xyz"] else parent
    is_trunk = np.concatenate([is_trunk, np.asarray(new["trunk"], bool)]) if new["xyz"] else is_trunk
    in_tree = np.concatenate([in_tree, np.ones(len(new["xyz"]), bool)]) if new["xyz"] else in_tree
    leading = np.concatenate([leading, np.asarray(new["leading"], np.int64)]) if new["xyz"] else leading
    radius = np.concatenate([radius, np.asarray(new["radius"], float)]) if new["xyz"] else radius
    points = np.concatenate([points, np.zeros(len(new["xyz"]), np.int64)]) if new["xyz"] else points
    xyz = np.vstack([centres] + ([np.asarray(new["xyz"])] if new["xyz"] else []))

    if refine_trunk and len(lead.base_nodes):
        # Trunk nodes above the highest one carrying a branch are the last scaffolds' bases: fold them in.
        carries = np.zeros(total, bool)
        kids = np.nonzero(in_tree & ~is_trunk & (parent >= 0))[0]
        carries[parent[kids]] = True
        carrying = np.nonzero(carries[chain])[0]
        if len(carrying):
            top = int(carrying[-1])
            for node in chain[top + 1 :]:
                points[chain[top]] += points[node]
                in_tree[node] = False
            chain = chain[: top + 1]
    parent[chain[0]] = -1
    parent[chain[1:]] = chain[:-1]

    if min_spur_length > 0:
        fold_short_spurs(xyz, parent, in_tree, is_trunk, points, min_spur_length)
    if min_spur_support > 0:
        fold_sparse_spurs(xyz, parent, in_tree, is_trunk, points, radius, min_spur_support)
    slice_xyz = xyz
    if place_forks is not None:
        if place_forks == "parent_axis":
            xyz = _forks_onto_parent_axis(xyz, parent, in_tree, is_trunk, points)
        else:
            xyz = _forks_at_arm_meeting(xyz, parent, in_tree, is_trunk, points, grouped if fork_fit else None)
        if refold_spurs and min_spur_length > 0:
            refold_short_spurs(slice_xyz, xyz, parent, in_tree, is_trunk, points, min_spur_length)
    if tip_nodes:
        xyz, parent, is_trunk, leading, radius, points, in_tree = _add_tips(
            clusters, n_trunk, xyz, parent, is_trunk, leading, radius, points, in_tree
        )
    if min_spur_straightness > 0:
        # on the final positions: the forks where the arms meet, the tips at the ends
        fold_winding_spurs(xyz, parent, in_tree, is_trunk, points, min_spur_straightness)
    if min_spur_clearance > 0:
        fold_bark_spurs(xyz, parent, in_tree, is_trunk, points, radius, min_spur_clearance, before=slice_xyz)
    return NodeSet(xyz, parent, is_trunk, leading, radius, points, in_tree, chain)


def _walk_path(start, step, limit, xyz) -> list[int]:
    """Follow ``step(node)`` from ``start`` for about ``limit`` metres; returns the nodes passed, ``start`` first."""
    path, length = [start], 0.0
    while length < limit:
        nxt = step(path[-1])
        if nxt is None:
            break
        length += float(np.linalg.norm(xyz[nxt] - xyz[path[-1]]))
        path.append(nxt)
    return path


def _walk(start, step, limit, xyz):
    """The last node :func:`_walk_path` reaches."""
    return _walk_path(start, step, limit, xyz)[-1]


def _closest_on_first(p, u, q, v):
    """Parameter along line p + s*u of its closest approach to line q + t*v (u, v unit)."""
    w = p - q
    b = float(u @ v)
    if abs(b) > 0.98:
        return None
    return float((b * (w @ v) - (w @ u)) / (1 - b * b))


def _walkers(parent, in_tree, is_trunk, points):
    """Children lists, and the steps to a node's heaviest child (by points carried) and to its parent (None at an end)."""
    children = children_lists(parent, in_tree)
    weight = points.astype(float).copy()
    for v in depth_order(parent, in_tree & ~is_trunk)[::-1]:
        if parent[v] >= 0:
            weight[parent[v]] += weight[v]

    def heaviest(v):
        return max(children[v], key=lambda c: (weight[c], -c)) if children[v] else None

    def up(v):
        return int(parent[v]) if parent[v] >= 0 else None

    return children, heaviest, up


def _forks_onto_parent_axis(xyz, parent, in_tree, is_trunk, points, reach: float = 0.2):
    """Each branch fork moved to where its side branches' axes meet the parent's axis.

    A fork node is the centre of whichever cluster holds the fork, up to half a cluster (several
    cm) away from it. The parent axis is the line through the nodes ``reach`` upstream and
    ``reach`` down the heaviest child; each side branch's axis is the line through its first
    ``reach``; the fork goes to their closest approach on the parent axis, at most ``reach`` from
    where it was.
    """
    children, heaviest, up = _walkers(parent, in_tree, is_trunk, points)
    out = xyz.copy()
    for f in np.nonzero(in_tree & ~is_trunk)[0]:
        if len(children[f]) < 2 or parent[f] < 0:
            continue
        main = heaviest(f)
        a = xyz[_walk(int(f), up, reach, xyz)]
        b = xyz[_walk(main, heaviest, reach, xyz)]
        u = b - a
        if np.linalg.norm(u) < 1e-6:
            continue
        u /= np.linalg.norm(u)
        offsets = []
        for c in children[f]:
            if c == main:
                continue
            # Skip the side branch's first few cm: there its points are mixed with the parent's.
            start = xyz[_walk(c, heaviest, 0.5 * reach, xyz)]
            end = xyz[_walk(c, heaviest, 1.5 * reach, xyz)]
            v = end - start
            if np.linalg.norm(v) < 1e-6:
                continue
            v /= np.linalg.norm(v)
            s = _closest_on_first(a, u, start, v)
            if s is not None:
                offsets.append(s)
        if not offsets:
            continue
        s0 = float((xyz[f] - a) @ u)
        s = float(np.clip(np.median(offsets), s0 - reach, s0 + reach))
        out[f] = a + s * u
    return out


def _arm(f, first, step, xyz, near: float, far: float) -> list[int]:
    """Nodes along one arm of fork f (the path ``first``, ``step(first)``, ...) between ``near`` and ``far`` m from f."""
    ids, cur, length, prev = [], first, 0.0, f
    while cur is not None and length <= far:
        length += float(np.linalg.norm(xyz[cur] - xyz[prev]))
        if near <= length <= far:
            ids.append(cur)
        prev, cur = cur, step(cur)
    return ids


def _meeting_point(lines):
    """Least-squares point closest to all lines (point, unit direction); None when they are near parallel."""
    a, b = np.zeros((3, 3)), np.zeros(3)
    for p, v in lines:
        m = np.eye(3) - np.outer(v, v)
        a += m
        b += m @ p
    if np.linalg.cond(a) > 1e3:
        return None
    return np.linalg.solve(a, b)


def _forks_at_arm_meeting(
    xyz, parent, in_tree, is_trunk, points, grouped=None, reach: float = 0.35, near: float = 0.02, parent_near: float = 0.06
):
    """Each branch fork moved to where the axes of its arms meet.

    A fork node is the centre of whichever cluster or slice holds the fork: beyond it along the
    parent and pulled towards the side branch, whose base points it shares. Each arm (the parent
    upstream, every child down its heaviest path) has an axis: the principal line of its nodes
    between ``near`` and ``reach`` from the node, past the mixed region; with ``grouped`` (the points
    by node), the axis of a cylinder fitted to those nodes' points, where one fits. The fork goes to
    the point nearest to all arm axes in the least-squares sense, when that is at most ``reach``
    from where it was.
    """
    children, heaviest, up = _walkers(parent, in_tree, is_trunk, points)
    out = xyz.copy()
    for f in np.nonzero(in_tree & ~is_trunk)[0]:
        if len(children[f]) < 2 or parent[f] < 0:
            continue
        lines = []
        for first, step, lo in [(up(int(f)), up, parent_near)] + [(c, heaviest, near) for c in children[f]]:
            ids = _arm(int(f), first, step, xyz, lo, reach + lo - near)
            if len(ids) < 2:
                continue
            arm = xyz[ids]
            centre = arm.mean(axis=0)
            v = np.linalg.svd(arm - centre, full_matrices=False)[2][0]
            fitted = None if grouped is None else _fitted_axis(ids, grouped, v)
            lines.append(fitted if fitted is not None else (centre, v))
        if len(lines) < 2:
            continue
        x = _meeting_point(lines)
        if x is not None and np.linalg.norm(x - xyz[f]) <= reach:
            out[f] = x
    _drop_passed_parents(xyz, out, parent, in_tree, is_trunk, points, children, reach)
    return out


def _drop_passed_parents(before, after, parent, in_tree, is_trunk, points, children, reach: float) -> None:
    """Fold into each moved fork the parent nodes it was moved back past (in place).

    At a narrow fork the two arms share pieces for a while before they part; those pieces stay on the
    parent's chain, and when the fork moves back to where the arms' axes meet they lie beyond it, so
    the parent would run out past the fork and back into it. Single-child branch nodes within
    ``reach`` that lie ahead of the new position (towards the old one) give their points to the
    fork and leave the tree (a leading branch's base node, hanging from the trunk, stays).
    ``children`` are the child lists of :func:`_walkers`; folding a chain node hands its one child
    slot to the fork, so the counts stay right.
    """

    def passed(u: int, f: int, ahead: np.ndarray) -> bool:
        if u < 0 or not in_tree[u] or is_trunk[u] or len(children[u]) != 1:
            return False
        if parent[u] < 0 or is_trunk[parent[u]]:
            return False
        rel = after[u] - after[f]
        return bool(np.dot(rel, ahead) > 0 and np.linalg.norm(rel) <= reach)

    for f in np.nonzero(in_tree & ~is_trunk & np.any(after != before, axis=1))[0]:
        ahead = before[f] - after[f]
        u = int(parent[f])
        while passed(u, f, ahead):
            points[f] += points[u]
            points[u] = 0
            in_tree[u] = False
            parent[f] = parent[u]
            u = int(parent[f])


def _add_tips(clusters, n_trunk, xyz, parent, is_trunk, leading, radius, points, in_tree):
    total = len(xyz)
    leaf = branch_leaves(parent, in_tree, is_trunk)
    leaf[n_trunk + clusters.n_clusters :] = False
    leaf_ids = np.nonzero(leaf)[0]
    if len(leaf_ids) == 0 or clusters.n_clusters == 0:
        return xyz, parent, is_trunk, leading, radius, points, in_tree
    direction = xyz[leaf_ids] - xyz[parent[leaf_ids]]
    direction /= np.maximum(np.linalg.norm(direction, axis=1), 1e-12)[:, None]
    dir_of = np.zeros((total, 3))
    dir_of[leaf_ids] = direction
    node = n_trunk + clusters.cluster_of_point
    on_leaf = leaf[node]
    pts, nd = clusters.moved[on_leaf], node[on_leaf]
    # A slice or cluster is a few cm long; points of it much further out are a stray piece joined
    # to it (a few points near the ground joined to a crown slice drew a 1.6 m "tip" down to them).
    near = np.linalg.norm(pts - xyz[nd], axis=1) <= _TIP_REACH
    pts, nd = pts[near], nd[near]
    proj = ((pts - xyz[nd]) * dir_of[nd]).sum(axis=1)
    far = np.full(total, -np.inf)
    np.maximum.at(far, nd, proj)
    # The far end: mean of the points within 1 cm of the furthest projection.
    end = proj >= far[nd] - 0.01
    cnt = np.bincount(nd[end], minlength=total).astype(float)
    tip = np.column_stack([np.bincount(nd[end], pts[end, d], total) for d in range(3)])
    ok = (cnt > 0) & (far > 0.01)
    ids = np.nonzero(ok & leaf)[0]
    tip = tip[ids] / cnt[ids, None]
    m = len(ids)
    return (
        np.vstack([xyz, tip]),
        np.concatenate([parent, ids]),
        np.concatenate([is_trunk, np.zeros(m, bool)]),
        np.concatenate([leading, leading[ids]]),
        np.concatenate([radius, radius[ids]]),
        np.concatenate([points, np.zeros(m, np.int64)]),
        np.concatenate([in_tree, np.ones(m, bool)]),
    )
