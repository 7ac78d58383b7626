"""The trunk cylinder: axis and radius from partial, holed, tilted stems."""

import numpy as np
import pytest

from treeskel.stages.cylinder import fit_trunk


def _stem(rng, radius, tilt_deg, arc, n=6000, centre=(0.3, -0.2)):
    t = rng.uniform(0, arc, n)
    z = rng.uniform(0, 2.0, n)
    a = np.radians(tilt_deg)
    axis = np.array([np.sin(a), 0, np.cos(a)])
    u = np.array([np.cos(a), 0, -np.sin(a)])
    v = np.array([0, 1.0, 0])
    pts = np.asarray([*centre, 0.0]) + np.outer(z / np.cos(a), axis) + radius * (np.outer(np.cos(t), u) + np.outer(np.sin(t), v))
    return pts + rng.normal(0, 0.0015, pts.shape), axis


@pytest.mark.parametrize("radius,tilt,arc", [(0.12, 0, 2 * np.pi), (0.08, 8, np.pi), (0.2, 15, 1.3 * np.pi)])
def test_axis_and_radius(radius, tilt, arc):
    rng = np.random.default_rng(7)
    pts, axis = _stem(rng, radius, tilt, arc)
    # holes: drop two patches
    keep = ~((pts[:, 2] > 0.5) & (pts[:, 2] < 0.7)) & ~((pts[:, 2] > 1.0) & (pts[:, 1] > 0))
    # clutter: a low branch and scattered noise in the band
    branch = np.c_[np.linspace(0.3, 1.5, 800), np.zeros(800), np.linspace(1.0, 1.25, 800)] + rng.normal(0, 0.02, (800, 3))
    noise = rng.uniform([-1, -1, 0.3], [1, 1, 1.3], (300, 3))
    cyl = fit_trunk(np.r_[pts[keep], branch, noise], seed=0)
    assert cyl is not None
    assert abs(cyl.radius - radius) < 0.01
    assert np.degrees(np.arccos(min(1, abs(cyl.axis @ axis)))) < 2.0
    assert np.abs(cyl.distance(pts[keep])).mean() < 0.01
    assert cyl.n_inliers > 0.5 * keep.sum() * 0.5


def test_none_without_stem():
    rng = np.random.default_rng(1)
    assert fit_trunk(rng.uniform(-1, 1, (2000, 3)) + [0, 0, 3.0]) is None
    assert fit_trunk(np.zeros((0, 3))) is None
