"""Branch geometry: circle/ellipse fits, node radii from points, segment measures, trunk diameters."""

from __future__ import annotations

import numpy as np
import pytest

from treeskel.errors import TreeskelError
from treeskel.geometry import describe, measure
from treeskel.geometry.circle import fit_circle, fit_ellipse, width_radius
from treeskel.params import GeometryParams
from treeskel.pruning.examples import TreeBuilder, unit_direction
from treeskel.schema import Edge, Node, TreeGraph


def _arc(r, start_deg, span_deg, n, noise, rng, centre=(0.3, -0.2)):
    t = np.radians(start_deg + rng.uniform(0, span_deg, n))
    return np.c_[r * np.cos(t), r * np.sin(t)] + centre + rng.normal(0, noise, (n, 2))


@pytest.mark.parametrize("r", [0.012, 0.03, 0.1])
def test_circle_fit_full_and_one_sided(r):
    rng = np.random.default_rng(0)
    for span in (360, 180, 140):
        fit = fit_circle(_arc(r, 20, span, 150, 0.0008, rng))
        assert fit is not None
        assert abs(fit.radius - r) < 0.0015, (span, fit.radius)
        assert abs(fit.coverage_deg - span) <= 40


def test_circle_fit_with_holes_and_outliers():
    rng = np.random.default_rng(1)
    r = 0.05
    # two visible sectors with holes between, plus 15 % outliers from a neighbouring twig
    pts = np.vstack([_arc(r, 0, 80, 80, 0.001, rng), _arc(r, 170, 70, 80, 0.001, rng),
                     rng.uniform(-0.02, 0.02, (25, 2)) + (0.3 + 0.09, -0.2)])
    fit = fit_circle(pts)
    assert abs(fit.radius - r) < 0.0015
    assert np.linalg.norm(fit.centre - (0.3, -0.2)) < 0.002


def test_circle_fit_refuses_too_few_points_and_is_deterministic():
    rng = np.random.default_rng(2)
    assert fit_circle(np.zeros((3, 2))) is None
    pts = _arc(0.04, 0, 200, 60, 0.001, rng)
    a, b = fit_circle(pts, seed=5), fit_circle(pts, seed=5)
    assert a.radius == b.radius and np.array_equal(a.centre, b.centre)


def test_width_fallback_and_ellipse():
    t = np.linspace(0, np.pi, 300)
    assert abs(width_radius(np.c_[0.04 * np.cos(t), 0.04 * np.sin(t)], 0, 100) - 0.04) < 1e-4
    t = np.linspace(0.3, 0.3 + 1.3 * np.pi, 400)  # an ellipse seen over 234 degrees
    c, a, b = fit_ellipse(np.c_[0.12 * np.cos(t) + 2, 0.1 * np.sin(t) - 1])
    assert abs(a - 0.12) < 1e-6 and abs(b - 0.1) < 1e-6 and np.allclose(c, (2, -1), atol=1e-6)


def _tube_points(p0, p1, r0, r1, rng, per_m=3000, visible=(0, 360), noise=0.0008):
    """Surface points of a tapered tube seen over an azimuth range (one-sided coverage)."""
    d = p1 - p0
    L = np.linalg.norm(d)
    d = d / L
    u = np.cross(d, [1, 0, 0] if abs(d[0]) < 0.9 else [0, 1, 0])
    u /= np.linalg.norm(u)
    v = np.cross(d, u)
    n = int(per_m * L)
    s = rng.uniform(0, 1, n)
    th = np.radians(rng.uniform(*visible, n))
    r = r0 + (r1 - r0) * s
    pts = p0 + np.outer(s * L, d) + (r * np.cos(th))[:, None] * u + (r * np.sin(th))[:, None] * v
    return pts + rng.normal(0, noise, pts.shape), s


