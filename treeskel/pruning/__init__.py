"""Pruning candidates from a skeleton graph with geometry: explicit rules, named profiles, a season cap.

:func:`find_candidates` runs every enabled rule of :mod:`treeskel.pruning.rules` on the graph's
lateral branches, turns each branch that fired at least one rule into a cut at its collar, drops
cuts made redundant by a cut further down the same branch, scores them, and selects by priority
until the season's share of the crown's wood volume is used up. Everything is deterministic: ties
are broken by segment id.
"""

from __future__ import annotations

from treeskel.errors import ParameterError, TreeskelError
from treeskel.params import PipelineParams, PruningParams
from treeskel.pruning.context import Context
from treeskel.pruning.rules import RULES
from treeskel.schema import PruningCandidate, PruningReport, RuleHit, TreeGraph

__all__ = ["find_candidates", "priority"]

#: Laterals whose parent runs down into their fork steeper than this are not judged, deg.
DOWNWARD_PARENT_DEG = -15.0
#: Laterals more than this times their parent's diameter are not judged (pipe model: a child is at
#: most about as thick as its parent; fitted radii at forks allow some slack).
MAX_PLAUSIBLE_RATIO = 1.3
#: Laterals with another leaving the same spot of their parent at least this close to straight
#: opposite (cosine; about 25 deg off a straight line) are not judged: see :func:`_not_judged`.
#: (0.75 left 10 planted defects unjudged on 168 pruning trees looked at, beside natural side
#: branches leaving opposite them, and kept out no false candidate more than 0.9 does.)
THROUGH_MIN_COS = 0.9
#: Laterals leaving their parent's line by at most this, deg, while the child carrying it on leaves it
#: by more than ``CARRIER_TURN_DEG`` (the geometry's default continuation angle: a child turning
#: further carries the parent on only as its one long child) are not judged: see :func:`_not_judged`.
STRAIGHT_ON_DEG = 15.0
CARRIER_TURN_DEG = 45.0

#: How far past its threshold a measure must be to double a rule's contribution, per unit.
EXCESS_SCALE = {"deg": 30.0, "ratio": 0.5, "m": 0.05}


def priority(hits: list[RuleHit], weights: dict[str, float]) -> float:
    """Sum over the fired rules of ``weight * (1 + min(1, excess / scale))``.

    A rule that barely fires counts its weight once; one far past its threshold counts up to twice.

    Examples
    --------
    >>> h = RuleHit(rule="hanger", measured=-60, threshold=-30, comparison="<=", unit="deg")
    >>> priority([h], {"hanger": 1.0})
    2.0
    """
    total = 0.0
    for h in hits:
        excess = abs(h.measured - h.threshold) / EXCESS_SCALE.get(h.unit, 1.0)
        total += weights.get(h.rule, 1.0) * (1.0 + min(1.0, excess))
    return round(total, 6)


def _params(params) -> PruningParams:
    if params is None:
        return PruningParams()
    if isinstance(params, PipelineParams):
        return params.pruning
    if isinstance(params, PruningParams):
        return params
    if isinstance(params, dict):
        try:
            return PruningParams.model_validate(params)
        except ValueError as err:
            raise ParameterError(f"invalid pruning parameters: {err}") from err
    raise TreeskelError(f"find_candidates() takes PruningParams, not {type(params).__name__}")


