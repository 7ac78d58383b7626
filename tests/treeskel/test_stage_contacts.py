"""Stage 9b: a branch split at a contact and reached from both ends is hung back from its base."""

import numpy as np
import pytest

from treeskel.params import PipelineParams
from treeskel.stages.contacts import rejoin_contacts

KW = dict(max_tip_gap=0.15, max_deviation_deg=45.0, min_opposite_cos=0.8)


def _line(a, b, n):
    return np.linspace(a, b, n)


class _Scene:
    """A node tree grown chain by chain from trunk node 0 at the origin."""

    def __init__(self):
        self.pts, self.parent = [np.zeros(3)], [-1]

    def chain(self, points, first_parent: int) -> list[int]:
        """Nodes at ``points``, the first hanging from ``first_parent``, each next from the one before."""
        ids = []
        for k, p in enumerate(points):
            self.pts.append(np.asarray(p, float))
            self.parent.append(first_parent if k == 0 else ids[-1])
            ids.append(len(self.pts) - 1)
        return ids

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.array(self.parent), np.array(self.pts)


def _crossing(gap: float = 0.04, beyond: bool = True):
    """Trunk 0 at the origin; branch A from it along +x to x = 0.5; a branch S from the trunk out along
    y = -0.4, then along +y through (0.9, 0) to (0.9, 0.4); the outer part C of A, from x = 0.5 + gap
    to 0.86, hangs from S at (0.9, 0) pointing back at A; D, A's part beyond S, hangs there too, along +x."""
    scene = _Scene()
    chain = scene.chain
    a = chain(_line([0.05, 0, 0], [0.5, 0, 0], 10), 0)
    s = chain(np.vstack([_line([0.1, -0.4, 0], [0.9, -0.4, 0], 9), _line([0.9, -0.35, 0], [0.9, 0, 0], 8)]), 0)
    s2 = chain(_line([0.9, 0.05, 0], [0.9, 0.4, 0], 8), s[-1])
    c = chain(_line([0.86, 0, 0], [0.5 + gap, 0, 0], 8), s[-1])
    d = chain(_line([0.95, 0, 0], [1.2, 0, 0], 6), s[-1]) if beyond else []
    return *scene.arrays(), dict(a=a, s=s, s2=s2, c=c, d=d)


def _heavy_beyond(parent, centres, ids):
    """The scene with D grown on by 1.5 m: a limb bigger than the whole crossing branch."""
    d_end = ids["d"][-1]
    extra = np.linspace(centres[d_end] + [0.05, 0, 0], centres[d_end] + [1.5, 0, 0], 30)
    return np.concatenate([parent, [d_end], len(parent) + np.arange(29)]), np.vstack([centres, extra])


def _is_tree(parent, reached):
    for v in np.flatnonzero(reached):
        seen, k = set(), int(v)
        while parent[k] >= 0:
            if k in seen:
                return False
            seen.add(k)
            k = int(parent[k])
        if k != 0:
            return False
    return True


def test_a_crossing_branch_reached_through_its_contact_hangs_from_its_base_again():
    parent, centres, ids = _crossing()
    reached = np.ones(len(parent), bool)
    new, n = rejoin_contacts(parent, reached, 1, centres, **KW)
    assert n == 1
    a, c, d = ids["a"], ids["c"], ids["d"]
    # C turned round: its old tip hangs from A's tip, and each node from its old child.
    assert new[c[-1]] == a[-1]
    assert all(new[c[k]] == c[k + 1] for k in range(len(c) - 1))
    # D, the part beyond, hangs from C's old first node (the branch's end at the contact).
    assert new[d[0]] == c[0]
    # S and its continuation are untouched, and the result is a tree.
    assert all(new[v] == parent[v] for v in ids["s"] + ids["s2"])
    assert _is_tree(new, reached)
    assert not np.array_equal(new, parent)  # the input was copied, not changed
    assert parent[c[-1]] == c[-2]