def test_measure_node_radii_from_one_sided_points():
    rng = np.random.default_rng(3)
    b = TreeBuilder(step=0.05)
    t = b.trunk(height=1.0, radius=0.1, top_radius=0.1)
    br = b.branch(t[-1], elevation=20, azimuth=45, length=1.5, r0=0.04, r1=0.02)
    graph = b.graph()
    pos = {n.id: np.array(n.xyz) for n in graph.nodes}
    true_r = {n.id: n.radius for n in graph.nodes}
    pts, owner = [], []
    # the trunk seen all round, the branch only from one side (160 degrees)
    tp, ts = _tube_points(np.zeros(3), np.array([0, 0, 1.0]), 0.1, 0.1, rng, per_m=20000)
    pts.append(tp)
    owner.append(np.array(t)[np.clip(np.round(ts * (len(t) - 1)).astype(int), 0, len(t) - 1)])
    bp, bs = _tube_points(pos[t[-1]], pos[br[-1]], 0.04, 0.02, rng, per_m=6000, visible=(10, 170))
    pts.append(bp)
    owner.append(np.array(br)[np.clip(np.ceil(bs * len(br)).astype(int) - 1, 0, len(br) - 1)])
    xyz, owner = np.vstack(pts), np.concatenate(owner)
    stripped = graph.model_copy(update={"nodes": [n.model_copy(update={"radius": None}) for n in graph.nodes]})
    g = measure(stripped, xyz, owner)
    est = {n.id: n.radius for n in g.nodes}
    errs = [abs(est[i] - true_r[i]) for i in br[2:-2]]
    assert np.mean(errs) < 0.0015, errs
    assert abs(g.trunk.diameter_05 - 0.2) < 0.002
    assert g.trunk.diameter_13 is None  # the trunk is 1 m tall
    seg = g.segments[1]
    assert abs(seg.base_diameter - 0.08) < 0.006
    assert seg.n_points > 0
    # same input, same output
    assert measure(stripped, xyz, owner) == g


def test_segment_measures_known_angles():
    b = TreeBuilder()
    t = b.trunk(height=1.6, radius=0.1)
    s1 = b.branch(t[-1], elevation=30, azimuth=120, length=2.0, r0=0.05, r1=0.02, leading=1)
    b.branch(b.along(s1, 1.2), elevation=5, azimuth=300, length=0.8, r0=0.015, r1=0.01, leading=1)  # inward
    b.branch(b.along(s1, 0.6), elevation=40, azimuth=210, length=0.6, r0=0.015, r1=0.01, leading=1)  # sideways
    g = b.graph()
    segs = {s.id: s for s in g.segments}
    trunk = segs[0]
    assert trunk.order == 0 and abs(trunk.elevation_deg - 90) < 1e-6
    first = segs[1]
    assert first.order == 1 and abs(first.elevation_deg - 30) < 0.5 and abs(first.azimuth_deg - 120) < 0.5
    assert abs(first.junction_angle_deg - 60) < 0.5
    assert abs(first.diameter_ratio - first.base_diameter / 0.18) < 0.05
    laterals = [s for s in g.segments if s.order == 2]
    assert len(laterals) == 2
    inward = max(laterals, key=lambda s: s.radial_angle_deg or 0)
    side = min(laterals, key=lambda s: s.radial_angle_deg or 0)
    assert inward.points_into_crown and inward.radial_angle_deg > 170
    assert not side.points_into_crown and abs(side.radial_angle_deg - 90) < 2
    assert abs(inward.elevation_deg - 5) < 0.5 and abs(inward.azimuth_deg - 300) < 0.5
    assert abs(inward.length - 0.8) < 0.06
    # the scaffold continues through both forks with its order
    assert all(s.order == 1 for s in g.segments if s.continues_parent)


def test_angles_are_measured_in_the_levelled_frame():
    b = TreeBuilder()
    t = b.trunk(height=1.6, radius=0.1)
    b.branch(t[-1], elevation=30, azimuth=0, length=1.0, r0=0.04, r1=0.02)
    level = b.graph()
    # the same tree in a tilted, rotated, offset input frame
    a = np.radians(7)
    rot = np.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]])
    transform = np.eye(4)
    transform[:3, :3] = rot
    transform[:3, 3] = (-512000.0, 12.0, -300.0)
    tilted = b.graph(transform=transform)
    assert tilted.nodes[5].xyz != level.nodes[5].xyz
    for s, u in zip(level.segments, tilted.segments, strict=True):
        assert abs(s.elevation_deg - u.elevation_deg) < 1e-6
        assert abs((s.azimuth_deg - u.azimuth_deg + 180) % 360 - 180) < 1e-6


