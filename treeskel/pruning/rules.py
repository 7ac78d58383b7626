"""The pruning rules. Each takes the context, the laterals and the parameters and returns, per
lateral segment id, the :class:`RuleHit` records of why that branch should go.

Every rule judges laterals only: a segment that carries its parent's axis on is the parent itself,
and cutting it is a reduction of the parent, not a removal. Thresholds and their sources are the
fields of :class:`treeskel.params.PruningParams`.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from treeskel.params import PruningParams
from treeskel.pruning.context import Context, Lateral
from treeskel.schema import RuleHit

Hits = dict[int, list[RuleHit]]

#: Edges longer than this (three times the usual node spacing of a few cm) bridge holes, m.
BRIDGE_EDGE = 0.15


def _add(hits: Hits, sid: int, hit: RuleHit) -> None:
    hits.setdefault(sid, []).append(hit)


def water_sprout(ctx: Context, lats: dict[int, Lateral], p: PruningParams) -> Hits:
    hits: Hits = {}
    for sid, lat in lats.items():
        rise = lat.elevation - lat.parent_elevation
        if (lat.seg.order >= p.sprout_min_order and lat.elevation >= p.sprout_min_elevation_deg
                and rise >= p.sprout_min_rise_deg and lat.ratio <= p.sprout_max_ratio):
            _add(hits, sid, RuleHit(
                rule="water_sprout", measured=lat.elevation, threshold=p.sprout_min_elevation_deg, comparison=">=",
                unit="deg", detail=f"rises at {lat.elevation:.0f} deg from a parent at {lat.parent_elevation:.0f} deg, "
                f"{lat.ratio:.2f} of its diameter"))
    return hits


def _lead(ctx: Context, lat: Lateral) -> int | None:
    """The branch a lateral competes with: the one carrying its parent on from the same fork, or,
    where no child carries it on (every arm leaves the parent's line), the arm reaching furthest
    beyond the fork (the limb's main axis runs on to the crown's edge; a fitted diameter there says
    little, as a rival can be the thicker). Of two rivals one is kept: the lead is no rival itself."""
    carrier = ctx.carrier(lat)
    if carrier is not None:
        return carrier
    parent = lat.seg.parent_segment
    if parent is None or parent == 0 or parent in ctx.continuation:
        return None  # the trunk (or the parent) goes on beyond this fork: every arm is a side branch
    arms = [s for s in ctx.children.get(parent, []) if ctx.segments[s].junction_node == lat.seg.junction_node]
    return max(arms, key=lambda s: (ctx.reach(s), -s)) if len(arms) > 1 else None


def _rivals(ctx: Context, lat: Lateral, p: PruningParams) -> bool:
    """Whether a lateral is structural wood (reaches ``competing_min_reach``) and reaches at least
    ``competing_min_reach_share`` as far as the branch it competes with (:func:`_lead`): a competitor
    vies for the lead, a short stub beside the axis or a fork of shoots in the outer crown does not."""
    if ctx.reach(lat.seg.id) < p.competing_min_reach:
        return False
    lead = _lead(ctx, lat)
    if lead is None:
        return True
    if lead == lat.seg.id:
        return False
    return ctx.reach(lat.seg.id) >= p.competing_min_reach_share * ctx.reach(lead)


def competing(ctx: Context, lats: dict[int, Lateral], p: PruningParams) -> Hits:
    hits: Hits = {}
    for sid, lat in lats.items():
        if (lat.seg.order >= p.competing_min_order and lat.ratio >= p.competing_min_ratio
                and _rivals(ctx, lat, p)):
            _add(hits, sid, RuleHit(
                rule="competing", measured=lat.ratio, threshold=p.competing_min_ratio, comparison=">=", unit="ratio",
                detail=f"{lat.ratio:.2f} of the parent's diameter at the junction"))
    return hits


def codominant(ctx: Context, lats: dict[int, Lateral], p: PruningParams) -> Hits:
    """Side arms nearly as thick as the arm carrying their parent on, right at the fork.

    Only arms at least ``competing_min_ratio`` of their parent's diameter qualify: the two arms of a
    real co-dominant fork each carry most of the parent's cross-section (about 0.7 of its diameter
    for equal arms, by the pipe model). The radii of the fork's own nodes compared here are a blend
    of parent and arms; a lateral of half its parent's diameter or less, measured clear of the fork,
    is a side branch whatever they say.
    """
    hits: Hits = {}
    for sid, lat in lats.items():
        cont = ctx.carrier(lat)
        if cont is None or lat.seg.order < p.codominant_min_order or lat.ratio < p.competing_min_ratio:
            continue
        other = ctx.radius[ctx.chain[cont][0]]
        share = float(ctx.radius[lat.chain[0]] / other) if other > 0 else 0.0
        if share >= p.codominant_min_ratio and _rivals(ctx, lat, p):
            _add(hits, sid, RuleHit(
                rule="codominant", measured=share, threshold=p.codominant_min_ratio, comparison=">=", unit="ratio",
                detail=f"{share:.2f} of the diameter of segment {cont}, which carries the axis on"))
    return hits


def inward(ctx: Context, lats: dict[int, Lateral], p: PruningParams) -> Hits:
    hits: Hits = {}
    for sid, lat in lats.items():
        if (lat.seg.order >= p.inward_min_order and lat.radial_angle is not None
                and lat.parent_elevation <= p.inward_max_parent_elevation_deg
                and lat.radial_angle >= p.inward_min_radial_angle_deg and lat.axis_length >= p.inward_min_length
                and lat.approach >= p.inward_min_approach):
            _add(hits, sid, RuleHit(
                rule="inward", measured=lat.radial_angle, threshold=p.inward_min_radial_angle_deg, comparison=">=",
                unit="deg", detail=f"grows {lat.radial_angle:.0f} deg off the outward direction, toward the trunk"))
    return hits


def narrow_crotch(ctx: Context, lats: dict[int, Lateral], p: PruningParams) -> Hits:
    hits: Hits = {}
    for sid, lat in lats.items():
        if (lat.seg.order >= p.crotch_min_order and lat.junction_angle < p.crotch_max_angle_deg
                and lat.ratio >= p.crotch_min_ratio):
            _add(hits, sid, RuleHit(
                rule="narrow_crotch", measured=lat.junction_angle, threshold=p.crotch_max_angle_deg, comparison="<",
                unit="deg", detail=f"leaves its parent at {lat.junction_angle:.0f} deg"))
    return hits


def hanger(ctx: Context, lats: dict[int, Lateral], p: PruningParams) -> Hits:
    hits: Hits = {}
    for sid, lat in lats.items():
        if (lat.seg.order >= p.hanger_min_order and lat.elevation <= p.hanger_max_elevation_deg
                and lat.axis_length >= p.hanger_min_length):
            _add(hits, sid, RuleHit(
                rule="hanger", measured=lat.elevation, threshold=p.hanger_max_elevation_deg, comparison="<=",
                unit="deg", detail=f"points {-lat.elevation:.0f} deg below the horizontal"))
    return hits


def crowded(ctx: Context, lats: dict[int, Lateral], p: PruningParams) -> Hits:
    """Side branches of the same parent axis too close along it and to the same side: the thinner goes."""
    hits: Hits = {}
    by_axis: dict[int, list[Lateral]] = {}
    for lat in lats.values():
        if lat.seg.parent_segment is None or lat.ratio < p.crowded_min_ratio or lat.seg.order < p.crowded_min_order:
            continue
        by_axis.setdefault(ctx.axis_start(lat.seg.parent_segment), []).append(lat)
    for group in by_axis.values():
        group.sort(key=lambda lat: (ctx.topo.depth[lat.junction], lat.seg.id))
        for a, b in zip(group, group[1:], strict=False):
            gap = float(abs(ctx.topo.depth[b.junction] - ctx.topo.depth[a.junction]))
            daz = abs((a.azimuth - b.azimuth + 180.0) % 360.0 - 180.0)
            if gap < p.crowded_min_spacing and daz <= p.crowded_max_azimuth_diff_deg:
                weaker = min((a, b), key=lambda lat: (lat.base_diameter, -ctx.topo.depth[lat.junction], -lat.seg.id))
                other = b if weaker is a else a
                _add(hits, weaker.seg.id, RuleHit(
                    rule="crowded", measured=gap, threshold=p.crowded_min_spacing, comparison="<", unit="m",
                    other_segment=other.seg.id, detail=f"{gap * 100:.0f} cm from segment {other.seg.id} on the same side ({daz:.0f} deg apart)"))
    return hits


def _lca_depth(ctx: Context, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Depth (path length from the root) of the lowest common ancestor of node pairs (binary lifting)."""
    t = ctx.topo
    n = len(t.ids)
    parent = np.where(t.parent >= 0, t.parent, np.arange(n))
    level = np.zeros(n, dtype=np.int64)
    order = np.argsort(t.depth, kind="stable")  # parents are shallower than children
    for k in order:
        if t.parent[k] >= 0:
            level[k] = level[t.parent[k]] + 1
    up = [parent]
    for _ in range(max(1, int(level.max()).bit_length())):
        up.append(up[-1][up[-1]])
    a, b = a.copy(), b.copy()
    swap = level[a] < level[b]
    a[swap], b[swap] = b[swap], a[swap].copy()
    diff = level[a] - level[b]
    for k in range(len(up)):
        m = ((diff >> k) & 1).astype(bool)
        a[m] = up[k][a[m]]
    for k in reversed(range(len(up))):
        m = up[k][a] != up[k][b]
        a[m], b[m] = up[k][a[m]], up[k][b[m]]
    lca = np.where(a == b, a, up[0][a])
    return t.depth[lca]


