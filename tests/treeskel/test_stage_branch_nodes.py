"""Stage 8: k-means branch nodes."""

import numpy as np

from tests.treeskel._trees import tube
from treeskel.params import NodeParams
from treeskel.stages.branch_nodes import cluster_branches, contract, occupied_voxels

KMEANS = NodeParams(method="kmeans")


def _branch(seed=0, length=1.0, radius=0.02):
    return tube((0, 0, 0), (length, 0, 0), radius, 0.005, np.random.default_rng(seed))


def test_two_clusters_per_100_occupied_voxels():
    xyz = _branch()
    vox = occupied_voxels(xyz, 0.01)
    paper = NodeParams(method="kmeans", split_disconnected=False, contract_radius=0)
    assert cluster_branches(xyz, paper).n_clusters == round(2 * vox / 100)
    assert cluster_branches(xyz, NodeParams(method="kmeans", clusters_per_100_voxels=4, split_disconnected=False)).n_clusters == round(
        4 * vox / 100
    )


def test_same_points_and_seed_give_the_same_clusters():
    xyz = _branch(1)
    a = cluster_branches(xyz, KMEANS, seed=3)
    b = cluster_branches(xyz, KMEANS, seed=3)
    assert np.array_equal(a.cluster_of_point, b.cluster_of_point)
    assert np.array_equal(a.centres, b.centres)


def test_contracted_centres_lie_on_the_axis_of_a_thick_branch():
    xyz = _branch(2, radius=0.08)
    paper = cluster_branches(xyz, NodeParams(method="kmeans", contract_radius=0))
    ours = cluster_branches(xyz, KMEANS)
    off_paper = np.linalg.norm(paper.centres[:, 1:], axis=1)
    off_ours = np.linalg.norm(ours.centres[:, 1:], axis=1)
    assert np.median(off_ours) < 0.02 < np.median(off_paper)


def test_contraction_keeps_the_ends_of_a_branch():
    xyz = _branch(3, length=1.0, radius=0.03)
    moved = contract(xyz, 0.1, 3)
    assert moved[:, 0].max() > 0.97 and moved[:, 0].min() < 0.03
    assert np.abs(moved[:, 1:]).max() < np.abs(xyz[:, 1:]).max()


def test_a_cluster_straddling_a_gap_is_split():
    rng = np.random.default_rng(4)
    a = tube((0, 0, 0), (0.2, 0, 0), 0.01, 0.005, rng)
    b = tube((0, 0.06, 0), (0.2, 0.06, 0), 0.01, 0.005, rng)  # parallel, 4 cm bark to bark
    xyz = np.vstack([a, b])
    p = NodeParams(method="kmeans", clusters_per_100_voxels=0.5, contract_radius=0)
    for c in (cluster_branches(xyz, p), cluster_branches(xyz, p.model_copy(update={"split_disconnected": False}))):
        assert c.n_clusters >= 1
    split = cluster_branches(xyz, p)
    for k in range(split.n_clusters):
        members = split.cluster_of_point == k
        assert members[: len(a)].all() or not members[: len(a)].any()


def test_chunked_kmeans_keeps_the_cluster_density():
    xyz = np.vstack([_branch(5), _branch(6) + [0, 0.5, 0]])
    whole = cluster_branches(xyz, NodeParams(method="kmeans", split_disconnected=False))
    chunked = cluster_branches(xyz, NodeParams(method="kmeans", split_disconnected=False, chunk_points=3000))
    assert abs(chunked.n_clusters - whole.n_clusters) <= 0.1 * whole.n_clusters + 2


def test_empty_input():
    c = cluster_branches(np.zeros((0, 3)))
    assert c.n_clusters == 0 and c.cluster_of_point.shape == (0,)
