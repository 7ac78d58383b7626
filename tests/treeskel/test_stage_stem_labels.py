"""Stage 10b: trunk points standing out from the stem go to the leading branch beside them."""

import numpy as np
import pytest

from treeskel import labels as L
from treeskel.params import PipelineParams
from treeskel.stages.stem_labels import relabel_above_top, relabel_branch_bases, stem_top_fork


def _stem_with_a_scaffold(seed=0):
    """A 10 cm stem (z 0-1.5 m, slices every 5 cm) and a scaffold leaving it along +x at z = 1 m."""
    rng = np.random.default_rng(seed)
    z = rng.uniform(0, 1.5, 20_000)
    a = rng.uniform(0, 2 * np.pi, 20_000)
    r = 0.1 + rng.normal(0, 0.002, 20_000)
    stem = np.c_[r * np.cos(a), r * np.sin(a), z]
    t = rng.uniform(0.05, 0.6, 3000)  # the scaffold's axis from 5 cm inside the stem outward
    b = rng.uniform(0, 2 * np.pi, 3000)
    scaffold = np.c_[t, 0.03 * np.cos(b), 1.0 + 0.03 * np.sin(b)]
    xyz = np.vstack([stem, scaffold])
    # Stage 7 takes everything within 5 cm of the cylinder as trunk: the scaffold's first 10 cm too.
    labels = np.where(np.r_[np.zeros(len(stem), bool), t > 0.15], L.LEADING_BASE + 1, L.TRUNK)
    truth = np.r_[np.full(len(stem), L.TRUNK), np.full(len(scaffold), L.LEADING_BASE + 1)]
    centres = np.c_[np.zeros(30), np.zeros(30), np.arange(30) * 0.05 + 0.025]
    return xyz, labels, truth, centres, np.full(30, 0.1)


def test_the_base_of_a_scaffold_inside_the_trunk_shell_goes_to_the_scaffold():
    xyz, labels, truth, centres, radii = _stem_with_a_scaffold()
    out = relabel_branch_bases(xyz, labels, centres, radii, np.array([0, 0, 1.0]), margin=0.01, reach=0.1)
    base = (truth == L.LEADING_BASE + 1) & (labels == L.TRUNK)
    outside = base & (np.hypot(xyz[:, 0], xyz[:, 1]) > 0.11)
    assert (out[outside] == L.LEADING_BASE + 1).all()
    stem = truth == L.TRUNK
    assert (out[stem] == L.TRUNK).mean() > 0.999  # the bark stays trunk
    assert (out[labels != L.TRUNK] == labels[labels != L.TRUNK]).all()  # only trunk points change


def test_a_slice_widened_by_the_branch_leaving_it_does_not_hide_the_branch_base():
    # The slice the scaffold leaves from fits 3 cm wider than the stem; its neighbours fit the bark.
    xyz, labels, truth, centres, radii = _stem_with_a_scaffold()
    widened = radii.copy()
    widened[20] = 0.13  # the slice at z = 1.0-1.05 m
    out = relabel_branch_bases(xyz, labels, centres, widened, np.array([0, 0, 1.0]), margin=0.01, reach=0.1)
    base = (truth == L.LEADING_BASE + 1) & (labels == L.TRUNK) & (np.hypot(xyz[:, 0], xyz[:, 1]) > 0.11)
    assert (out[base] == L.LEADING_BASE + 1).all()
    assert (out[truth == L.TRUNK] == L.TRUNK).mean() > 0.999
    # every slice wide (a thicker stem than fitted anywhere): the same points stay trunk
    wide = relabel_branch_bases(xyz, labels, centres, np.full(30, 0.13), np.array([0, 0, 1.0]), margin=0.01, reach=0.1)
    assert (wide[base & (np.hypot(xyz[:, 0], xyz[:, 1]) < 0.14)] == L.TRUNK).all()


