"""Stage 1: exact minimum spacing and a representative for every input point."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from treeskel.errors import ParameterError
from treeskel.params import SubsampleParams
from treeskel.stages.subsample import subsample


@pytest.mark.parametrize("spacing", [0.005, 0.02])
def test_spacing_and_inverse(spacing):
    rng = np.random.default_rng(3)
    xyz = np.r_[rng.random((30000, 3)) * 0.3, rng.normal(0, 0.01, (5000, 3))]  # uniform + a dense clump
    s = subsample(xyz, SubsampleParams(min_spacing=spacing))
    kept = xyz[s.index]
    d, _ = cKDTree(kept).query(kept, 2)
    assert d[:, 1].min() >= spacing * (1 - 1e-9)
    assert s.inverse.shape == (len(xyz),)
    assert s.inverse.min() >= 0 and s.inverse.max() < len(s.index)
    # every point is represented by a kept point closer than the spacing, kept points by themselves
    assert np.linalg.norm(xyz - kept[s.inverse], axis=1).max() < spacing
    assert (s.inverse[s.index] == np.arange(len(s.index))).all()
    # maximal: no input point is farther than the spacing from every kept point
    dd, _ = cKDTree(kept).query(xyz)
    assert dd.max() < spacing


def test_deterministic_and_sparse_cloud_untouched():
    rng = np.random.default_rng(0)
    xyz = rng.random((5000, 3))
    a, b = subsample(xyz), subsample(xyz.copy())
    assert (a.index == b.index).all() and (a.inverse == b.inverse).all()
    sparse = np.c_[np.arange(50) * 0.01, np.zeros(50), np.zeros(50)]
    assert len(subsample(sparse).index) == 50


def test_large_offsets_and_bad_input():
    rng = np.random.default_rng(1)
    xyz = rng.random((2000, 3)) * 0.1 + [512345.0, 5412345.0, 300.0]
    s = subsample(xyz)
    kept = xyz[s.index]
    d, _ = cKDTree(kept).query(kept, 2)
    assert d[:, 1].min() >= 0.005 * (1 - 1e-6)
    assert len(subsample(np.zeros((0, 3))).index) == 0
    with pytest.raises(ParameterError):
        subsample(np.array([[0.0, 0, 0], [np.nan, 0, 0]]))