def test_codominant_fork_carrier_is_the_straightest():
    b = TreeBuilder()
    t = b.trunk(height=1.6, radius=0.12)
    s = b.branch(t[-1], elevation=40, azimuth=0, length=1.0, r0=0.05, r1=0.04)
    straight = b.branch(s[-1], elevation=42, azimuth=0, length=1.0, r0=0.035, r1=0.02)
    bent = b.branch(s[-1], elevation=60, azimuth=30, length=1.0, r0=0.037, r1=0.02)
    g = b.graph()
    by_first = {seg.nodes[0]: seg for seg in g.segments}
    assert by_first[straight[0]].continues_parent and not by_first[bent[0]].continues_parent
    assert by_first[bent[0]].order == by_first[straight[0]].order + 1


def test_measure_rejects_bad_input():
    g = TreeGraph(root=0, nodes=[Node(id=0, xyz=(0, 0, 0), kind="trunk")], edges=[])
    with pytest.raises(TreeskelError):
        measure(g, np.zeros((3, 2)), np.zeros(3))
    with pytest.raises(TreeskelError):
        measure(g, np.zeros((3, 3)), np.zeros(3), params="fast")


def test_describe_keeps_given_radii_and_validates():
    nodes = [Node(id=0, xyz=(0, 0, 0), kind="trunk", radius=0.1), Node(id=1, xyz=(0, 0, 1), kind="trunk", radius=0.1),
             Node(id=2, xyz=tuple(unit_direction(-20, 90) + (0, 0, 1)), kind="branch", leading_branch=1, radius=0.02)]
    g = describe(TreeGraph(root=0, nodes=nodes, edges=[Edge(source=0, target=1, length=1), Edge(source=1, target=2, length=1)]),
                 GeometryParams(direction_span=0.5))
    assert [n.radius for n in g.nodes] == [0.1, 0.1, 0.02]
    assert abs(g.segments[1].elevation_deg + 20) < 1e-6
    assert TreeGraph.model_validate_json(g.model_dump_json()) == g


def test_support_is_points_per_metre_of_axis_and_of_diameter_and_typical_is_their_median():
    from treeskel.geometry.support import support, typical_support

    points, edge, radius = np.array([0, 20, 20, 4, 0]), np.array([0, 0.1, 0.1, 0.1, 0.3]), np.full(5, 0.01)
    assert support(points, edge, [1, 2], 0.02) == pytest.approx(10_000)
    assert support(points, edge, [0], 0.02) == 0 and support(points, edge, [1], 0.0) == 0
    # chains under min_length and chains without points are left out of the median
    assert typical_support([[1, 2], [3], [4]], points, edge, radius, min_length=0.15) == pytest.approx(10_000)
    assert typical_support([[4], [3]], points, edge, radius, min_length=0.15) == 0.0


def test_forks_at_the_crown_base_start_leading_branches():
    # the stem goes on as a leader past where the trunk slices stopped; a scaffold leaving it 0.3 m up
    # is a leading branch of its own (order 1), one 0.8 m up a side branch of the leader (order 2)
    b = TreeBuilder()
    t = b.trunk(height=1.6, radius=0.12)
    leader = b.branch(t[-1], elevation=85, azimuth=0, length=2.0, r0=0.08, r1=0.03)
    low = b.branch(b.along(leader, 0.3), elevation=40, azimuth=90, length=1.5, r0=0.05, r1=0.02)
    high = b.branch(b.along(leader, 0.8), elevation=40, azimuth=200, length=1.2, r0=0.04, r1=0.02)

    def orders(params=None):
        g = describe(b.graph(), params)
        by_first = {seg.nodes[0]: seg for seg in g.segments}
        return by_first[low[0]].order, by_first[high[0]].order

    assert orders() == (1, 2)
    assert orders(GeometryParams(crown_base_length=0.0)) == (2, 2)
    assert orders(GeometryParams(crown_base_length=1.0)) == (1, 1)
