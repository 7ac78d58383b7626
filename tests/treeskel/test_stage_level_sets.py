import numpy as np

from treeskel.params import NodeParams
from treeskel.stages.level_sets import level_set_clusters


def _tube(start, direction, length, radius=0.02, spacing=0.005, gap_angles=None):
    """Bark points of a straight branch; ``gap_angles`` (lo, hi, s0, s1) leaves out an arc between s0 and s1 m."""
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    u = np.cross(d, [0.0, 0.0, 1.0] if abs(d[2]) < 0.9 else [1.0, 0.0, 0.0])
    u /= np.linalg.norm(u)
    v = np.cross(d, u)
    s, a = np.meshgrid(np.arange(0, length, spacing), np.arange(0, 2 * np.pi, spacing / radius), indexing="ij")
    s, a = s.ravel(), a.ravel()
    keep = np.ones(len(s), bool)
    for lo, hi, s0, s1 in gap_angles or []:
        keep &= ~((a >= lo) & (a < hi) & (s >= s0) & (s < s1))
    s, a = s[keep], a[keep]
    return np.asarray(start) + np.outer(s, d) + radius * (np.outer(np.cos(a), u) + np.outer(np.sin(a), v))


def _fork():
    stem = _tube([0, 0, 0.0], [0, 0, 1], 0.3)
    left = _tube([0, 0, 0.3], [1, 0, 1], 0.4)
    right = _tube([0, 0, 0.3], [-1, 0, 1], 0.4)
    xyz = np.vstack([stem, left, right])
    arm = np.r_[np.zeros(len(stem)), np.ones(len(left)), 2 * np.ones(len(right))].astype(int)
    return xyz, arm


def test_a_fork_becomes_two_pieces_per_slice_past_it():
    xyz, arm = _fork()
    labels, dist = level_set_clusters(xyz, np.zeros((1, 3)) + [0, 0, -0.01], NodeParams())
    # Up the stem every slice is one piece across the whole girth.
    for lo in (0.05, 0.15):
        band = (arm == 0) & (dist >= lo) & (dist < lo + 0.01)
        assert len(np.unique(labels[band])) == 1
    # Well past the fork the two arms never share a piece.
    far_l = (arm == 1) & (dist > 0.5)
    far_r = (arm == 2) & (dist > 0.5)
    assert not set(labels[far_l]) & set(labels[far_r])
    assert dist.max() > 0.65


def test_a_hole_that_splits_the_bark_into_strands_still_gives_one_piece_per_slice():
    # Two opposite slits 12 cm long: the slices there are two strands that join again above. (Two
    # thin strands far apart, with wide holes between them, are left apart: they look like two branches.)
    holes = [(1.0, 1.6, 0.10, 0.22), (4.1, 4.7, 0.10, 0.22)]
    xyz = _tube([0, 0, 0.0], [0, 0, 1], 0.4, radius=0.04, gap_angles=holes)
    labels, dist = level_set_clusters(xyz, np.array([[0, 0, -0.01]]), NodeParams())
    inside = (xyz[:, 2] > 0.13) & (xyz[:, 2] < 0.19)
    levels = np.floor(dist[inside] / NodeParams().level_width)
    for lv in np.unique(levels):
        assert len(np.unique(labels[inside][levels == lv])) == 1


def test_a_piece_cut_off_by_a_hole_continues_the_distance():
    below = _tube([0, 0, 0.0], [0, 0, 1], 0.2)
    above = _tube([0, 0, 0.26], [0, 0, 1], 0.2)  # 6 cm gap: no point link crosses it
    xyz = np.vstack([below, above])
    labels, dist = level_set_clusters(xyz, np.array([[0, 0, -0.01]]), NodeParams())
    assert np.isfinite(dist).all()
    assert dist[len(below):].min() > dist[: len(below)].max()
    assert not set(labels[: len(below)]) & set(labels[len(below):])


def test_same_input_same_pieces():
    xyz, _ = _fork()
    a, _ = level_set_clusters(xyz, np.zeros((1, 3)), NodeParams())
    b, _ = level_set_clusters(xyz.copy(), np.zeros((1, 3)), NodeParams())
    assert np.array_equal(a, b)


def test_no_trunk_points_still_slices_every_piece():
    xyz, _ = _fork()
    labels, dist = level_set_clusters(xyz, np.zeros((0, 3)), NodeParams())
    assert np.isfinite(dist).all() and labels.max() > 10


def test_parent_nodes_a_fork_moved_back_past_are_folded_into_it():
    # a parent running up the x axis; its last two nodes are the shared base of a narrow fork, and
    # the fork node moved back to x = 0.30, behind them
    from treeskel.stages.finish import _drop_passed_parents

    before = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [0.35, 0, 0], [0.40, 0, 0], [0.45, 0, 0],
                       [0.7, 0.05, 0], [0.7, -0.05, 0]])
    parent = np.array([-1, 0, 1, 2, 3, 4, 5, 5])
    after = before.copy()
    after[5] = [0.30, 0, 0]
    in_tree = np.ones(8, bool)
    is_trunk = np.array([True, False, False, False, False, False, False, False])
    points = np.full(8, 10.0)
    children = [[1], [2], [3], [4], [5], [6, 7], [], []]
    _drop_passed_parents(before, after, parent, in_tree, is_trunk, points, children, reach=0.35)
    assert in_tree.tolist() == [True, True, True, False, False, True, True, True]
    assert parent[5] == 2 and points[5] == 30 and points[3] == 0 and points.sum() == 80
    # a fork that did not move, or moved forward, keeps its parents
    in_tree[:] = True
    parent = np.array([-1, 0, 1, 2, 3, 4, 5, 5])
    _drop_passed_parents(before, before.copy(), parent, in_tree, is_trunk, np.full(8, 10.0), children, reach=0.35)
    assert in_tree.all() and parent[5] == 4


def test_the_nearest_reached_point_of_every_cut_off_piece_is_the_unbounded_search_s():
    # Pieces near the reached points, a few decimetres off and metres off: each piece's nearest
    # point, its distance and the reached point it finds are those of a plain nearest-point search.
    from scipy.spatial import cKDTree

    from treeskel.stages.level_sets import _nearest_reached

    rng = np.random.default_rng(3)
    reached = rng.uniform(-0.5, 0.5, (5000, 3)) * [1, 1, 4]
    pieces, comp = [], []
    for c, offset in enumerate([0.02, 0.1, 0.3, 0.9, 1.7, 3.0, 6.0]):
        centre = np.array([0.5 + offset, 0.3 * c - 1.0, 0.2 * c])
        pieces.append(centre + rng.normal(0, 0.05 + 0.02 * c, (200 + 50 * c, 3)))
        comp.append(np.full(len(pieces[-1]), c))
    pts, comp = np.vstack(pieces), np.concatenate(comp)
    tree = cKDTree(reached)
    gap, near = _nearest_reached(tree, pts, comp)
    full_gap, full_near = tree.query(pts)
    for c in np.unique(comp):
        mine = np.flatnonzero(comp == c)
        best = mine[np.argmin(full_gap[mine])]
        assert mine[np.argmin(gap[mine])] == best
        assert gap[best] == full_gap[best] and near[best] == full_near[best]
        assert np.all(gap[mine] >= full_gap[mine])  # never nearer than the truth, inf where not searched
