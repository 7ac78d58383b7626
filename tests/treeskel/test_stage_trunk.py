"""Stage 7: trunk points, slices, crown base, connectivity, junction heights."""

import numpy as np
import pytest

from tests.treeskel._trees import hand_tree, tube
from treeskel.params import TrunkParams
from treeskel.stages.trunk import Cylinder, Trunk, as_cylinder, find_trunk, junction_height, voxel_components

CYL = ((0, 0, 0.5), (0, 0, 1), 0.1)


def test_slices_are_half_the_diameter_and_centred():
    tree = hand_tree(seed=1, stem=1.2)
    trunk = find_trunk(tree.xyz, np.ones(len(tree.xyz), bool), CYL)
    heights = np.diff(trunk.centres[:, 2])
    assert np.allclose(heights, 0.1, atol=0.01)  # slice height = half the 0.2 m diameter
    assert np.abs(trunk.centres[:, :2]).max() < 0.02
    assert np.allclose(trunk.radii, 0.1, atol=0.015)


def test_stem_ends_where_the_scaffolds_leave():
    tree = hand_tree(seed=2, stem=1.2)
    trunk = find_trunk(tree.xyz, np.ones(len(tree.xyz), bool), CYL)
    top = trunk.top + 0.5  # top is measured from the axis point at z = 0.5
    assert abs(top - tree.stem_top) <= 0.15
    # nothing far above the stem top is trunk
    assert not (trunk.mask & (tree.xyz[:, 2] > tree.stem_top + 0.2)).any()
    # and the stem below the crown is trunk
    stem = (tree.truth == 2) & (tree.xyz[:, 2] < tree.stem_top - 0.15)
    assert trunk.mask[stem].mean() > 0.99


def test_whole_tube_is_kept_in_the_paper_setting():
    tree = hand_tree(seed=2, stem=1.2)
    paper = find_trunk(tree.xyz, np.ones(len(tree.xyz), bool), CYL, TrunkParams(crown_ring_width=0))
    ours = find_trunk(tree.xyz, np.ones(len(tree.xyz), bool), CYL)
    assert paper.mask.sum() >= ours.mask.sum()


def test_disconnected_points_in_the_tube_are_not_trunk():
    rng = np.random.default_rng(3)
    stem = tube((0, 0, 0), (0, 0, 1.0), 0.1, 0.008, rng)
    blob = tube((0, 0.05, 1.6), (0, 0.05, 1.8), 0.02, 0.008, rng)  # inside the tube, 0.6 m above the stem
    xyz = np.vstack([stem, blob])
    trunk = find_trunk(xyz, np.ones(len(xyz), bool), CYL)
    assert trunk.mask[: len(stem)].mean() > 0.99
    assert not trunk.mask[len(stem) :].any()


def test_no_cylinder_or_no_points_gives_none():
    xyz = np.random.default_rng(0).random((100, 3))
    assert find_trunk(xyz, np.ones(100, bool), None) is None
    assert find_trunk(xyz + 10, np.ones(100, bool), CYL) is None


def test_only_major_points_are_considered():
    tree = hand_tree(seed=4)
    major = np.ones(len(tree.xyz), bool)
    major[::2] = False
    trunk = find_trunk(tree.xyz, major, CYL)
    assert not trunk.mask[~major].any()


def test_as_cylinder_accepts_objects_and_points_axis_up():
    cyl = as_cylinder(((1, 2, 3), (0, 0, -2), 0.2))
    assert np.allclose(cyl.axis, [0, 0, 1]) and cyl.radius == 0.2
    assert np.allclose(as_cylinder(cyl).point, cyl.point)


def test_voxel_components_respects_groups():
    xyz = np.array([[0, 0, 0], [0.005, 0, 0], [0.01, 0, 0]], float)
    assert len(set(voxel_components(xyz, 0.01).tolist())) == 1
    assert voxel_components(xyz, 0.01, group=np.array([0, 0, 1])).tolist()[2] != 0


@pytest.mark.parametrize("angle", [20, 45, 80])
def test_junction_height_is_where_the_branch_axis_meets_the_trunk(angle):
    cyl = Cylinder(np.zeros(3), np.array([0, 0, 1.0]), 0.1)
    trunk = Trunk(np.zeros(0, np.int64), np.zeros((1, 3)), np.ones(1), 3.0, np.zeros(3), cyl)
    a = np.radians(angle)
    d = np.array([np.sin(a), 0, np.cos(a)])
    base = np.array([0, 0, 1.5]) + 0.3 * d
    assert junction_height(trunk, base, d) == pytest.approx(1.5, abs=1e-6)