def _not_judged(ctx: Context, lat, p: PruningParams) -> str | None:
    """Why a lateral is not judged (None: it is)."""
    if lat.parent_elevation < DOWNWARD_PARENT_DEG:
        # A graph rooted at the trunk base that runs downward into a fork has usually entered
        # the branch from above (a path through a contact or a hole); what hangs off it is not
        # judged. A real downward parent is a hanger, whose own cut removes everything on it.
        return "whose parent runs downward into the fork"
    if ctx.stubby(lat, p.min_slenderness):
        # direction, crotch angle and diameter ratio of a piece a few diameters long come from
        # the fork's own geometry, not from a branch
        return "shorter than min_slenderness diameters"
    if lat.ratio > MAX_PLAUSIBLE_RATIO:
        # against the pipe model: the graph runs the wrong way here
        return f"over {MAX_PLAUSIBLE_RATIO} times their parent's diameter"
    if ctx.straightest_opposite(lat.seg.id)[0] >= THROUGH_MIN_COS:
        # Two side branches leaving one spot of a branch in a straight line are one branch passing
        # through a contact with it, reached there along the branch it touches (the contact stage
        # hangs such a branch back from its base where it finds its other piece). Its junction and
        # its direction there are the contact's, not a fork's. At a real fork the two side branches
        # diverge by the sum of their junction angles, far from straight on.
        return "running straight on through their parent's fork (a branch crossing it, reached at the contact)"
    carrier = ctx.carrier(lat)
    if (carrier is not None and lat.seg.parent_segment != 0 and not ctx.topo.is_trunk[lat.junction]
            and lat.junction_angle <= STRAIGHT_ON_DEG and ctx.lateral(carrier).junction_angle > CARRIER_TURN_DEG):
        # The parent goes straight on into this lateral while the child taken to carry it on turns
        # away: the carrier was chosen for its reach or wood, a limb the graph reached through a
        # contact with the parent's end (often thicker than the parent). The lateral is the parent's
        # own line, and its crotch angle and diameter ratio are the parent's with itself.
        return "going straight on where the child carrying their parent on turns away"
    if ctx.support(lat) < p.min_support:
        # clusters strung across a gap, not a scanned branch
        return "carrying fewer points than min_support"
    return None


def _resolve_pairs(ctx: Context, hits: dict[int, list[RuleHit]], cuttable: set[int]) -> dict[int, list[RuleHit]]:
    """Hits without the pair rules' verdicts that another cut settles.

    A pair rule (crossing, crowded) picks one of two branches to go so that the other can stay. When
    the one that stays is cut anyway (for a rule of its own, or inside a branch that is, and not too
    thick to cut: ``cuttable``), the pair is settled by that cut and the first branch has no reason
    left to go from this rule.
    """
    own = {sid for sid, hs in hits.items() if sid in cuttable and any(h.other_segment is None for h in hs)}
    removed = set()
    for sid in own:
        removed.update(int(k) for k in ctx.removed(sid))
    out: dict[int, list[RuleHit]] = {}
    for sid, hs in hits.items():
        left = []
        for h in hs:
            if h.other_segment is None or ctx.chain[h.other_segment][0] not in removed:
                left.append(h)
                continue
            # a rule that found several partners stands on the closest one that stays
            stays = [o for o in ctx.pair_partners.get((h.rule, sid), []) if ctx.chain[o.other_segment][0] not in removed]
            if stays:
                left.append(stays[0])
        if left:
            out[sid] = left
    return out


