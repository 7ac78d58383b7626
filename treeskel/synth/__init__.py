"""Synthetic high-stem orchard trees with full ground truth.

A tree is designed in a levelled local frame (:mod:`~treeskel.synth.architecture`,
:mod:`~treeskel.synth.crown`), its bark is sampled like a 5 mm-subsampled photogrammetric cloud
(:mod:`~treeskel.synth.surface`), a meadow, occlusion holes, sky fringe and outliers are added and the
scene is tilted, rotated and offset (:mod:`~treeskel.synth.scene`). The truth
(:mod:`~treeskel.synth.truth`) is in the same frame as the cloud.

Major vs minor: a branch axis is major (skeleton, labelled 10+k) when its base radius is >= 10.5 mm
and it is >= 0.4 m long; major axes end where their radius would fall below 10 mm; minor shoots
(label 3) are at most 7 mm in radius. See :mod:`treeskel.synth.architecture`.

Examples
--------
>>> from treeskel.synth import SynthParams, make_tree
>>> tree = make_tree(SynthParams(seed=7, n_points=20_000))
>>> tree.labels.shape
(20000,)
"""

from treeskel.synth.params import UTM_OFFSET, SynthParams
from treeskel.synth.scene import POINT_KINDS
from treeskel.synth.tree import SynthTree, make_tree
from treeskel.synth.truth import LoadedTruth, load_truth, reference_graph, save_truth

__all__ = [
    "POINT_KINDS",
    "UTM_OFFSET",
    "LoadedTruth",
    "SynthParams",
    "SynthTree",
    "load_truth",
    "make_tree",
    "reference_graph",
    "save_truth",
]