def test_margin_zero_and_no_branch_in_reach_keep_the_labels():
    xyz, labels, truth, centres, radii = _stem_with_a_scaffold()
    axis = np.array([0, 0, 1.0])
    assert np.array_equal(relabel_branch_bases(xyz, labels, centres, radii, axis, margin=0, reach=0.1), labels)
    far = relabel_branch_bases(xyz, labels, centres, radii, axis, margin=0.01, reach=0.001)
    assert (far[labels == L.TRUNK] == L.TRUNK).mean() > 0.99


def test_the_parameters_are_validated_and_the_paper_keeps_the_shell():
    assert PipelineParams().trunk.label_margin == pytest.approx(0.01)
    assert PipelineParams.paper().trunk.label_margin == 0
    with pytest.raises(ValueError):
        PipelineParams.model_validate({"trunk": {"label_margin": -0.01}})
    with pytest.raises(ValueError):
        PipelineParams.model_validate({"trunk": {"label_reach": 0}})


def _leader_tree():
    """A stem to z = 1.5 whose tube runs on to 1.8 around a scaffold leaving in line with it (from z 1.5)."""
    rng = np.random.default_rng(1)
    z = rng.uniform(0, 1.8, 20_000)
    a = rng.uniform(0, 2 * np.pi, 20_000)
    tube = np.c_[0.08 * np.cos(a), 0.08 * np.sin(a), z]
    t = rng.uniform(1.8, 2.6, 4000)
    leader = np.c_[0.05 * np.cos(t * 40), 0.05 * np.sin(t * 40), t]
    xyz = np.vstack([tube, leader])
    labels = np.r_[np.full(len(tube), L.TRUNK), np.full(len(leader), L.LEADING_BASE + 2)]
    return xyz, labels


def test_trunk_points_above_the_top_junction_go_to_the_branch_that_runs_on():
    xyz, labels = _leader_tree()
    axis = np.array([0, 0, 1.0])
    out = relabel_above_top(xyz, labels, np.zeros(3), axis, 1.5, margin=0.02, reach=0.5)
    assert (out[xyz[:, 2] > 1.52] == L.LEADING_BASE + 2).all()
    assert (out[xyz[:, 2] <= 1.52] == labels[xyz[:, 2] <= 1.52]).all()
    # out of reach of any branch point, or no branch at all: nothing changes
    low = relabel_above_top(xyz, labels, np.zeros(3), axis, 0.2, margin=0.0, reach=0.3)
    assert (low[xyz[:, 2] < 1.45] == L.TRUNK).all()
    trunk_only = np.full(len(xyz), L.TRUNK)
    assert np.array_equal(relabel_above_top(xyz, trunk_only, np.zeros(3), axis, 0.5, margin=0, reach=1), trunk_only)


def _top(parent, trunk_chain):
    return stem_top_fork(np.asarray(parent), np.ones(len(parent), bool), np.asarray(trunk_chain))


def test_the_stem_top_is_its_highest_division():
    # trunk 0-1-2-3; node 2 carries branch 4, the top node 3 carries only branch 5: the stem divides last at 2
    assert _top([-1, 0, 1, 2, 2, 3], [0, 1, 2, 3]) == 2
    # the top carries two branches: it divides there
    assert _top([-1, 0, 1, 2, 2, 3, 3], [0, 1, 2, 3]) == 3
    # a single branch on the whole stem: the top stays
    assert _top([-1, 0, 1, 2], [0, 1, 2]) == 2


def test_the_top_label_parameters_are_validated_and_the_paper_keeps_the_tube():
    assert PipelineParams().trunk.top_label_margin == pytest.approx(0.05)
    assert PipelineParams.paper().trunk.top_label_margin is None
    with pytest.raises(ValueError):
        PipelineParams.model_validate({"trunk": {"top_label_margin": -0.1}})
    with pytest.raises(ValueError):
        PipelineParams.model_validate({"trunk": {"top_label_reach": 0}})