def _shallow_contact(inward: bool = False):
    """Trunk 0; branch A along +x to x = 0.5; a branch S from the trunk whose tip touches A's line at
    (0.9, 0) arriving 34 deg off +x; A's outer part C (x 0.86 .. 0.54) and its part beyond D (x 0.95 ..
    1.2) hang from S's tip. D is the child best aligned with the way S arrives: it reads as S's own
    continuation. With ``inward`` S goes on along D's line instead (D is S's continuation, C an inward
    branch leaving S backward) and C's tip faces a leaf E growing toward it from A."""
    scene = _Scene()
    chain = scene.chain
    a = chain(_line([0.05, 0, 0], [0.5, 0, 0], 10), 0)
    s = chain(np.vstack([_line([0.1, -0.3, 0], [0.4, -0.3, 0], 4), _line([0.47, -0.25, 0], [0.9, 0, 0], 8)]), 0)
    c = chain(_line([0.86, 0, 0], [0.54, 0, 0], 8), s[-1])
    d = chain(_line([0.95, 0, 0], [1.2 if not inward else 2.5, 0, 0], 6 if not inward else 32), s[-1])
    return *scene.arrays(), dict(a=a, s=s, c=c, d=d)


def test_a_branch_touched_by_a_tip_at_a_shallow_angle_hangs_from_its_base_again():
    # The part beyond the contact is the child best aligned with the way the touching branch arrives:
    # left out as that branch's own continuation, nothing would leave backward and C would stay.
    parent, centres, ids = _shallow_contact()
    reached = np.ones(len(parent), bool)
    new, n = rejoin_contacts(parent, reached, 1, centres, **KW)
    assert n == 1
    a, c, d = ids["a"], ids["c"], ids["d"]
    assert new[c[-1]] == a[-1] and new[d[0]] == c[0]
    assert all(new[v] == parent[v] for v in ids["s"])
    assert _is_tree(new, reached)


def test_an_inward_branch_against_its_scaffold_is_turned_only_when_its_tip_touches_the_facing_one():
    # C leaves S straight backward against S's continuation D, a limb bigger than C and A together:
    # counting D finds no part beyond that can be the branch's end, so only touching points would do.
    parent, centres, ids = _shallow_contact(inward=True)
    reached = np.ones(len(parent), bool)
    assert rejoin_contacts(parent, reached, 1, centres, **KW)[1] == 0
    linked = (np.array([ids["a"][-1]]), np.array([ids["c"][-1]]))
    new, n = rejoin_contacts(parent, reached, 1, centres, linked, **KW)
    assert n == 1 and new[ids["c"][-1]] == ids["a"][-1] and new[ids["d"][0]] == parent[ids["d"][0]]


def test_the_part_beyond_is_the_straightest_backward_branch_or_none():
    # At S's tip C points back at A; W, A's part beyond straight on, is a limb bigger than A and C;
    # K, S's own short end 25 deg off A's line, is light. The straightest is too heavy to be the
    # branch's end, so across a hole nothing moves, whichever reading: K is not taken instead.
    scene = _Scene()
    chain = scene.chain
    j, u = np.array([0.9, 0, 0]), np.array([np.cos(np.radians(25)), np.sin(np.radians(25)), 0])
    a = chain(_line([0.05, 0, 0], [0.5, 0, 0], 10), 0)
    s = chain(np.vstack([_line([0.1, -0.5, 0], [0.5, -0.5, 0], 5), _line(j - 0.4 * u, j, 9)]), 0)
    c = chain(_line([0.86, 0, 0], [0.54, 0, 0], 8), s[-1])
    w = chain(_line([0.95, 0, 0], [2.4, 0, 0], 30), s[-1])
    k = chain(_line(j + 0.05 * u, j + 0.3 * u, 6), s[-1])
    parent, pts = scene.arrays()
    reached = np.ones(len(parent), bool)
    new, n = rejoin_contacts(parent, reached, 1, pts, **KW)
    assert n == 0 and np.array_equal(new, parent)
    # with the tips touching, C hangs from A again and both W and K stay where they grow
    new, n = rejoin_contacts(parent, reached, 1, pts, (np.array([a[-1]]), np.array([c[-1]])), **KW)
    assert n == 1 and new[c[-1]] == a[-1] and new[w[0]] == parent[w[0]] and new[k[0]] == parent[k[0]]


