"""Stage 9c: a branch split at a contact and reached from both ends is hung back from its base."""

import numpy as np
import pytest

from treeskel.params import PipelineParams
from treeskel.stages.contacts import rejoin_contacts

KW = dict(max_tip_gap=0.15, max_deviation_deg=45.0, min_opposite_cos=0.8)


def _line(a, b, n):
    return np.linspace(a, b, n)


def _crossing(gap: float = 0.04, beyond: bool = True):
    """Trunk 0 at the origin; branch A from it along +x to x = 0.5; a branch S from the trunk out along
    y = -0.4, then along +y through (0.9, 0) to (0.9, 0.4); the outer part C of A, from x = 0.5 + gap
    to 0.86, hangs from S at (0.9, 0) pointing back at A; D, A's part beyond S, hangs there too, along +x."""
    pts, parent = [np.zeros(3)], [-1]

    def chain(points, first_parent):
        ids = []
        for k, p in enumerate(points):
            pts.append(np.asarray(p, float))
            parent.append(first_parent if k == 0 else ids[-1])
            ids.append(len(pts) - 1)
        return ids

    a = chain(_line([0.05, 0, 0], [0.5, 0, 0], 10), 0)
    s = chain(np.vstack([_line([0.1, -0.4, 0], [0.9, -0.4, 0], 9), _line([0.9, -0.35, 0], [0.9, 0, 0], 8)]), 0)
    s2 = chain(_line([0.9, 0.05, 0], [0.9, 0.4, 0], 8), s[-1])
    c = chain(_line([0.86, 0, 0], [0.5 + gap, 0, 0], 8), s[-1])
    d = chain(_line([0.95, 0, 0], [1.2, 0, 0], 6), s[-1]) if beyond else []
    return np.array(parent), np.array(pts), dict(a=a, s=s, s2=s2, c=c, d=d)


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
    d_end = ids["d"][-1]
    extra = np.linspace(centres[d_end] + [0.05, 0, 0], centres[d_end] + [1.5, 0, 0], 30)
    parent2 = np.concatenate([parent, [d_end], len(parent) + np.arange(29)])
    centres2 = np.vstack([centres, extra])
    reached2 = np.ones(len(parent2), bool)
    assert rejoin_contacts(parent2, reached2, 1, centres2, **KW)[1] == 0  # across a hole: not enough
    linked = (np.array([ids["a"][-1]]), np.array([ids["c"][-1]]))
    new, n = rejoin_contacts(parent2, reached2, 1, centres2, linked, **KW)
    assert n == 1 and new[ids["c"][-1]] == ids["a"][-1]
    assert new[ids["d"][0]] == parent[ids["d"][0]]  # the limb stays where it grows
    # beyond the gap limit nothing pairs
    assert rejoin_contacts(parent, reached, 1, centres, linked, **(KW | {"max_tip_gap": 0.1}))[1] == 0


def test_tips_not_heading_at_each_other_are_two_branches():
    parent, centres, ids = _crossing()
    # bend C's tip off the line: its last 10 cm head 60 deg away from A's tip
    c = ids["c"]
    centres[c[-1]] = centres[c[-2]] + 0.05 * np.array([-0.5, 0.866, 0])
    new, n = rejoin_contacts(parent, np.ones(len(parent), bool), 1, centres, **KW)
    assert n == 0


def test_off_returns_a_copy():
    parent, centres, _ = _crossing()
    new, n = rejoin_contacts(parent, np.ones(len(parent), bool), 1, centres, **(KW | {"max_tip_gap": 0.0}))
    assert n == 0 and np.array_equal(new, parent) and new is not parent


@pytest.mark.parametrize("seed", range(6))
def test_random_trees_stay_trees(seed):
    rng = np.random.default_rng(seed)
    n = 300
    parent = np.full(n, -1)
    centres = np.zeros((n, 3))
    for v in range(1, n):
        parent[v] = rng.integers(0, v)
        centres[v] = centres[parent[v]] + rng.normal(0, 0.05, 3)
    reached = np.ones(n, bool)
    new, k = rejoin_contacts(parent, reached, 1, centres, **(KW | {"max_tip_gap": 0.3, "min_opposite_cos": 0.3}))
    assert _is_tree(new, reached)
    assert (new[1:] >= 0).all()


def test_the_paper_profile_turns_it_off_and_the_default_is_on():
    assert PipelineParams.paper().graph.contact_tip_gap == 0
    assert PipelineParams().graph.contact_tip_gap > 0
