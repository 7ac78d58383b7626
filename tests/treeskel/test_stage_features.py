"""Stage 6a: Table 1 features behave as their definitions say on lines, planes and blobs."""

import numpy as np
import pytest

from treeskel.stages.cylinder import TrunkCylinder
from treeskel.stages.features import FEATURE_NAMES, compute, moments_at
from treeskel.stages.grid import radius_moments

COL = {n: i for i, n in enumerate(FEATURE_NAMES)}


def _shapes(rng):
    t = rng.uniform(-1, 1, 20000)
    line = np.c_[t, np.zeros_like(t), np.zeros_like(t)]
    plane = np.c_[rng.uniform(-1, 1, (60000, 2)), np.zeros(60000)]
    blob = rng.uniform(-0.5, 0.5, (60000, 3))
    return line, plane, blob


def test_twenty_features_named_as_table_1():
    assert len(FEATURE_NAMES) == 20
    assert FEATURE_NAMES[0] == "neighbours_2" and FEATURE_NAMES[-1] == "cylinder_distance"


@pytest.mark.parametrize("grids", [(0, 0, 0, 0), (0.0, 0.01, 0.02, 0.0375)])
def test_line_plane_blob(grids):
    rng = np.random.default_rng(0)
    line, plane, blob = _shapes(rng)
    fl, fp, fb = (compute(x, grids=grids) for x in (line, plane, blob))
    mid = lambda f, x: np.median(f[np.abs(x[:, 0]) < 0.3], axis=0)  # noqa: E731  away from the ends
    ml, mp, mb = mid(fl, line), mid(fp, plane), mid(fb, blob)
    assert ml[COL["linearity_2"]] > 0.99 and ml[COL["linearity_4"]] > 0.99 and ml[COL["pca1_8"]] > 0.99
    assert mp[COL["planarity_8"]] > 0.8 and mp[COL["surface_variation_8"]] < 0.01
    assert abs(mp[COL["pca1_8"]] - 0.5) < 0.05 and abs(mp[COL["pca2_8"]] - 0.5) < 0.05
    assert mp[COL["verticality_15"]] < 0.01  # horizontal plane: normal along z
    assert mb[COL["surface_variation_8"]] > 0.25 and mb[COL["linearity_4"]] < 0.5
    assert mb[COL["omnivariance_8"]] > 10 * mp[COL["omnivariance_8"]]
    # counts follow the density and grow with the radius
    assert ml[COL["neighbours_2"]] < ml[COL["neighbours_4"]] < ml[COL["neighbours_8"]] < ml[COL["neighbours_15"]]
    assert abs(ml[COL["neighbours_8"]] / (20000 / 2 * 0.16) - 1) < 0.1


def test_vertical_plane_verticality_and_cylinder_distance():
    rng = np.random.default_rng(1)
    wall = np.c_[rng.uniform(-1, 1, 40000), np.zeros(40000), rng.uniform(0, 2, 40000)]
    cyl = TrunkCylinder(np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0]), 0.5, 0)
    f = compute(wall, cylinder=cyl)
    inner = (np.abs(wall[:, 0]) < 0.5) & (np.abs(wall[:, 2] - 1) < 0.5)
    assert np.median(f[inner, COL["verticality_15"]]) > 0.99
    assert np.allclose(f[:, COL["cylinder_distance"]], np.hypot(wall[:, 0], 1.0) - 0.5, atol=1e-5)


def test_moments_match_brute_force():
    rng = np.random.default_rng(2)
    pts = rng.random((3000, 3)) * 0.3
    w, l1, l2, l3, nz = radius_moments(pts[:20], pts, np.ones(len(pts)), 0.05)
    for i in range(20):
        nb = pts[np.linalg.norm(pts - pts[i], axis=1) <= 0.05]
        ev, vec = np.linalg.eigh(np.cov(nb.T, bias=True))
        assert w[i] == len(nb)
        assert np.allclose([l1[i], l2[i], l3[i]], ev[::-1], rtol=1e-6, atol=1e-12)
        assert abs(nz[i] - abs(vec[2, 0])) < 1e-6


def test_coarse_level_keeps_full_density_counts():
    rng = np.random.default_rng(3)
    pts = np.c_[rng.uniform(-1, 1, (80000, 2)), np.zeros(80000)]
    c0 = moments_at(pts, 0.15, 0)[0]
    c1 = moments_at(pts, 0.15, 0.0375)[0]
    inner = np.abs(pts[:, :2]).max(axis=1) < 0.7
    assert abs(np.median(c1[inner]) / np.median(c0[inner]) - 1) < 0.1  # lattice effect of the voxel level


def test_empty_and_deterministic():
    assert compute(np.zeros((0, 3))).shape == (0, 20)
    pts = np.random.default_rng(4).random((5000, 3))
    assert np.array_equal(compute(pts), compute(pts.copy()))


def test_relative_counts_do_not_depend_on_density():
    from treeskel.stages.features import feature_names

    rng = np.random.default_rng(6)
    med = []
    for n in (20000, 80000):
        plane = np.c_[rng.uniform(-1, 1, (n, 2)), np.zeros(n)]
        f = compute(plane, normalise_counts=True)
        med.append(np.median(f[np.abs(plane[:, :2]).max(axis=1) < 0.7, COL["neighbours_8"]]))
    assert abs(med[1] / med[0] - 1) < 0.1
    assert feature_names(True)[0] == "relative_neighbours_2" and feature_names(False) == FEATURE_NAMES