def test_without_a_branch_going_on_beyond_there_is_no_telling_which_end_grows_and_nothing_moves():
    parent, centres, _ = _crossing(beyond=False)
    new, n = rejoin_contacts(parent, np.ones(len(parent), bool), 1, centres, **KW)
    assert n == 0 and np.array_equal(new, parent)


def test_tips_a_hole_apart_pair_only_when_the_part_beyond_is_found_or_their_points_touch():
    parent, centres, ids = _crossing(gap=0.12)
    reached = np.ones(len(parent), bool)
    # not linked, but D goes on beyond the contact: one branch
    new, n = rejoin_contacts(parent, reached, 1, centres, **KW)
    assert n == 1 and new[ids["c"][-1]] == ids["a"][-1] and new[ids["d"][0]] == ids["c"][0]
    # make D a limb bigger than the whole branch: still evidence of a contact, but not the branch's end
    parent2, centres2 = _heavy_beyond(parent, centres, ids)
    reached2 = np.ones(len(parent2), bool)
    assert rejoin_contacts(parent2, reached2, 1, centres2, **KW)[1] == 0  # across a hole: not enough
    linked = (np.array([ids["a"][-1]]), np.array([ids["c"][-1]]))
    new, n = rejoin_contacts(parent2, reached2, 1, centres2, linked, **KW)
    assert n == 1 and new[ids["c"][-1]] == ids["a"][-1]
    assert new[ids["d"][0]] == parent[ids["d"][0]]  # the limb stays where it grows
    # beyond the gap limit nothing pairs
    assert rejoin_contacts(parent, reached, 1, centres, linked, **(KW | {"max_tip_gap": 0.1}))[1] == 0


def test_tips_off_each_others_line_are_two_branches():
    parent, centres, ids = _crossing()
    # move C's last 10 cm 5 cm sideways: the tips still head at each other, but past each other
    c = ids["c"]
    centres[c[-3:]] += [0, 0.05, 0]
    assert rejoin_contacts(parent, np.ones(len(parent), bool), 1, centres, **KW)[1] == 0


def test_tips_not_heading_at_each_other_are_two_branches():
    parent, centres, ids = _crossing()
    # C's last 10 cm come in 70 deg off A's line to a tip 1 cm beyond A's
    c = ids["c"]
    tip = centres[ids["a"][-1]] + [0.01, 0, 0]
    heading = np.array([-np.cos(np.radians(70)), -np.sin(np.radians(70)), 0])
    centres[c[-3:]] = tip - np.outer([0.1, 0.05, 0.0], heading)
    assert rejoin_contacts(parent, np.ones(len(parent), bool), 1, centres, **KW)[1] == 0
    assert rejoin_contacts(parent, np.ones(len(parent), bool), 1, centres, **(KW | {"max_deviation_deg": 80}))[1] == 1


@pytest.mark.parametrize("heavy", [False, True])
def test_two_split_branches_in_one_tree_are_both_rejoined(heavy):
    one, centres, ids = _crossing(gap=0.04)
    if heavy:  # no part beyond to move: the tips touch, and that suffices
        one, centres = _heavy_beyond(one, centres, ids)
    n = len(one)
    # two copies of the scene, the second 3 m higher on a second trunk node
    parent = np.concatenate([[-1, 0], np.where(one[1:] == 0, 0, one[1:] + 1), np.where(one[1:] == 0, 1, one[1:] + n)])
    xyz = np.vstack([centres[0], centres[0] + [0, 0, 3.0], centres[1:], centres[1:] + [0, 0, 3.0]])
    a, c = ids["a"][-1], ids["c"][-1]
    linked = (np.array([a + 1, a + n]), np.array([c + 1, c + n]))
    new, k = rejoin_contacts(parent, np.ones(len(parent), bool), 2, xyz, linked, **KW)
    assert k == 2
    assert new[c + 1] == a + 1 and new[c + n] == a + n


