"""Oracle preprocessing: stages 1-6 replaced by a synthetic tree's truth (for tests and benchmarks).

:func:`oracle_preprocess` builds the input of :func:`treeskel.pipeline.skeletonise` from a
:class:`~treeskel.synth.SynthTree`: the true levelling transform, the true ground, noise and
minor-branch labels, and a trunk cylinder fitted to the true stem. Scoring the skeleton stages on
it measures stages 7-10 alone, independent of how good the classifiers are.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from treeskel import labels as L
from treeskel.params import PipelineParams
from treeskel.stages.trunk import Cylinder


@dataclass(frozen=True)
class OraclePreprocessed:
    """The fields of ``treeskel.preprocess.Preprocessed`` that the skeleton stages read.

    No ``major_probability``: perfect labels carry no doubt, so the side-branch confidence stage is off.
    ``colour_filtered``: the truth has removed every noise point, fringe included.
    """

    transform: np.ndarray
    sample_index: np.ndarray
    inverse: np.ndarray
    xyz: np.ndarray
    labels: np.ndarray
    cylinder: Cylinder | None
    warnings: list[str] = field(default_factory=list)
    timings: list = field(default_factory=list)
    colour_filtered: bool = True


def _subsample(xyz: np.ndarray, params: PipelineParams) -> tuple[np.ndarray, np.ndarray]:
    try:
        from treeskel.stages.subsample import subsample
    except ImportError:  # pragma: no cover - the subsample stage is part of the package
        n = len(xyz)
        return np.arange(n), np.arange(n)
    s = subsample(xyz, params.subsample)
    return np.asarray(s.index, np.int64), np.asarray(s.inverse, np.int64)


def truth_cylinder(tree, transform: np.ndarray) -> Cylinder:
    """Cylinder through the true trunk nodes between 0.3 and 1.3 m, in the levelled frame."""
    nodes = [n for n in tree.skeleton.nodes if n.kind == "trunk"]
    xyz = np.array([n.xyz for n in nodes], float) @ transform[:3, :3].T + transform[:3, 3]
    radius = np.array([n.radius or 0.0 for n in nodes])
    band = (xyz[:, 2] >= 0.3) & (xyz[:, 2] <= 1.3)
    if band.sum() < 2:
        band = np.ones(len(xyz), bool)
    pts = xyz[band]
    centre = pts.mean(axis=0)
    _, _, vt = np.linalg.svd(pts - centre)
    axis = vt[0] if vt[0][2] >= 0 else -vt[0]
    return Cylinder(centre, axis, float(np.median(radius[band])))


def oracle_preprocess(tree, params: PipelineParams | None = None) -> OraclePreprocessed:
    """Perfect stages 1-6 for a synthetic tree.

    Parameters
    ----------
    tree : SynthTree
    params : PipelineParams, optional
        Only the subsample spacing is used.

    Returns
    -------
    OraclePreprocessed

    Examples
    --------
    >>> from treeskel.synth import SynthParams, make_tree
    >>> tree = make_tree(SynthParams(seed=1001, n_points=30_000))
    >>> pre = oracle_preprocess(tree)
    >>> bool((pre.labels == 4).any()), pre.inverse.shape == (30_000,)
    (True, True)
    """
    params = params or PipelineParams()
    transform = np.asarray(tree.ground_transform, float)
    levelled = tree.cloud.xyz @ transform[:3, :3].T + transform[:3, 3]
    index, inverse = _subsample(levelled, params)
    truth = np.asarray(tree.labels)[index]
    labels = np.where(L.is_major(truth), L.UNASSIGNED, truth).astype(np.int32)
    return OraclePreprocessed(
        transform=transform,
        sample_index=index,
        inverse=inverse,
        xyz=levelled[index],
        labels=labels,
        cylinder=truth_cylinder(tree, transform),
    )
