"""Pruning rules on hand-made trees: each rule fires on its case and not on a control; cuts, cap, profiles."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from treeskel.errors import ParameterError, TreeskelError
from treeskel.geometry import describe
from treeskel.params import PRUNING_PROFILES, PRUNING_RULES, PipelineParams, PruningParams
from treeskel.pruning import find_candidates, priority
from treeskel.pruning.examples import TreeBuilder, scaffold_tree, sprout_tree, unit_direction
from treeskel.schema import Edge, Node, PruningReport, RuleHit, TreeGraph


def _tree_with(add, n_scaffolds=3):
    """A scaffold tree plus whatever ``add(builder, scaffolds)`` grows; returns (graph, added node ids)."""
    b, sc = scaffold_tree(n=n_scaffolds)
    added = add(b, sc)
    return b.graph(), added


def _fired(graph, only=None, **over):
    params = PruningParams(rules=(only,) if only else None, **over)
    report = find_candidates(graph, params)
    return report, {h.rule for c in report.candidates for h in c.rules}


def _candidate_on(report, node_ids):
    first = set(node_ids)
    return [c for c in report.candidates if first & set(c.removed_nodes)]


CASES = {
    # rule: (defect grown on scaffold 0, a control that must not fire that rule)
    "water_sprout": (
        lambda b, sc: b.branch(b.along(sc[0], 1.0), elevation=85, azimuth=0, length=1.0, r0=0.012, r1=0.008),
        lambda b, sc: b.branch(b.along(sc[0], 1.0), elevation=55, azimuth=30, length=1.0, r0=0.012, r1=0.008),
    ),
    "competing": (
        lambda b, sc: b.branch(b.along(sc[0], 1.0), elevation=40, azimuth=40, length=1.2, r0=0.03, r1=0.015),
        lambda b, sc: b.branch(b.along(sc[0], 1.0), elevation=40, azimuth=40, length=1.2, r0=0.013, r1=0.01),
    ),
    "codominant": (
        lambda b, sc: b.branch(b.along(sc[0], 1.0), elevation=45, azimuth=20, length=1.2, r0=0.036, r1=0.02),
        lambda b, sc: b.branch(b.along(sc[0], 1.0), elevation=45, azimuth=20, length=1.2, r0=0.02, r1=0.012),
    ),
    "inward": (
        lambda b, sc: b.branch(b.along(sc[0], 1.8), elevation=10, azimuth=180, length=0.7, r0=0.013, r1=0.01),
        lambda b, sc: b.branch(b.along(sc[0], 1.8), elevation=10, azimuth=80, length=0.7, r0=0.013, r1=0.01),
    ),
    "narrow_crotch": (
        lambda b, sc: b.branch(b.along(sc[0], 1.0), elevation=45, azimuth=8, length=1.0, r0=0.03, r1=0.015),
        lambda b, sc: b.branch(b.along(sc[0], 1.0), elevation=45, azimuth=70, length=1.0, r0=0.03, r1=0.015),
    ),
    "hanger": (
        lambda b, sc: b.branch(b.along(sc[0], 1.5), elevation=-50, azimuth=20, length=0.7, r0=0.013, r1=0.01),
        lambda b, sc: b.branch(b.along(sc[0], 1.5), elevation=-10, azimuth=20, length=0.7, r0=0.013, r1=0.01),
    ),
}


@pytest.mark.parametrize("rule", sorted(CASES))
def test_rule_fires_on_its_case_and_not_on_control(rule):
    grow, control = CASES[rule]
    g, added = _tree_with(grow)
    report, fired = _fired(g, rule)
    assert rule in fired
    hits = _candidate_on(report, added)
    assert len(hits) == 1 and hits[0].rules[0].rule == rule
    g0, _ = _tree_with(control)
    _, fired0 = _fired(g0, rule)
    assert rule not in fired0
    # the plain scaffold tree is clean under every rule
    g1, _ = _tree_with(lambda b, sc: [])
    assert find_candidates(g1).candidates == []


def _crossing_tree(clearance):
    def add(b, sc):
        # a lateral from scaffold 0 (azimuth 0) toward scaffold 1 (azimuth 120), ending beside its axis
        start = b.along(sc[0], 0.9)
        target_node = b.along(sc[1], 1.1)
        r_target = b.nodes[target_node].radius
        r_lat = 0.012
        end = b.pos[target_node] + np.array([0, 0, r_target + r_lat + clearance])
        v = end - b.pos[start]
        length = float(np.linalg.norm(v)) + 0.15  # reaches a little past the scaffold
        el = float(np.degrees(np.arcsin(v[2] / np.linalg.norm(v))))
        az = float(np.degrees(np.arctan2(v[1], v[0])))
        return b.branch(start, elevation=el, azimuth=az, length=length, r0=r_lat, r1=0.01)
    return _tree_with(add)


def test_crossing_fires_on_touching_branches_only():
    g, added = _crossing_tree(0.005)
    report, fired = _fired(g, "crossing")
    hits = _candidate_on(report, added)
    assert "crossing" in fired and len(hits) == 1
    assert hits[0].rules[0].measured < 0.03  # clearance below the gap
    g0, _ = _crossing_tree(0.15)
    _, fired0 = _fired(g0, "crossing")
    assert "crossing" not in fired0


def _strand_tree(offset: float):
    """A lateral from scaffold 0 whose last 30 cm, reached across a hole (one long edge), run along
    scaffold 1 ``offset`` above its axis; returns (graph, the lateral's node ids)."""
    def add(b, sc):
        base = b.along(sc[0], 0.9)
        out = b.branch(base, elevation=20, azimuth=60, length=0.4, r0=0.014, r1=0.013)
        a, z = b.pos[b.along(sc[1], 1.0)], b.pos[b.along(sc[1], 1.3)]
        prev = out[-1]
        for f in np.linspace(0, 1, 7):
            prev = b._add(a + f * (z - a) + [0, 0, offset], "branch", 0.012, 1, prev)
            out.append(prev)
        return out
    return _tree_with(add)


def test_a_branch_lying_inside_another_is_no_crossing():
    # the strand wholly inside the scaffold's wood: in a graph that is the scaffold's own wood split
    # off, not a branch rubbing it; 5 mm clear of its bark it is a crossing
    b, sc = scaffold_tree(n=3)
    r = b.nodes[b.along(sc[1], 1.0)].radius
    g, added = _strand_tree(0.5 * r)
    _, fired = _fired(g, "crossing", crossing_min_convergence=0, crossing_through_gap=0)
    assert "crossing" not in fired
    g, added = _strand_tree(r + 0.012 + 0.005)
    report, fired = _fired(g, "crossing", crossing_min_convergence=0, crossing_through_gap=0)
    assert "crossing" in fired and _candidate_on(report, added)


def _split_crossing_tree(short=0.15, piece_turn=0.0, piece_length=0.3):
    """A lateral from scaffold 0 aimed at scaffold 1's axis, ending ``short`` before it, and its far
    part hanging from scaffold 1 there (as the graph leaves a crossing branch it reached through the
    contact), turned ``piece_turn`` deg in azimuth from the lateral's line."""
    def add(b, sc):
        start, target = b.along(sc[0], 0.9), b.along(sc[1], 1.1)
        v = b.pos[target] - b.pos[start]
        el = float(np.degrees(np.arcsin(v[2] / np.linalg.norm(v))))
        az = float(np.degrees(np.arctan2(v[1], v[0])))
        lateral = b.branch(start, elevation=el, azimuth=az, length=float(np.linalg.norm(v)) - short, r0=0.012, r1=0.011)
        piece = b.branch(target, elevation=el, azimuth=az + piece_turn, length=piece_length, r0=0.011, r1=0.01, leading=2)
        return lateral, piece
    b, sc = scaffold_tree()
    lateral, piece = add(b, sc)
    return b.graph(), lateral, piece


def test_a_crossing_split_at_the_contact_is_seen_through_it():
    g, lateral, piece = _split_crossing_tree()
    report, fired = _fired(g, "crossing", crossing_through_gap=0)
    assert "crossing" not in fired  # 15 cm short of the scaffold: never close, and the piece hangs from it
    report, fired = _fired(g, "crossing")
    (hit,) = _candidate_on(report, lateral)
    assert set(lateral) <= set(hit.removed_nodes) and not set(piece) & set(hit.removed_nodes)
    (rule,) = hit.rules
    assert rule.rule == "crossing" and rule.measured == pytest.approx(0.15, abs=0.01) and rule.threshold == 0.3
    assert "in the tip's line" in rule.detail
    # controls: the piece turns away from the lateral's line, it is too far, it is too short to show a line
    for g0, _, _ in (_split_crossing_tree(piece_turn=60), _split_crossing_tree(short=0.45), _split_crossing_tree(piece_length=0.05)):
        assert "crossing" not in _fired(g0, "crossing")[1]
    assert PruningParams().crossing_through_gap == 0.3
    assert PruningParams(profile="central_leader").crossing_through_gap == 0.3


def test_a_stub_is_no_crossing_partner():
    # a lateral from scaffold 0 whose end passes 5 mm above the tip of a stub on scaffold 1 (15 cm
    # long, 5 cm thick: under min_slenderness diameters, the parent's own wood split off at a fork
    # in the graph), clear of scaffold 1's own bark
    def add(b, sc):
        stub = b.branch(b.along(sc[1], 1.1), elevation=85, azimuth=120, length=0.15, r0=0.025, r1=0.025, leading=2)
        start, r_lat = b.along(sc[0], 0.9), 0.012
        end = b.pos[stub[-1]] + np.array([0, 0, 0.025 + r_lat + 0.005])
        v = end - b.pos[start]
        el = float(np.degrees(np.arcsin(v[2] / np.linalg.norm(v))))
        az = float(np.degrees(np.arctan2(v[1], v[0])))
        return b.branch(start, elevation=el, azimuth=az, length=float(np.linalg.norm(v)) + 0.15, r0=r_lat, r1=0.01)

    g, added = _tree_with(add)
    report, fired = _fired(g, "crossing")
    assert "crossing" not in fired
    report, fired = _fired(g, "crossing", min_slenderness=0)
    assert "crossing" in fired and len(_candidate_on(report, added)) == 1


def _hanger_beside(azimuth: float, length: float, r0: float = 0.013, r1: float = 0.01, elevation: float = 40):
    """``_tree_with`` growth: a hanger 1.5 m out on scaffold 0 and, from the same node, a branch
    rising at ``elevation`` deg toward ``azimuth``; returns the hanger's nodes."""
    def add(b, sc):
        j = b.along(sc[0], 1.5)
        b.branch(j, elevation=elevation, azimuth=azimuth, length=length, r0=r0, r1=r1)
        return b.branch(j, elevation=-40, azimuth=20, length=0.7, r0=0.013, r1=0.01)
    return add


def test_laterals_running_straight_through_a_fork_are_not_judged():
    # a branch passing through a contact with a scaffold, reached there: two pieces leave one spot of
    # the scaffold in a straight line, one hanging down-outward, the other heading up and in
    g, added = _tree_with(_hanger_beside(azimuth=200, length=0.6))
    report = find_candidates(g, PruningParams(rules=("hanger", "inward")))
    assert not _candidate_on(report, added)
    assert any("straight on through" in w for w in report.warnings)
    # the same hanger beside a lateral leaving the spot at a fork's usual angles is judged, so is one
    # with a side branch leaving 30 deg off straight opposite (cosine 0.87: side branches on either
    # side of a scaffold), and so is the hanger with a 6 cm knob opposite it: too short for a direction
    for beside in (_hanger_beside(azimuth=110, length=0.6), _hanger_beside(azimuth=200, length=0.6, elevation=10),
                   _hanger_beside(azimuth=200, length=0.06, r0=0.01, r1=0.008)):
        g, added = _tree_with(beside)
        report = find_candidates(g, PruningParams(rules=("hanger",)))
        assert [h.rule for c in _candidate_on(report, added) for h in c.rules] == ["hanger"]


def test_the_arms_of_a_narrow_fork_are_not_crossing():
    # two thick laterals from one node, 12 deg apart: their bark stays within 3 cm for half a metre,
    # far enough along the tree to pass the path test, but they never came together
    def fork(b, sc):
        j = b.along(sc[0], 1.0)
        b.branch(j, elevation=20, azimuth=90, length=0.9, r0=0.03, r1=0.02)
        return b.branch(j, elevation=32, azimuth=90, length=0.9, r0=0.03, r1=0.02)

    g, _ = _tree_with(fork)
    _, fired = _fired(g, "crossing", crossing_min_convergence=0)
    assert "crossing" in fired
    _, fired = _fired(g, "crossing")
    assert "crossing" not in fired
    # a branch aimed at a scaffold from another still is
    _, fired = _fired(_crossing_tree(0.005)[0], "crossing", crossing_min_convergence=0.1)
    assert "crossing" in fired


def test_crowded_fires_on_close_same_side_laterals():
    def close(b, sc):
        b.branch(b.along(sc[0], 1.0), elevation=50, azimuth=40, length=0.8, r0=0.016, r1=0.01)
        return b.branch(b.along(sc[0], 1.1), elevation=50, azimuth=50, length=0.8, r0=0.014, r1=0.01)

    def apart(b, sc):
        b.branch(b.along(sc[0], 0.6), elevation=50, azimuth=40, length=0.8, r0=0.016, r1=0.01)
        return b.branch(b.along(sc[0], 1.3), elevation=50, azimuth=50, length=0.8, r0=0.014, r1=0.01)

    g, thinner = _tree_with(close)
    report, fired = _fired(g, "crowded")
    assert "crowded" in fired
    (c,) = report.candidates
    assert thinner[0] in c.removed_nodes  # the thinner of the two goes
    _, fired0 = _fired(_tree_with(apart)[0], "crowded")
    assert "crowded" not in fired0


def test_a_pair_rule_is_settled_when_the_branch_that_stays_is_cut_anyway():
    def close(b, sc):
        hanger = b.branch(b.along(sc[0], 1.0), elevation=-50, azimuth=40, length=0.8, r0=0.016, r1=0.01)
        thinner = b.branch(b.along(sc[0], 1.1), elevation=50, azimuth=50, length=0.8, r0=0.014, r1=0.01)
        return hanger, thinner

    g, (hanger, thinner) = _tree_with(close)
    alone, _ = _fired(g, "crowded")  # the control: crowded alone takes the thinner, naming the other
    (c,) = alone.candidates
    assert thinner[0] in c.removed_nodes
    (hit,) = c.rules
    seg_of = {n: s.id for s in g.segments for n in s.nodes}
    assert hit.other_segment == seg_of[hanger[0]]
    both = find_candidates(g, PruningParams(rules=("crowded", "hanger")))
    (c,) = both.candidates  # the hanger goes for a rule of its own: the thinner may stay
    assert hanger[0] in c.removed_nodes and [h.rule for h in c.rules] == ["hanger"]
    assert not _candidate_on(both, thinner)
    # a cut too thick to make settles nothing
    kept = find_candidates(g, PruningParams(rules=("crowded", "hanger"), max_cut_diameter=0.03))
    assert [[h.rule for h in c.rules] for c in kept.candidates] == [["crowded"]]
    assert thinner[0] in kept.candidates[0].removed_nodes


def test_of_two_rivals_at_a_fork_with_no_carrier_the_one_reaching_furthest_is_kept():
    # The scaffold ends in two arms that both leave its line (over 45 deg): neither carries it on.
    # The thicker one is the shorter: a competitor can outgrow the lead in diameter, not in reach.
    def fork(b, sc):
        end = sc[1][-1]  # (the first scaffold, from the stem top, carries the stem on: order 1 beyond)
        lead = b.branch(end, elevation=80, azimuth=120, length=1.5, r0=0.016, r1=0.008, leading=2)
        rival = b.branch(end, elevation=30, azimuth=190, length=1.1, r0=0.018, r1=0.01, leading=2)
        return lead, rival

    g, (lead, rival) = _tree_with(fork)
    segs = {n: s for s in g.segments for n in s.nodes}
    assert not segs[lead[0]].continues_parent and not segs[rival[0]].continues_parent
    report, _ = _fired(g, "competing")
    (c,) = report.candidates
    assert rival[0] in c.removed_nodes and lead[0] not in c.removed_nodes


def test_a_crossing_settled_with_one_partner_stands_on_the_next():
    # V rubs scaffold 1 and, closer, a thicker hanger P from scaffold 1: the hanger goes, V still rubs.
    b, sc = scaffold_tree(n=3)
    start, touched = b.along(sc[0], 0.9), b.along(sc[1], 1.1)
    end = b.pos[touched] + np.array([0, 0, b.nodes[touched].radius + 0.012 + 0.025])
    v = end - b.pos[start]
    el, az = np.degrees(np.arcsin(v[2] / np.linalg.norm(v))), np.degrees(np.arctan2(v[1], v[0]))
    vb = b.branch(start, elevation=el, azimuth=az, length=float(np.linalg.norm(v)) + 0.15, r0=0.012, r1=0.01)
    target = b.pos[start] + 0.6 * v - np.array([0, 0, 0.0175])
    base = b.along(sc[1], 1.7)
    w = target - b.pos[base]
    b.branch(base, elevation=np.degrees(np.arcsin(w[2] / np.linalg.norm(w))), azimuth=np.degrees(np.arctan2(w[1], w[0])),
             length=float(np.linalg.norm(w)) + 0.1, r0=0.016, r1=0.013)
    g = b.graph()
    seg_of = {n: s.id for s in g.segments for n in s.nodes}
    alone = find_candidates(g, PruningParams(rules=("crossing",), hanger_max_elevation_deg=-10))
    (hit,) = [h for c in alone.candidates if vb[0] in c.removed_nodes for h in c.rules]
    hanger_seg = hit.other_segment
    both = find_candidates(g, PruningParams(rules=("crossing", "hanger"), hanger_max_elevation_deg=-10))
    on_v = [c for c in both.candidates if c.segment == seg_of[vb[0]]]
    assert on_v, "V still rubs scaffold 1 once the hanger is cut"
    (h2,) = on_v[0].rules
    assert h2.rule == "crossing" and h2.other_segment not in (hanger_seg, None)
    assert any(c.segment == hanger_seg and [h.rule for h in c.rules][-1] == "hanger" for c in both.candidates)


def test_two_scaffolds_from_one_trunk_node_are_both_rivals_on_a_central_leader():
    b = TreeBuilder()
    t = b.trunk(height=3.0, radius=0.12)
    b.branch(t[10], elevation=35, azimuth=0, length=2.0, r0=0.07, r1=0.02)
    b.branch(t[10], elevation=35, azimuth=180, length=1.9, r0=0.07, r1=0.02)
    report = find_candidates(b.graph(), PruningParams(profile="central_leader", rules=("competing",), max_cut_diameter=0.5))
    assert sorted(c.segment for c in report.candidates) == [1, 2]  # the trunk leads; neither scaffold does


def test_cut_is_at_the_collar_in_the_input_frame():
    b, sc = scaffold_tree()
    junction = b.along(sc[0], 1.0)
    sprout = b.branch(junction, elevation=88, azimuth=0, length=1.0, r0=0.012, r1=0.008)
    transform = np.eye(4)
    a = np.radians(5)
    transform[:3, :3] = [[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]
    transform[:3, 3] = (-500000.0, -5400000.0, -300.0)
    g = b.graph(transform=transform)
    (c,) = find_candidates(g).candidates
    inv = np.linalg.inv(transform)
    junction_input = inv[:3, :3] @ b.pos[junction] + inv[:3, 3]
    r_parent = b.nodes[junction].radius
    # the cut is 3 cm (the collar offset) along the sprout beyond where it leaves the scaffold's bark
    angle = np.radians(88 - 30)
    expected = junction_input + (inv[:3, :3] @ unit_direction(88, 0)) * (r_parent / np.sin(angle) + 0.03)
    assert np.linalg.norm(np.array(c.cut_xyz) - expected) < 0.01
    assert sorted(c.removed_nodes) == sorted(sprout)
    assert abs(c.diameter_at_cut - 0.024) < 0.002
    length = 1.0
    assert 0.5 * np.pi * 0.008**2 * length < c.removed_volume < np.pi * 0.012**2 * length * 1.1
    assert np.isclose(np.linalg.norm(c.cut_normal), 1.0)


def _busy_tree():
    def add(b, sc):
        b.branch(b.along(sc[0], 1.0), elevation=85, azimuth=0, length=1.0, r0=0.012, r1=0.008)
        b.branch(b.along(sc[1], 1.5), elevation=-50, azimuth=120, length=0.7, r0=0.013, r1=0.01)
        b.branch(b.along(sc[2], 1.8), elevation=10, azimuth=60, length=0.7, r0=0.013, r1=0.01)
        b.branch(b.along(sc[1], 0.8), elevation=45, azimuth=125, length=1.5, r0=0.032, r1=0.015)
        return []
    return _tree_with(add)[0]


def test_priority_order_and_season_cap():
    g = _busy_tree()
    full = find_candidates(g, PruningParams(season_cap_share=1.0))
    assert len(full.candidates) == 4 and all(c.selected for c in full.candidates)
    prios = [c.priority for c in full.candidates]
    assert prios == sorted(prios, reverse=True) and [c.id for c in full.candidates] == [1, 2, 3, 4]
    assert full.candidates[0].rules[0].rule == "competing"  # structural faults first
    vols = [c.removed_volume for c in full.candidates]
    share = (vols[1] + vols[2] + vols[3] + 1e-9) / full.crown_volume
    capped = find_candidates(g, PruningParams(season_cap_share=share))
    sel = [c.selected for c in capped.candidates]
    assert sel == [False, True, True, True]  # the big competitor does not fit; the rest does
    assert capped.selected_volume <= share * capped.crown_volume + 1e-12
    assert any("deferred" in w for w in capped.warnings)
    none = find_candidates(g, PruningParams(season_cap_share=0.0))
    assert not any(c.selected for c in none.candidates) and none.selected_volume == 0


def test_deterministic_and_serialisable():
    g = _busy_tree()
    a, b = find_candidates(g), find_candidates(g)
    assert a.model_dump() == b.model_dump()
    assert PruningReport.model_validate_json(a.model_dump_json()) == a


def test_nested_cut_is_dropped_for_the_outer_one():
    def add(b, sc):
        inward = b.branch(b.along(sc[0], 1.8), elevation=10, azimuth=180, length=0.8, r0=0.014, r1=0.01)
        b.branch(b.along(inward, 0.5), elevation=85, azimuth=180, length=0.5, r0=0.0105, r1=0.01)
        return inward
    g, inward = _tree_with(add)
    report = find_candidates(g, PruningParams(sprout_max_ratio=2.0, sprout_min_rise_deg=0))
    (c,) = report.candidates
    assert inward[0] in c.removed_nodes


def test_profiles_and_overrides_validate():
    assert PruningParams().profile == "meadow_high_stem"
    cl = PruningParams(profile="central_leader")
    assert cl.competing_min_order == 1 and PruningParams().competing_min_order == 2
    assert PruningParams(profile="central_leader", crossing_gap=0.05).crossing_gap == 0.05
    assert set(PRUNING_PROFILES["meadow_high_stem"]) == set(PRUNING_PROFILES["central_leader"])
    assert PruningParams().rules == PRUNING_RULES
    assert PipelineParams.model_validate({"pruning": {"profile": "central_leader"}}).pruning.max_cut_diameter == 0.06
    for bad in ({"profile": "espalier"}, {"crossing_gp": 0.1}, {"season_cap_share": 1.5}, {"rules": ["pruning"]},
                {"weights": {"nonsense": 1}}, {"weights": {"hanger": -1}}, {"crossing_gap": -0.01}):
        with pytest.raises(ValidationError):
            PruningParams.model_validate(bad)
    with pytest.raises(ParameterError):
        find_candidates(sprout_tree(), {"profile": "espalier"})
    # every field has a description
    assert all(f.description for name, f in PruningParams.model_fields.items())


def test_central_leader_profile_flags_a_rival_leader():
    b = TreeBuilder()
    t = b.trunk(height=1.0, radius=0.1)
    b.branch(t[-1], elevation=85, azimuth=0, length=2.0, r0=0.08, r1=0.03, leading=1)   # the leader
    b.branch(t[-1], elevation=60, azimuth=180, length=1.5, r0=0.07, r1=0.03, leading=2)  # a rival
    g = b.graph()
    meadow = {h.rule for c in find_candidates(g).candidates for h in c.rules}
    leader = find_candidates(g, PruningParams(profile="central_leader", max_cut_diameter=0.2))
    assert "competing" not in meadow
    assert [h.rule for h in leader.candidates[0].rules][:1] == ["competing"]


def test_thick_cut_is_left_with_a_warning():
    g, _ = _tree_with(CASES["competing"][0])
    report = find_candidates(g, PruningParams(max_cut_diameter=0.02))
    assert report.candidates == [] and any("thicker" in w for w in report.warnings)


def test_priority_helper_and_missing_geometry():
    h = RuleHit(rule="crossing", measured=0.0, threshold=0.03, comparison="<", unit="m")
    assert priority([h], {"crossing": 2.5}) == pytest.approx(2.5 * 1.6)
    g = TreeGraph(root=0, nodes=[Node(id=0, xyz=(0, 0, 0), kind="trunk"), Node(id=1, xyz=(0, 0, 1), kind="trunk")],
                  edges=[Edge(source=0, target=1, length=1)])
    with pytest.raises(TreeskelError):
        find_candidates(g)


def test_inward_is_not_judged_off_an_upright_leader():
    b = TreeBuilder()
    t = b.trunk(height=1.6, radius=0.12)
    leader = b.branch(t[-1], elevation=85, azimuth=0, length=2.5, r0=0.07, r1=0.03, leading=1)
    b.branch(t[-3], elevation=30, azimuth=180, length=2.0, r0=0.05, r1=0.02, leading=2)
    # from the leader, 20 cm off the trunk axis, a branch heading back over the trunk
    b.branch(b.along(leader, 1.5), elevation=10, azimuth=180, length=0.7, r0=0.013, r1=0.01, leading=1)
    report, fired = _fired(b.graph(), "inward")
    assert "inward" not in fired
    _, fired_low = _fired(b.graph(), "inward", inward_max_parent_elevation_deg=90)
    assert "inward" in fired_low


def test_implausible_forks_are_not_judged():
    # a "lateral" three times thicker than its parent: the graph runs the wrong way there
    b = TreeBuilder()
    t = b.trunk(height=1.6, radius=0.12)
    thin = b.branch(t[-1], elevation=30, azimuth=0, length=1.0, r0=0.015, r1=0.012, leading=1)
    b.branch(thin[-1], elevation=35, azimuth=60, length=1.5, r0=0.045, r1=0.03, leading=1)
    b.branch(thin[-1], elevation=20, azimuth=-10, length=1.0, r0=0.012, r1=0.01, leading=1)
    report = find_candidates(b.graph())
    assert report.candidates == [] and any("times their parent's diameter" in w for w in report.warnings)
    # a fork reached by a parent running steeply down into it
    b = TreeBuilder()
    t = b.trunk(height=1.6, radius=0.12)
    up = b.branch(t[-1], elevation=60, azimuth=0, length=1.0, r0=0.05, r1=0.04, leading=1)
    down = b.branch(up[-1], elevation=-40, azimuth=0, length=0.6, r0=0.04, r1=0.035, leading=1)
    side = b.branch(down[-1], elevation=-45, azimuth=90, length=0.6, r0=0.013, r1=0.01, leading=1)
    b.branch(down[-1], elevation=-35, azimuth=0, length=0.8, r0=0.03, r1=0.02, leading=1)
    report = find_candidates(b.graph(), PruningParams(rules=("hanger",)))
    assert not any(side[0] in c.removed_nodes for c in report.candidates)
    assert any("not judged" in w and "runs downward" in w for w in report.warnings)


def test_a_lateral_going_straight_on_where_the_carrier_turns_away_is_not_judged():
    # at the end of scaffold 0 the graph goes on into a long limb turning away by 70 deg (it carries
    # the axis on by its reach) and into a half-metre piece straight along the scaffold's line
    def tree(limb_azimuth):
        b, sc = scaffold_tree()
        end = sc[0][-1]
        b.branch(end, elevation=30, azimuth=limb_azimuth, length=2.0, r0=0.02, r1=0.012, leading=1)
        straight = b.branch(end, elevation=30, azimuth=0, length=0.5, r0=0.019, r1=0.015, leading=1)
        return b.graph(), straight

    g, straight = tree(80)
    report = find_candidates(g, PruningParams(rules=("narrow_crotch",)))
    assert not _candidate_on(report, straight)
    assert any("going straight on" in w for w in report.warnings)
    # with the carrier leaving at 35 deg (within the continuation angle) the straight piece is a
    # lateral of a narrow fork
    g, straight = tree(40)
    report = find_candidates(g, PruningParams(rules=("narrow_crotch",)))
    assert [h.rule for c in _candidate_on(report, straight) for h in c.rules] == ["narrow_crotch"]
    # on the trunk the carrier is the stem's own line: a leader straight up the stem beside a limb
    # carrying the trunk on at 38 deg is judged
    b = TreeBuilder()
    t = b.trunk(height=1.6, radius=0.12)
    b.branch(t[-1], elevation=52, azimuth=0, length=3.0, r0=0.07, r1=0.04)
    lead = b.branch(t[-1], elevation=88, azimuth=180, length=1.0, r0=0.064, r1=0.03)
    for k in range(3):
        b.branch(t[-3 - 2 * k], elevation=30, azimuth=120 * k + 60, length=2.0, r0=0.05, r1=0.02)
    report = find_candidates(b.graph(), PruningParams(rules=("narrow_crotch",), max_cut_diameter=0.3))
    assert [h.rule for c in _candidate_on(report, lead) for h in c.rules] == ["narrow_crotch"]


def test_stubby_laterals_are_not_judged():
    # a "hanger" 15 cm long and 7 cm thick off a scaffold: a knob or the parent's wood split off at a
    # fork, not a branch whose direction can be judged
    b, sc = scaffold_tree()
    stub = b.branch(b.along(sc[0], 0.8), elevation=-50, azimuth=20, length=0.15, r0=0.035, r1=0.034, leading=1)
    report = find_candidates(b.graph(), PruningParams(rules=("hanger",), min_branch_length=0.05))
    assert not any(stub[0] in c.removed_nodes for c in report.candidates)
    assert any("min_slenderness" in w for w in report.warnings)
    judged = find_candidates(b.graph(), PruningParams(rules=("hanger",), min_branch_length=0.05, min_slenderness=0))
    assert any(stub[0] in c.removed_nodes for c in judged.candidates)
    # a real hanger, thinner and four times as long, is judged at the default
    b, sc = scaffold_tree()
    long = b.branch(b.along(sc[0], 0.8), elevation=-50, azimuth=20, length=0.6, r0=0.02, r1=0.012, leading=1)
    report = find_candidates(b.graph(), PruningParams(rules=("hanger",)))
    assert any(long[0] in c.removed_nodes for c in report.candidates)


def test_laterals_carried_by_few_points_are_not_judged():
    # every node carries points in proportion to its bark area; a hanger strung from a tenth of that
    # (a few clusters across a gap) is not judged, the same hanger scanned like the rest is
    b, sc = scaffold_tree()
    hanger = b.branch(b.along(sc[0], 0.8), elevation=-50, azimuth=20, length=0.6, r0=0.02, r1=0.012, leading=1)

    def graph(share: float):
        g = b.graph()
        nodes = [n.model_copy(update={"n_points": int(round(20000 * 2 * np.pi * n.radius * b.step
                                                          * (share if n.id in hanger else 1.0)))}) for n in g.nodes]
        return describe(g.model_copy(update={"nodes": nodes, "segments": []}))

    params = PruningParams(rules=("hanger",))
    assert any(hanger[0] in c.removed_nodes for c in find_candidates(graph(1.0), params).candidates)
    sparse = find_candidates(graph(0.1), params)
    assert not any(hanger[0] in c.removed_nodes for c in sparse.candidates)
    assert any("min_support" in w for w in sparse.warnings)
    judged = find_candidates(graph(0.1), PruningParams(rules=("hanger",), min_support=0))
    assert any(hanger[0] in c.removed_nodes for c in judged.candidates)


def test_short_thick_forks_are_not_competing():
    # a 0.8 m shoot 0.6 of its scaffold's diameter: a fork of shoots in the outer crown, not a rival
    # for the lead on a meadow tree (competing_min_reach 1 m); the same shoot 1.2 m long is
    short = lambda b, sc: b.branch(b.along(sc[0], 1.0), elevation=40, azimuth=40, length=0.8, r0=0.03, r1=0.02)  # noqa: E731
    g, added = _tree_with(short)
    _, fired = _fired(g, "competing")
    assert "competing" not in fired
    report, fired = _fired(g, "competing", competing_min_reach=0.5)
    assert "competing" in fired and len(_candidate_on(report, added)) == 1
    g, _ = _tree_with(CASES["competing"][0])
    assert "competing" in _fired(g, "competing")[1]


def test_narrow_fork_cut_follows_the_branch_path():
    # a lateral leaving its scaffold at 20 deg and bending after 30 cm: its axis line followed back would
    # meet the scaffold's off the fork, so the cut is taken on the branch's own path, where it clears the
    # scaffold's bark, plus the collar offset
    from treeskel.pruning.context import Context

    b, sc = scaffold_tree()
    first = b.branch(b.along(sc[0], 1.0), elevation=50, azimuth=0, length=0.3, r0=0.03, r1=0.028)
    b.branch(first[-1], elevation=40, azimuth=25, length=1.2, r0=0.028, r1=0.015)
    ctx = Context(b.graph())
    lat = ctx.lateral(int(ctx.seg_of[ctx.topo.index[first[0]]]))
    assert lat.junction_angle == pytest.approx(20, abs=0.5)
    cut, _, _ = ctx.cut(lat, 0.03)
    on_path = ctx.topo.path_point(lat.junction, lat.axis_nodes, ctx._exit_distance(lat, 0.03))
    assert np.linalg.norm(cut - on_path) < 1e-3
    assert np.linalg.norm(ctx._virtual_cut(lat, 0.03)[0] - on_path) > 5e-3  # what the line would have given


def _thick_at_the_fork(b, sc):
    """The competing case's thin control, with its first two nodes as thick as the scaffold (a junction
    node placed short of the fork hangs the parent's own wood on the branch)."""
    ids = CASES["competing"][1](b, sc)
    for i in ids[:2]:
        b.nodes[i] = b.nodes[i].model_copy(update={"radius": 0.04})
    return ids


def test_the_base_diameter_is_read_on_the_branchs_own_wood():
    from treeskel.pruning.context import Context

    g, added = _tree_with(_thick_at_the_fork)
    ctx = Context(g)
    lat = ctx.lateral(int(ctx.seg_of[ctx.topo.index[added[0]]]))
    assert lat.ratio == pytest.approx(0.013 / ctx.parent_radius(lat), abs=0.03)
    _, fired = _fired(g)
    assert not {"competing", "codominant"} & fired
    # the branch really that thick is still both
    g, _ = _tree_with(CASES["codominant"][0])
    assert {"competing", "codominant"} <= _fired(g)[1]


def test_a_narrow_fork_cut_moves_back_to_where_the_arms_part():
    # a lateral leaving its scaffold at 17 deg; the graph forks where the two arms' bark is a node's
    # size (3 cm) apart, 30 cm up the scaffold, and the scaffold's nodes before that hold both arms
    # (their centres lie between the axes), as on the synthetic trees' narrow forks, whose cuts fell
    # 15-19 cm out. The cut goes back to 3 cm past where the branch's axis leaves the scaffold's bark.
    from treeskel.pruning.context import Context

    b, sc = scaffold_tree()
    fork = b.along(sc[0], 1.0)
    r_parent, r_branch, angle = b.nodes[fork].radius, 0.025, np.radians(17.0)
    axis, d = unit_direction(30, 0), unit_direction(47, 0)
    side = (d - (d @ axis) * axis) / np.linalg.norm(d - (d @ axis) * axis)
    parting = (r_parent + r_branch + 0.03) / np.sin(angle)
    junction = b.along(sc[0], 1.0 + parting * np.cos(angle))
    for i in sc[0]:
        s = (b.pos[i] - b.pos[fork]) @ axis
        if 0 < s <= (b.pos[junction] - b.pos[fork]) @ axis:
            b.pos[i] = b.pos[i] + 0.5 * s * np.tan(angle) * side
            b.nodes[i] = b.nodes[i].model_copy(update={"xyz": tuple(b.pos[i])})
    prev, lateral = junction, []
    for s in np.arange(parting + 0.02, parting + 0.9, 0.05):
        prev = b._add(b.pos[fork] + s * d, "branch", r_branch - 0.005 * s, 1, prev)
        lateral.append(prev)
    ctx = Context(b.graph())
    lat = ctx.lateral(int(ctx.seg_of[ctx.topo.index[lateral[0]]]))
    assert not lat.seg.continues_parent and lat.junction_angle < 45
    truth = b.pos[fork] + (r_parent / np.sin(angle) + 0.03) * d
    cut, direction, _ = ctx.cut(lat, 0.03)
    assert np.linalg.norm(cut - truth) < 0.06
    assert direction @ d > 0.99
    on_path = ctx.topo.path_point(lat.junction, lat.axis_nodes, ctx._exit_distance(lat, 0.03))
    assert np.linalg.norm(on_path - truth) > 0.15  # where the branch's path from the junction puts it


def test_inward_needs_the_branch_to_come_closer_to_the_axis():
    # from a leader leaning 18 deg off vertical, 19 cm off the trunk axis, a branch heading 140 deg off
    # the outward direction: it passes 12 cm beside the axis (7 cm closer than its base) and grows
    # outward on the other side; the same heading from a scaffold 1.2 m out is an inward branch
    b = TreeBuilder()
    t = b.trunk(height=1.6, radius=0.12)
    leader = b.branch(t[-1], elevation=72, azimuth=0, length=2.5, r0=0.07, r1=0.03, leading=1)
    b.branch(t[-3], elevation=30, azimuth=180, length=2.0, r0=0.05, r1=0.02, leading=2)
    side = b.branch(b.along(leader, 0.6), elevation=20, azimuth=140, length=0.8, r0=0.013, r1=0.01, leading=1)
    g = b.graph()
    report, fired = _fired(g, "inward")
    assert "inward" not in fired
    report, fired = _fired(g, "inward", inward_min_approach=0.0)
    assert len(_candidate_on(report, side)) == 1
    g, added = _tree_with(lambda b, sc: b.branch(b.along(sc[0], 1.4), elevation=10, azimuth=140, length=0.8,
                                                 r0=0.013, r1=0.01))
    assert len(_candidate_on(_fired(g, "inward")[0], added)) == 1


def test_a_steep_lateral_leaning_over_12_deg_is_no_water_sprout():
    steep = lambda b, sc: b.branch(b.along(sc[0], 1.0), elevation=76.5, azimuth=0, length=1.0, r0=0.012, r1=0.008)  # noqa: E731
    g, added = _tree_with(steep)
    assert "water_sprout" not in _fired(g, "water_sprout")[1]
    report, _ = _fired(g, "water_sprout", sprout_min_elevation_deg=75.0)
    assert len(_candidate_on(report, added)) == 1