def _up_to_depth(t, nodes: np.ndarray, depth: np.ndarray) -> np.ndarray:
    """For each node, its first ancestor (or itself) no deeper than the given depth."""
    out = np.asarray(nodes, dtype=np.int64).copy()
    for n, d in enumerate(depth):
        v = int(out[n])
        while t.parent[v] >= 0 and t.depth[v] > d:
            v = int(t.parent[v])
        out[n] = v
    return out


def _stub(ctx: Context, sid: int, p: PruningParams, seen: dict[int, bool]) -> bool:
    if sid not in seen:
        lat = ctx.lateral(sid) if sid != 0 else None
        seen[sid] = lat is not None and ctx.stubby(lat, p.min_slenderness)
    return seen[sid]


def crossing(ctx: Context, lats: dict[int, Lateral], p: PruningParams, step: float = 0.02) -> Hits:
    """Pairs of branch pieces closer than their radii plus a gap, near in space but far along the tree;
    and laterals the graph split where they cross another branch (:func:`crossing_through`)."""
    t = ctx.topo
    child = np.flatnonzero(t.parent >= 0)
    par = t.parent[child]
    seg_len = np.linalg.norm(t.pos[child] - t.pos[par], axis=1)
    # An edge much longer than the node spacing bridges a hole in the cloud: its straight line is a
    # guess, and a contact seen only on a guess is no evidence of rubbing.
    solid = seg_len <= BRIDGE_EDGE
    child, par, seg_len = child[solid], par[solid], seg_len[solid]
    if len(child) == 0:
        return {}
    n_samples = np.maximum(1, np.ceil(seg_len / step).astype(int))
    edge = np.repeat(np.arange(len(child)), n_samples)
    frac = (np.concatenate([np.arange(k) for k in n_samples]) + 0.5) / n_samples[edge]
    a, b = t.pos[par[edge]], t.pos[child[edge]]
    pts = a + frac[:, None] * (b - a)
    rad = ctx.radius[par[edge]] * (1 - frac) + ctx.radius[child[edge]] * frac
    depth = t.depth[par[edge]] + frac * seg_len[edge]
    reach = 2 * float(rad.max()) + p.crossing_gap
    pairs = cKDTree(pts).query_pairs(reach, output_type="ndarray")
    if len(pairs) == 0:
        return {}
    i, j = pairs[:, 0], pairs[:, 1]
    dist = np.linalg.norm(pts[i] - pts[j], axis=1)
    clear = dist - rad[i] - rad[j]
    close = clear < p.crossing_gap
    # the branch (lateral axis) each edge belongs to
    of_segment = {sid: ctx.axis_start(sid) for sid in ctx.segments}
    axis = np.array([of_segment[int(ctx.seg_of[c])] for c in child])
    inside = dist + np.minimum(rad[i], rad[j]) <= np.maximum(rad[i], rad[j])
    if inside.any():
        # A stretch of one branch lying wholly inside another's wood is that wood, split off in the
        # graph (a strand of a thick limb), not a branch passing it: none of its pairs with that
        # branch count. (Nodes at a real contact may nearly coincide; their bark still sticks out.)
        ai, aj = axis[edge[i]], axis[edge[j]]
        wood = {*zip(i[inside].tolist(), aj[inside].tolist(), strict=True), *zip(j[inside].tolist(), ai[inside].tolist(), strict=True)}
        close &= np.array([(a, y) not in wood and (b, x) not in wood
                           for a, b, x, y in zip(i.tolist(), j.tolist(), ai.tolist(), aj.tolist(), strict=True)], dtype=bool)
    i, j, dist, clear = i[close], j[close], dist[close], clear[close]
    if len(i) == 0:
        return {}
    lca = _lca_depth(ctx, child[edge[i]], child[edge[j]])
    path = depth[i] + depth[j] - 2 * lca
    far = (path >= p.crossing_min_path) & (path >= p.crossing_path_ratio * dist)
    i, j, clear, lca = i[far], j[far], clear[far], lca[far]
    if p.crossing_min_convergence > 0 and len(i):
        # Rubbing branches came together: halfway back to their common fork they were further apart.
        # The arms of a narrow fork of thick branches stay within their radii plus the gap for a
        # while and pass the path test; they are as close or closer halfway back.
        ma = _up_to_depth(t, child[edge[i]], (depth[i] + lca) / 2)
        mb = _up_to_depth(t, child[edge[j]], (depth[j] + lca) / 2)
        halfway = np.linalg.norm(t.pos[ma] - t.pos[mb], axis=1) - ctx.radius[ma] - ctx.radius[mb]
        came = halfway >= clear + p.crossing_min_convergence
        i, j, clear = i[came], j[came], clear[came]
    hits: Hits = {}
    best: dict[int, dict[int, float]] = {}  # victim -> other -> smallest clearance
    stubs: dict[int, bool] = {}
    for ii, jj, c in zip(i, j, clear, strict=True):
        sa, sb = int(axis[edge[ii]]), int(axis[edge[jj]])
        if sa == sb or _stub(ctx, sa, p, stubs) or _stub(ctx, sb, p, stubs):
            # a stub is its parent's own wood split off at a fork in the graph (a strand of a thick
            # limb beside another): no branch to rub, and no evidence of a branch rubbing
            continue
        # The thinner branch at the contact goes; never the trunk or what continues it.
        cands = [(rad[ii], sa, sb), (rad[jj], sb, sa)]
        cands = [c_ for c_ in cands if c_[1] != 0 and c_[1] in lats and lats[c_[1]].seg.order >= p.crossing_min_order]
        if not cands:
            continue
        _, victim, other = min(cands, key=lambda x: (round(float(x[0]), 5), -x[1]))
        partners = best.setdefault(victim, {})
        partners[int(other)] = min(float(c), partners.get(int(other), np.inf))
    for victim, partners in sorted(best.items()):
        # one hit, for the closest partner; the others stay on record for when that one is cut anyway
        ranked = [RuleHit(rule="crossing", measured=c, threshold=p.crossing_gap, comparison="<", unit="m",
                          other_segment=o, detail=f"{max(c, 0.0) * 100:.1f} cm of clearance to segment {o}")
                  for c, o in sorted((c, o) for o, c in partners.items())]
        ctx.pair_partners[("crossing", victim)] = ranked
        _add(hits, victim, ranked[0])
    for sid, through in crossing_through(ctx, lats, p).items():
        hits.setdefault(sid, through)
    return hits