def find_candidates(graph: TreeGraph, params: PruningParams | PipelineParams | dict | None = None) -> PruningReport:
    """Scored pruning cuts for a tree.

    Parameters
    ----------
    graph : TreeGraph
        A graph with radii and segments (the output of :func:`treeskel.geometry.measure`).
    params : PruningParams, PipelineParams or dict, optional
        The profile and any overrides; defaults to the ``meadow_high_stem`` profile.

    Returns
    -------
    PruningReport
        Candidates ordered by priority (id 1 first), each with its cut at the collar in the input
        frame, the removed node ids, the diameter at the cut, the removed volume, the rules that
        fired and whether it fits this season's cap.

    Examples
    --------
    >>> from treeskel.pruning.examples import sprout_tree
    >>> report = find_candidates(sprout_tree())
    >>> [h.rule for h in report.candidates[0].rules]
    ['water_sprout']
    """
    p = _params(params)
    ctx = Context(graph)
    lats = {}
    skipped: dict[str, int] = {}
    for sid in sorted(ctx.segments):
        seg = ctx.segments[sid]
        if sid == 0 or seg.continues_parent:
            continue
        lat = ctx.lateral(sid)
        if lat is None or ctx.reach(sid) < p.min_branch_length:
            continue
        why = _not_judged(ctx, lat, p)
        if why is not None:
            skipped[why] = skipped.get(why, 0) + 1
            continue
        lats[sid] = lat
    hits: dict[int, list[RuleHit]] = {}
    for name in p.rules:
        for sid, hs in RULES[name](ctx, lats, p).items():
            hits.setdefault(sid, []).extend(hs)
    warnings: list[str] = []
    if skipped:
        reasons = "; ".join(f"{n} {why}" for why, n in sorted(skipped.items(), key=lambda kv: (-kv[1], kv[0])))
        warnings.append(f"{sum(skipped.values())} branch(es) not judged, the graph around their fork being implausible: {reasons}")
    # A cut inside a branch that is cut anyway is redundant: keep the one nearest the trunk.
    fired = sorted(hits)
    removed_by = {sid: set(ctx.removed(sid)) for sid in fired}
    kept = []
    drafts, too = [], {}
    for sid in fired:
        lat = lats[sid]
        p_lev, d_lev, diameter = ctx.cut(lat, p.collar_offset)
        if diameter > p.max_cut_diameter or diameter < p.min_diameter:
            too[sid] = diameter > p.max_cut_diameter
            continue
        drafts.append((sid, lat, p_lev, d_lev, diameter))
    hits = _resolve_pairs(ctx, hits, {d[0] for d in drafts})
    drafts = [d for d in drafts if d[0] in hits]
    too_thick = sum(thick for sid, thick in too.items() if sid in hits)
    too_thin = sum(not thick for sid, thick in too.items() if sid in hits)
    live = {d[0] for d in drafts}
    for sid, lat, p_lev, d_lev, diameter in drafts:
        base = ctx.chain[sid][0]
        if any(o != sid and base in removed_by[o] for o in live):
            continue
        kept.append((sid, lat, p_lev, d_lev, diameter))
    if too_thick:
        warnings.append(f"{too_thick} branch(es) matched a rule but are thicker than max_cut_diameter "
                        f"{p.max_cut_diameter:.2f} m at the cut; left for a decision on site")
    if too_thin:
        warnings.append(f"{too_thin} branch(es) matched a rule but are thinner than min_diameter at the cut")
    scored = []
    for sid, lat, p_lev, d_lev, diameter in kept:
        rules = sorted(hits[sid], key=lambda h: p.rules.index(h.rule))
        scored.append((priority(rules, p.weights), sid, lat, p_lev, d_lev, diameter, rules))
    scored.sort(key=lambda x: (-x[0], x[1]))
    cap = p.season_cap_share * ctx.crown_volume
    used = 0.0
    candidates = []
    for rank, (prio, sid, _lat, p_lev, d_lev, diameter, rules) in enumerate(scored, start=1):
        volume = ctx.removed_volume(sid)
        selected = used + volume <= cap + 1e-12
        if selected:
            used += volume
        cut_xyz, cut_dir = ctx.to_input(p_lev, d_lev)
        candidates.append(PruningCandidate(
            id=rank, segment=sid, cut_xyz=cut_xyz, cut_normal=cut_dir,
            removed_nodes=sorted(int(ctx.topo.ids[k]) for k in ctx.removed(sid)),
            diameter_at_cut=diameter, removed_volume=volume, rules=rules, priority=prio, selected=selected,
        ))
    deferred = sum(not c.selected for c in candidates)
    if deferred:
        warnings.append(f"{deferred} cut(s) deferred to a later season by the {p.season_cap_share:.0%} volume cap")
    return PruningReport(
        profile=p.profile, parameters=p.model_dump(mode="json"), crown_volume=ctx.crown_volume,
        season_cap_share=p.season_cap_share, selected_volume=used, candidates=candidates, warnings=warnings,
    )
