"""Stage 2: the ground plane and the levelling transform."""

import numpy as np
import pytest

from treeskel.stages.ground import apply_transform, fit_ground, rotation_to_z


def _scene(tilt_deg, azimuth_deg, offset, rng, ground=True):
    g = np.c_[rng.uniform(-3, 3, (20000, 2)), rng.normal(0, 0.01, 20000)]
    t = rng.uniform(0, 2 * np.pi, 8000)
    stem = np.c_[0.12 * np.cos(t), 0.12 * np.sin(t), rng.uniform(0, 2, 8000)]
    crown = rng.normal([0, 0, 3.0], [1.2, 1.2, 0.6], (20000, 3))
    pts = np.r_[g, stem, crown] if ground else np.r_[stem, crown]
    a, b = np.radians(tilt_deg), np.radians(azimuth_deg)
    axis = np.array([np.cos(b), np.sin(b), 0.0])
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    rot = np.eye(3) + np.sin(a) * k + (1 - np.cos(a)) * k @ k
    return pts @ rot.T + offset, rot


@pytest.mark.parametrize("tilt", [0.0, 4.0, 10.0])
def test_tilted_plane_is_levelled(tilt):
    rng = np.random.default_rng(int(tilt))
    xyz, rot = _scene(tilt, 30.0, [500000.0, 5400000.0, 250.0], rng)
    g = fit_ground(xyz, seed=0)
    assert g.found
    assert np.degrees(np.arccos(np.clip(g.normal @ (rot @ [0, 0, 1.0]), -1, 1))) < 0.5
    lev = apply_transform(g.transform, xyz)
    assert abs(np.median(lev[:20000, 2])) < 0.01  # ground at z = 0
    assert np.median(lev[20000:, 2]) > 0.5  # the tree above it
    # rigid: distances kept
    assert np.allclose(np.linalg.norm(lev[1] - lev[0]), np.linalg.norm(xyz[1] - xyz[0]))
    assert np.allclose(g.transform[:3, :3] @ g.transform[:3, :3].T, np.eye(3))


def test_no_ground_falls_back_with_warning():
    rng = np.random.default_rng(5)
    xyz, _ = _scene(0.0, 0.0, [0, 0, 10.0], rng, ground=False)
    g = fit_ground(xyz, seed=0)
    assert not g.found and g.warnings and "no ground plane" in g.warnings[0]
    lev = apply_transform(g.transform, xyz)
    assert np.allclose(g.transform[:3, :3], np.eye(3))
    assert abs(np.percentile(lev[:, 2], 0.1)) < 1e-9


def test_rotation_to_z():
    for n in ([0, 0, 1.0], [0.1, -0.2, 0.97], [0, 0, -1.0]):
        n = np.asarray(n) / np.linalg.norm(n)
        assert np.allclose(rotation_to_z(n) @ n, [0, 0, 1])


def test_seeded():
    rng = np.random.default_rng(2)
    xyz, _ = _scene(5.0, 10.0, [0, 0, 0], rng)
    assert np.array_equal(fit_ground(xyz, seed=3).transform, fit_ground(xyz, seed=3).transform)
