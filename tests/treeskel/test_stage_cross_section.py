"""Stage 6a': the cross-section columns measure a branch's radius from its bark, seen whole or from one side."""

import numpy as np
import pytest

from treeskel.params import BranchClassifierParams
from treeskel.stages.cross_section import circle_features, feature_names
from treeskel.stages.features import compute
from treeskel.stages.features import feature_names as all_feature_names


def _bark(rng, radius, n=6000, length=0.4, noise=0.0005, arc=2 * np.pi):
    a = rng.uniform(0, arc, n)
    z = rng.uniform(0, length, n)
    xyz = np.c_[radius * np.cos(a), radius * np.sin(a), z]
    return xyz + rng.normal(0, noise, xyz.shape)


def _mid(xyz, length=0.4):
    return xyz[np.abs(xyz[:, 2] - length / 2) < 0.1]


@pytest.mark.parametrize("radius", [0.005, 0.007, 0.010, 0.015, 0.025])
def test_radius_of_a_whole_branch(radius):
    rng = np.random.default_rng(1)
    bark = _bark(rng, radius)
    f = circle_features(_mid(bark), bark, np.ones(len(bark)), 0.045)
    assert abs(np.median(f[:, 0]) - radius) < 0.1 * radius
    # the far side of a branch wider than the neighbourhood is out of reach of a point on its bark
    assert np.median(f[:, 2]) > (0.9 if 2 * radius < 0.045 else 0.6)
    assert np.median(f[:, 1]) < 0.15


def test_one_side_seen_keeps_the_radius_and_shows_in_the_cover():
    rng = np.random.default_rng(2)
    half = _bark(rng, 0.012, arc=np.pi)
    f = circle_features(_mid(half), half, np.ones(len(half)), 0.03)
    assert abs(np.median(f[:, 0]) - 0.012) < 0.0015
    assert 0.4 <= np.median(f[:, 2]) <= 0.75  # half the sectors, and the two it ends in


def test_thin_and_thick_are_told_apart_where_table_1_is_alike():
    # a 7 mm shoot and a 10.5 mm branch: the gap the major/minor call has to cross
    rng = np.random.default_rng(3)
    thin, thick = _bark(rng, 0.007), _bark(rng, 0.0105)
    ft = circle_features(_mid(thin), thin, np.ones(len(thin)), 0.03)[:, 0]
    fk = circle_features(_mid(thick), thick, np.ones(len(thick)), 0.03)[:, 0]
    assert np.quantile(ft, 0.95) < np.quantile(fk, 0.05)


def test_a_blob_has_a_large_residual():
    rng = np.random.default_rng(4)
    blob = rng.uniform(-0.03, 0.03, (5000, 3))
    bark = _bark(rng, 0.012)
    fb = circle_features(blob[np.abs(blob).max(axis=1) < 0.01], blob, np.ones(len(blob)), 0.03)
    fc = circle_features(_mid(bark), bark, np.ones(len(bark)), 0.03)
    assert np.median(fb[:, 1]) > 3 * np.median(fc[:, 1])


def test_too_few_points_give_zeros_and_moving_the_cloud_changes_nothing():
    rng = np.random.default_rng(5)
    bark = _bark(rng, 0.01)
    lonely = np.array([[5.0, 5.0, 5.0]])
    pts = np.vstack([bark, lonely])
    f = circle_features(np.vstack([_mid(bark)[:50], lonely]), pts, np.ones(len(pts)), 0.03)
    assert (f[-1] == 0).all() and (f[:-1, 0] > 0).all()
    shift = np.array([123.4, -56.7, 8.9])
    g = circle_features(np.vstack([_mid(bark)[:50], lonely]) + shift, pts + shift, np.ones(len(pts)), 0.03)
    assert np.allclose(f, g, atol=2e-5)
    assert circle_features(np.zeros((0, 3)), pts, np.ones(len(pts)), 0.03).shape == (0, 3)


def test_weights_count_as_points():
    # a 10 mm branch with a 5 mm twig along it: weighting the twig's points three times is the same as
    # three copies of them, and pulls the fit towards the twig
    rng = np.random.default_rng(6)
    bark, twig = _bark(rng, 0.01, n=3000), _bark(rng, 0.005, n=1500) + [0.0, 0.0, 0.0]
    pts = np.vstack([bark, twig])
    w = np.r_[np.ones(len(bark)), np.full(len(twig), 3.0)]
    copies = np.vstack([bark, twig, twig, twig])
    q = _mid(bark)[:20]
    weighted = circle_features(q, pts, w, 0.03)
    copied = circle_features(q, copies, np.ones(len(copies)), 0.03)
    plain = circle_features(q, pts, np.ones(len(pts)), 0.03)
    assert np.allclose(weighted, copied, atol=1e-9)
    assert not np.allclose(weighted, plain, atol=1e-4)
    # weight decides whether a neighbourhood has the 8 points a fit needs
    few = _bark(rng, 0.01, n=6, length=0.01)
    assert (circle_features(few[:1], few, np.ones(6), 0.03) == 0).all()
    assert (circle_features(few[:1], few, np.full(6, 2.0), 0.03)[:, 0] > 0).all()


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_branches_along_any_axis(axis):
    rng = np.random.default_rng(8)
    bark = _bark(rng, 0.012, noise=0.0)
    turned = np.roll(bark, axis - 2, axis=1)  # the branch along x, y or z exactly
    mid = np.abs(turned[:, axis] - 0.2) < 0.1
    f = circle_features(turned[mid][:50], turned, np.ones(len(turned)), 0.03)
    assert np.isfinite(f).all()
    assert np.allclose(f[:, 0], 0.012, atol=0.0015) and (f[:, 2] > 0.9).all()


def test_columns_follow_table_1_and_take_their_voxel_values():
    rng = np.random.default_rng(7)
    bark = _bark(rng, 0.01)
    names = all_feature_names(True, (0.03, 0.045))
    assert names[20:] == feature_names((0.03, 0.045)) == (
        "circle_radius_3", "circle_residual_3", "circle_cover_3", "circle_radius_4.5", "circle_residual_4.5", "circle_cover_4.5")
    X = compute(bark, circle_radii=(0.03, 0.045))
    assert X.shape == (len(bark), 26)
    assert np.allclose(compute(bark), X[:, :20])
    keys = np.floor((bark - bark.min(axis=0) + 0.02) / 0.02).astype(np.int64)
    _, first, inverse = np.unique(keys, axis=0, return_index=True, return_inverse=True)
    assert np.allclose(X[:, 20:], X[first][inverse.ravel(), 20:])
    mid = np.abs(bark[:, 2] - 0.2) < 0.1
    assert abs(np.median(X[mid, 20]) - 0.01) < 0.001


@pytest.mark.parametrize("radii", [(0.045, 0.03), (0.03, 0.03), (0.005,), (0.2,), (0.02, 0.03, 0.04, 0.05, 0.06)])
def test_circle_radii_are_validated(radii):
    with pytest.raises(ValueError):
        BranchClassifierParams(circle_radii=radii)
    assert BranchClassifierParams().circle_radii == (0.03, 0.045)
    assert BranchClassifierParams(circle_radii=()).circle_radii == ()