def test_a_piece_hanging_from_the_trunk_is_never_turned():
    # a scaffold leaving the trunk on the side opposite the branch is no sign of a contact
    parent, centres, ids = _crossing(beyond=False)
    e = np.linspace([-0.05, 0, 0], [-0.6, 0, 0], 12)
    parent = np.concatenate([parent, [0], len(parent) + np.arange(11)])
    centres = np.vstack([centres, e])
    new, k = rejoin_contacts(parent, np.ones(len(parent), bool), 1, centres, **KW)
    assert k == 0 and np.array_equal(new, parent)
    # ... and with the part beyond the contact in place, the branch is still rejoined from its base
    parent, centres, ids = _crossing()
    parent = np.concatenate([parent, [0], len(parent) + np.arange(11)])
    centres = np.vstack([centres, e])
    new, k = rejoin_contacts(parent, np.ones(len(parent), bool), 1, centres, **KW)
    assert k == 1 and new[ids["c"][-1]] == ids["a"][-1]


def test_off_returns_a_copy():
    parent, centres, _ = _crossing()
    new, n = rejoin_contacts(parent, np.ones(len(parent), bool), 1, centres, **(KW | {"max_tip_gap": 0.0}))
    assert n == 0 and np.array_equal(new, parent) and new is not parent


def test_random_trees_stay_trees():
    total = 0
    for seed in range(30):
        rng = np.random.default_rng(seed)
        n, n_trunk = 400, 3
        parent = np.full(n, -1)
        parent[1:n_trunk] = np.arange(n_trunk - 1)
        centres = np.zeros((n, 3))
        centres[:n_trunk, 2] = np.arange(n_trunk) * 0.3
        for v in range(n_trunk, n):
            parent[v] = rng.integers(0, v)
            centres[v] = centres[parent[v]] + rng.normal(0, 0.05, 3)
        reached = rng.random(n) > 0.05
        reached[:n_trunk] = True
        for v in range(n_trunk, n):  # a node under an unreached one is unreached too
            if not reached[parent[v]]:
                reached[v] = False
        parent = np.where(reached, parent, -1)
        parent[0] = -1
        linked = (rng.integers(n_trunk, n, 200), rng.integers(n_trunk, n, 200))
        before = parent.copy()
        new, k = rejoin_contacts(parent, reached, n_trunk, centres, linked,
                                 **(KW | {"max_tip_gap": 0.3, "min_opposite_cos": 0.3, "max_deviation_deg": 60}))
        total += k
        assert np.array_equal(parent, before)
        assert _is_tree(new, reached)
        assert np.array_equal(new[:n_trunk], parent[:n_trunk])
        assert (new[~reached] == -1).all() and reached[new[reached & (new >= 0)]].all()
    assert total > 0


def test_the_paper_profile_turns_it_off_and_the_default_is_on():
    assert PipelineParams.paper().graph.contact_tip_gap == 0
    assert PipelineParams().graph.contact_tip_gap > 0


def test_the_pipeline_rejoins_a_planted_crossing_branch_and_counts_it():
    # seed 2203 plants a branch aimed across the crown at a neighbouring scaffold: with perfect
    # labels the shortest paths split it at the contact, and the stage hangs it back from its base
    from treeskel.oracle import oracle_preprocess
    from treeskel.pipeline import skeletonise
    from treeskel.synth import SynthParams, make_tree

    tree = make_tree(SynthParams(seed=2203, n_points=200_000))
    pre = oracle_preprocess(tree)
    on = skeletonise(tree.cloud, pre)
    off = skeletonise(tree.cloud, pre, PipelineParams.model_validate({"graph": {"contact_tip_gap": 0}}))
    assert on.report.counts["n_contacts_rejoined"] >= 1
    assert off.report.counts["n_contacts_rejoined"] == 0
    # the turned piece changes hands: some points move to another leading branch
    assert (on.labels != off.labels).any()


