"""The synthetic tree generator: truth consistent with the cloud, determinism, sizes, files."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from treeskel import labels as L
from treeskel.synth import POINT_KINDS, SynthParams, load_truth, make_tree, reference_graph, save_truth
from treeskel.synth.architecture import MAJOR_END_RADIUS, MINOR_MAX_RADIUS
from treeskel.synth.tree import noise_factor


@pytest.fixture(scope="module")
def tree():
    return make_tree(SynthParams(seed=11, n_points=60_000, offset=(512345.0, 5401234.0, 310.0), tilt_deg=7.0))


def levelled(tree, xyz):
    G = tree.ground_transform
    return np.asarray(xyz) @ G[:3, :3].T + G[:3, 3]


def seg_dist(p, a, b):
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0, 1)
    return np.linalg.norm(p - a - ab * t[:, None], axis=1)


def check_tree(tree, n_points):
    sk = tree.skeleton
    nodes = sk.node_index()
    n = len(tree.cloud)
    assert n == n_points
    assert tree.labels.shape == tree.point_node.shape == tree.point_kind.shape == (n,)
    assert tree.labels.dtype == np.int32 and tree.cloud.xyz.dtype == np.float64

    # the skeleton is a tree rooted at the trunk base, on the ground
    parent = {e.target: e.source for e in sk.edges}
    assert len(parent) == len(sk.edges) == len(sk.nodes) - 1
    assert sk.root not in parent and nodes[sk.root].kind == "trunk"
    for nid in nodes:
        seen, c = set(), nid
        while c != sk.root:
            assert c not in seen
            seen.add(c)
            c = parent[c]
    assert abs(levelled(tree, [nodes[sk.root].xyz])[0, 2]) < 1e-6
    for e in sk.edges:
        assert e.length == pytest.approx(
            np.linalg.norm(np.subtract(nodes[e.target].xyz, nodes[e.source].xyz)), abs=1e-9
        )
        assert nodes[e.target].kind == "branch" or nodes[e.source].kind == "trunk"
    for nd in sk.nodes:
        assert nd.radius is not None and nd.radius >= MAJOR_END_RADIUS - 1e-12
        assert (nd.kind == "trunk") == (nd.leading_branch is None)

    # every major point lies on the tube of the skeleton segment it was sampled from, with its label
    xyz = levelled(tree, tree.cloud.xyz)
    major = L.is_major(tree.labels)
    assert np.array_equal(major, tree.point_node >= 0)
    idx = np.flatnonzero(major)
    pn = tree.point_node[idx]
    ids = np.array(sorted(nodes))
    pos = levelled(tree, [nodes[i].xyz for i in ids])
    rad = np.array([nodes[i].radius for i in ids])
    par = np.array([parent.get(i, i) for i in ids])
    d = seg_dist(xyz[idx], pos[par[pn]], pos[pn])
    r = np.maximum(rad[par[pn]], rad[pn])
    trunk_pt = tree.labels[idx] == L.TRUNK
    sigma = tree.params.noise_sigma
    tol = np.where(trunk_pt, 0.05 * r + 0.013, 0.0) + r + 6 * sigma * noise_factor(r) + 1e-4
    assert np.mean(d <= tol) > 0.999, np.max(d - tol)
    kinds = np.array([nodes[i].kind for i in ids])
    lead = np.array([nodes[i].leading_branch or 0 for i in ids])
    assert np.array_equal(kinds[pn] == "trunk", trunk_pt)
    assert np.array_equal(L.leading_id(tree.labels[idx])[~trunk_pt], lead[pn][~trunk_pt])

    # leading branches: one per scaffold, base node hangs on the trunk
    lbs = sk.leading_branches
    assert 3 <= len(lbs) <= 6
    for lb in lbs:
        assert nodes[parent[lb.base_node]].kind == "trunk"
        assert lb.n_points == int(np.sum(tree.labels == L.leading(lb.id)))

    # reference: root, forks and tips only, ids from the skeleton, still a tree
    ref = tree.reference
    deg = {i: 0 for i in nodes}
    for e in sk.edges:
        deg[e.source] += 1
        deg[e.target] += 1
    assert {nd.id for nd in ref.nodes} == {i for i in nodes if i == sk.root or deg[i] != 2}
    assert len(ref.edges) == len(ref.nodes) - 1
    ref_nodes = ref.node_index()
    for lb in ref.leading_branches:
        assert ref_nodes[lb.base_node].leading_branch == lb.id
    assert sum(nd.n_points for nd in ref.nodes) == sum(nd.n_points for nd in sk.nodes)
    return xyz


def test_truth_is_consistent(tree):
    xyz = check_tree(tree, 60_000)
    # ground: levelled to z ~ 0
    g = tree.labels == L.GROUND
    soil = tree.point_kind == POINT_KINDS.index("soil")
    assert g.sum() > 0 and np.all(g[soil])
    assert abs(np.median(xyz[soil, 2])) < 0.03
    assert np.quantile(np.abs(xyz[soil, 2]), 0.95) < 0.08
    # minor shoots are thin, not in the skeleton
    assert np.all(tree.point_node[tree.labels == L.MINOR] == -1)
    assert MINOR_MAX_RADIUS < MAJOR_END_RADIUS
    # noise is fringe or outliers
    noise_kinds = {POINT_KINDS.index(k) for k in ("fringe", "outlier", "noise_clump")}
    assert set(np.unique(tree.point_kind[tree.labels == L.NOISE])) <= noise_kinds


def test_trunk_diameter_matches_points(tree):
    xyz = levelled(tree, tree.cloud.xyz)
    for h, truth in ((0.5, tree.trunk_diameter_05), (1.3, tree.trunk_diameter_13)):
        assert 0.14 < truth < 0.36
        sl = (tree.labels == L.TRUNK) & (np.abs(xyz[:, 2] - h) < 0.02)
        c = xyz[sl, :2]
        # algebraic circle fit
        A = np.column_stack([2 * c, np.ones(len(c))])
        sol = np.linalg.lstsq(A, (c**2).sum(1), rcond=None)[0]
        radius = np.sqrt(sol[2] + sol[0] ** 2 + sol[1] ** 2)
        assert 2 * radius == pytest.approx(truth, abs=0.006)


def test_pruning_truth_refers_to_skeleton(tree):
    nodes = tree.skeleton.node_index()
    assert tree.pruning_truth, "defects are on by default"
    for p in tree.pruning_truth:
        assert p["kind"] in {"water_sprout", "competing", "inward", "crossing", "hanger"}
        assert p["node_ids"] and all(i in nodes for i in p["node_ids"])
        assert p["parent_node"] in nodes and p["parent_node"] not in p["node_ids"]
        fork = np.array(nodes[p["parent_node"]].xyz)
        gap = np.linalg.norm(np.array(p["cut_xyz"]) - fork)
        assert p["parent_diameter"] / 2 < gap < p["parent_diameter"] / 2 / 0.35 + 0.05
        assert p["cut_diameter"] >= 2 * MAJOR_END_RADIUS and p["removed_volume"] > 0
        assert {nodes[i].leading_branch for i in p["node_ids"]} == {p["leading_branch"]}


def test_deterministic_by_seed():
    p = SynthParams(seed=3, n_points=20_000)
    seen = []
    a, b = make_tree(p, progress=lambda stage, f: seen.append(f)), make_tree(p)
    assert seen == sorted(seen) and seen[-1] == 1.0
    assert np.array_equal(a.cloud.xyz, b.cloud.xyz)
    assert np.array_equal(a.cloud.rgb, b.cloud.rgb)
    assert np.array_equal(a.labels, b.labels)
    assert a.skeleton == b.skeleton and a.reference == b.reference
    c = make_tree(SynthParams(seed=4, n_points=20_000))
    assert not np.array_equal(a.labels, c.labels)


def test_fixing_a_parameter_keeps_the_rest_of_the_tree():
    a = make_tree(SynthParams(seed=5, n_points=20_000))
    b = make_tree(SynthParams(seed=5, n_points=20_000, tilt_deg=9.0))
    # the same tree, only placed differently: skeleton radii identical
    assert [n.radius for n in a.skeleton.nodes] == [n.radius for n in b.skeleton.nodes]
    assert not np.allclose(a.cloud.xyz, b.cloud.xyz)


def test_hole_rate_removes_contiguous_patches():
    full = make_tree(SynthParams(seed=8, n_points=40_000, hole_rate=0.0, ground=False, fringe_rate=0, outlier_rate=0))
    holes = make_tree(SynthParams(seed=8, n_points=40_000, hole_rate=0.45, ground=False, fringe_rate=0, outlier_rate=0))
    from scipy.spatial import cKDTree

    # patches: with the same point count, many surface points of the full tree are far from any
    # point of the holey one (a random dropout would leave everything within a few mm)
    a = levelled(full, full.cloud.xyz)
    b = levelled(holes, holes.cloud.xyz)
    dist, _ = cKDTree(b).query(a, k=1)
    assert np.mean(dist > 0.03) > 0.15
    assert np.mean(dist > 0.03) < 0.7


def test_save_and_load_truth(tree, tmp_path):
    save_truth(tree, tmp_path / "t")
    back = load_truth(tmp_path / "t")
    assert np.array_equal(back.labels, tree.labels)
    assert np.array_equal(back.point_node, tree.point_node)
    assert back.reference == tree.reference and back.skeleton == tree.skeleton
    assert np.allclose(back.ground_transform, tree.ground_transform)
    assert back.info["trunk_diameter_05"] == tree.trunk_diameter_05
    assert back.pruning_truth == tree.pruning_truth
    save_truth(tree, tmp_path / "z", compress=True)
    assert (tmp_path / "z" / "labels.npz").exists()
    assert np.array_equal(load_truth(tmp_path / "z").labels, tree.labels)
    assert reference_graph(back.skeleton) == back.reference
    assert back.params == tree.params


def test_parameters_are_validated():
    from pydantic import ValidationError

    for bad in ({"n_points": 9_999}, {"hole_rate": 0.6}, {"n_leading": 2}, {"clear_stem": 2.5},
                {"ground_share": 0.8, "fringe_rate": 0.2}, {"colour": True, "typo": 1}):  # fmt: skip
        with pytest.raises(ValidationError):
            SynthParams(**bad)
    assert SynthParams(ground=False, ground_share=0.8, fringe_rate=0.05).ground_share == 0.8


def test_no_colour_no_ground():
    t = make_tree(SynthParams(seed=2, n_points=15_000, colour=False, ground=False, defects=False))
    assert t.cloud.rgb is None
    assert not np.any(t.labels == L.GROUND)
    assert t.pruning_truth == []


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**32),
    n=st.integers(10_000, 30_000),
    holes=st.floats(0, 0.5),
    leading=st.one_of(st.none(), st.integers(3, 6)),
    tilt=st.floats(0, 10),
    colour=st.booleans(),
)
def test_any_tree_is_consistent(seed, n, holes, leading, tilt, colour):
    t = make_tree(SynthParams(seed=seed, n_points=n, hole_rate=holes, n_leading=leading, tilt_deg=tilt, colour=colour))
    check_tree(t, n)
    if leading is not None:
        assert len(t.skeleton.leading_branches) == leading


def test_planted_crossings_pass_close():
    planted = []
    for seed in range(40):
        t = make_tree(SynthParams(seed=seed, n_points=10_000, ground=False, fringe_rate=0, outlier_rate=0))
        planted += [p for p in t.pruning_truth if p["kind"] == "crossing" and p["planted"]]
        if len(planted) >= 4:
            break
    assert len(planted) >= 4
    for p in planted:
        # the bark passes the neighbour's bark at the planted gap (3-15 mm); never far off
        assert p["measures"]["clearance"] is not None
        assert -0.03 < p["measures"]["clearance"] <= p["measures"]["gap"] + 0.004
        assert p["measures"]["crosses_leading"] != p["leading_branch"]


def _axis(aid, parent, parent_node, kind, order, pts, r=0.02):
    from treeskel.synth.architecture import Axis

    pts = np.asarray(pts, float)
    return Axis(id=aid, parent=parent, parent_node=parent_node, kind=kind, order=order, leading=1, major=True,
                pts=pts, r_in=np.full(len(pts), r), r_out=np.full(len(pts), r))


def test_natural_inward_branches_follow_the_rule_on_exact_axes():
    from treeskel.synth.architecture import Architecture
    from treeskel.synth.pruning import natural_inward

    line = lambda a, b, n=6: np.linspace(a, b, n)  # noqa: E731
    axes = [
        _axis(0, -1, 0, "trunk", 0, line([0, 0, 0], [0, 0, 2]), 0.12),
        _axis(1, 0, 5, "scaffold", 1, line([0, 0, 2], [1.5, 0, 3.5])),           # out along +x at 45 deg
        _axis(2, 1, 3, "lateral", 2, line([0.9, 0, 2.9], [0.2, 0.1, 3.0])),       # back toward the trunk
        _axis(3, 1, 3, "lateral", 2, line([0.9, 0, 2.9], [1.0, 0.8, 3.0])),       # sideways: not inward
        _axis(4, 1, 2, "lateral", 2, line([0.6, 0, 2.6], [0.55, 0, 2.64])),       # too short to judge
        _axis(5, 0, 5, "scaffold", 1, line([0, 0, 2], [0, 0.3, 4.0])),            # an upright leader
        _axis(6, 5, 3, "lateral", 2, line([0, 0.18, 3.2], [0, -0.6, 3.3])),       # off it: not judged
    ]
    arch = Architecture(axes=axes, pipe_exponent=2.5, clear_stem=2.0, trunk_top=2.0, ellipticity=0.0,
                        ellipse_phase=0.0, bark=np.zeros((0, 4)))
    found = natural_inward(arch)
    assert set(found) == {2} and found[2] > 170
    axes[2].defect = "inward"  # a planted one is listed as planted, not again as natural
    assert natural_inward(arch) == {}


def test_natural_inward_targets_are_optional_and_the_rest_are_not():
    seen = 0
    for seed in (2211, 2403):  # two trees with a natural lateral heading into the crown
        t = make_tree(SynthParams(seed=seed, n_points=10_000, ground=False, fringe_rate=0, outlier_rate=0))
        for p in t.pruning_truth:
            assert p["optional"] == (p["kind"] == "inward" and not p["planted"])
            if p["optional"]:
                seen += 1
                assert p["measures"]["radial_angle_deg"] >= 135
    assert seen >= 2