#: A lateral's tip aims at the far piece's base within this angle, and the piece goes on within
#: ``THROUGH_ALIGN_DEG`` of the tip's direction: a straight branch passing another (a planted or
#: natural crossing branch bends by a few degrees over the contact, a fork's arms by 20 deg and more).
THROUGH_AIM_DEG = 35.0
THROUGH_ALIGN_DEG = 30.0
#: Directions are taken over this much of the tip's and the piece's axes, m (three or four nodes).
THROUGH_SPAN = 0.08


def _direction_along(t, start: np.ndarray, nodes: list[int], span: float) -> np.ndarray | None:
    """Unit vector from ``start`` to the point ``span`` along ``nodes`` (None when they reach less far)."""
    pts = np.vstack([start[None], t.pos[nodes]])
    run = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    if run[-1] < span:
        return None
    d = pts[int(np.searchsorted(run, span))] - start
    n = np.linalg.norm(d)
    return d / n if n > 1e-9 else None


def crossing_through(ctx: Context, lats: dict[int, Lateral], p: PruningParams) -> Hits:
    """Crossings the graph split at the contact: a lateral's tip aims at another branch, and a piece
    hanging from that branch just beyond goes on in the tip's line (the crossing branch's far part,
    reached through the contact).

    The lateral whose tip it is goes (its far part hangs from the branch it crosses, which stays).
    """
    gap = p.crossing_through_gap or 0.0
    if gap <= 0:
        return {}
    t = ctx.topo
    aim, align = np.cos(np.radians(THROUGH_AIM_DEG)), np.cos(np.radians(THROUGH_ALIGN_DEG))
    pieces = [s for s in ctx.segments.values()
              if s.id != 0 and s.nodes and not s.continues_parent and s.junction_node is not None and s.parent_segment is not None]
    if not pieces:
        return {}
    base = np.array([t.pos[t.index[s.junction_node]] for s in pieces])
    hits: Hits = {}
    for sid, lat in sorted(lats.items()):
        if lat.seg.order < p.crossing_min_order or len(lat.axis_nodes) < 2:
            continue
        tip = lat.axis_nodes[-1]
        back = _direction_along(t, t.pos[tip], lat.axis_nodes[::-1][1:], THROUGH_SPAN)
        if back is None:
            continue
        ahead = base - t.pos[tip]
        dist = np.linalg.norm(ahead, axis=1)
        near = np.flatnonzero((dist <= gap) & (dist > 1e-9) & (ahead @ -back >= aim * dist))
        own = set(ctx.removed(sid))
        for k in near[np.argsort(dist[near], kind="stable")]:
            s = pieces[k]
            host = ctx.axis_start(s.parent_segment)
            if host == sid or ctx.chain[s.id][0] in own or ctx.axis_start(s.id) == sid:
                continue
            d = _direction_along(t, base[k], ctx.axis_nodes(s.id), THROUGH_SPAN)
            if d is None or d @ -back < align:
                continue
            _add(hits, sid, RuleHit(
                rule="crossing", measured=float(dist[k]), threshold=gap, comparison="<=", unit="m",
                other_segment=int(s.parent_segment),
                detail=f"its tip aims at segment {s.parent_segment}, {dist[k] * 100:.0f} cm short of segment {s.id} "
                f"hanging from it in the tip's line (the far part of the crossing branch)",
            ))
            break
    return hits


RULES = {
    "water_sprout": water_sprout,
    "competing": competing,
    "codominant": codominant,
    "inward": inward,
    "crossing": crossing,
    "narrow_crotch": narrow_crotch,
    "crowded": crowded,
    "hanger": hanger,
}