def _hung_whole(gap: float = 0.05, beyond: bool = True, parent_goes_on: bool = True):
    """Trunk 0; branch A along +x to x = 1; a parent P up the y axis to y = 0.6, then along +x (to x = 1, or
    only to x = 0.5); a crossing branch X growing from P at (0.5, 0.6) down -y crosses A at (0.5, 0). The
    graph reached all of X's base part through A: it hangs from A's node at x = 0.5 pointing back at P,
    its end ``gap`` short of P; its part beyond, to y = -0.3, hangs there too."""
    scene = _Scene()
    chain = scene.chain
    a = chain(_line([0.05, 0, 0], [1.0, 0, 0], 20), 0)
    p_up = chain(_line([0, 0.05, 0], [0, 0.6, 0], 12), 0)
    p = chain(_line([0.05, 0.6, 0], [1.0 if parent_goes_on else 0.5, 0.6, 0], 20 if parent_goes_on else 10), p_up[-1])
    at_a = a[9]  # (0.5, 0, 0)
    x = chain(_line([0.5, 0.05, 0], [0.5, 0.6 - gap, 0], 10), at_a)
    d = chain(_line([0.5, -0.05, 0], [0.5, -0.3, 0], 6), at_a) if beyond else []
    at_p = p[9]  # (0.5, 0.6, 0)
    return *scene.arrays(), dict(a=a, p=p, x=x, d=d, at_p=at_p)


def test_a_branch_reached_through_its_contact_all_of_it_hangs_from_its_base():
    parent, centres, ids = _hung_whole()
    x, d = ids["x"], ids["d"]
    linked = (np.array([x[-1]]), np.array([ids["at_p"]]))
    new, n = rejoin_contacts(parent, np.ones(len(parent), bool), 1, centres, linked, **KW)
    assert n == 1
    assert new[x[-1]] == ids["at_p"]  # the end at P's bark is its base now
    assert [new[v] for v in x[:-1]] == x[1:]  # the path turned round
    assert new[d[0]] == x[0]  # the part beyond goes on from the branch's node at the contact
    assert _is_tree(new, np.ones(len(new), bool))


def test_across_a_hole_the_end_heading_for_a_branch_hangs_from_it():
    parent, centres, ids = _hung_whole(gap=0.12)
    new, n = rejoin_contacts(parent, np.ones(len(parent), bool), 1, centres, **KW)
    assert n == 1 and new[ids["x"][-1]] == ids["at_p"]
    # a hole wider than max_tip_gap: two branches
    assert rejoin_contacts(parent, np.ones(len(parent), bool), 1, centres, **(KW | {"max_tip_gap": 0.1}))[1] == 0


def test_without_a_part_beyond_the_contact_the_branch_stays():
    parent, centres, ids = _hung_whole(beyond=False)
    linked = (np.array([ids["x"][-1]]), np.array([ids["at_p"]]))
    new, n = rejoin_contacts(parent, np.ones(len(parent), bool), 1, centres, linked, **KW)
    assert n == 0 and np.array_equal(new, parent)


def test_an_end_touching_where_another_branch_ends_is_left_to_the_facing_reading():
    # P ends at (0.5, 0.6): X's end faces the end of a branch, not the bark of one going on
    parent, centres, ids = _hung_whole(parent_goes_on=False)
    linked = (np.array([ids["x"][-1]]), np.array([ids["at_p"]]))
    new, n = rejoin_contacts(parent, np.ones(len(parent), bool), 1, centres, linked, **KW)
    assert np.array_equal(new[ids["x"]], parent[ids["x"]])
