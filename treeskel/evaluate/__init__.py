"""The method paper's evaluation: node, edge and point-assignment scores, plus skeleton geometry.

:func:`evaluate` runs everything that the given inputs allow and returns an
:class:`EvaluationReport`; :func:`format_report` prints it beside the paper's numbers. The pieces
are usable alone: :func:`verify_graph` (nodes and edges), :func:`assign_points` and the stage
scores (labels), :func:`skeleton_scores` and :func:`trunk_diameter_error` (geometry),
:func:`reduce_to_forks` (the paper's fork graph). The reference format is in
``docs/reference-graph.md``.

Examples
--------
>>> from treeskel.schema import TreeGraph
>>> g = TreeGraph.model_validate({"root": 0, "nodes": [
...     {"id": 0, "xyz": [0, 0, 0], "kind": "trunk"}, {"id": 1, "xyz": [0, 0, 1], "kind": "trunk"}],
...     "edges": [{"source": 0, "target": 1, "length": 1.0}]})
>>> evaluate(g, g).graph.overall.nodes_true_pct
100.0
"""

from __future__ import annotations

import numpy as np

from treeskel import __version__
from treeskel.errors import ReferenceFormatError
from treeskel.evaluate.graphs import fork_graph, match_nodes, reduce_to_forks, verify_graph
from treeskel.evaluate.loading import load_graph, load_labels
from treeskel.evaluate.params import EvalParams
from treeskel.evaluate.points import (
    assign_from_joint,
    assign_points,
    check_labels,
    ground_tree_score,
    joint_counts,
    major_minor_score,
    noise_filter_score,
    stage_scores,
    stages_from_joint,
)
from treeskel.evaluate.report import PAPER, EvaluationReport, format_report
from treeskel.evaluate.skeleton import (
    measured_diameter,
    sample_edges,
    skeleton_scores,
    trunk_diameter_at,
    trunk_diameter_error,
)
from treeskel.schema.graph import TreeGraph

__all__ = [
    "PAPER", "EvalParams", "EvaluationReport", "assign_points", "check_labels", "evaluate", "fork_graph",
    "format_report", "ground_tree_score", "joint_counts", "load_graph", "load_labels", "major_minor_score",
    "match_nodes", "noise_filter_score", "stage_scores", "stages_from_joint", "reduce_to_forks", "sample_edges", "skeleton_scores", "trunk_diameter_at",
    "trunk_diameter_error", "verify_graph",
]


def check_reference(reference: TreeGraph) -> None:
    """Reject a reference that cannot be scored against (no nodes or no edges)."""
    if len(reference.nodes) < 2 or not reference.edges:
        raise ReferenceFormatError(
            f"reference graph needs at least two nodes and one edge, got {len(reference.nodes)} nodes and {len(reference.edges)} edges"
        )


def evaluate(
    computed: TreeGraph,
    reference: TreeGraph,
    *,
    labels: np.ndarray | None = None,
    truth_labels: np.ndarray | None = None,
    skeleton_reference: TreeGraph | None = None,
    params: EvalParams | None = None,
) -> EvaluationReport:
    """Score a computed tree graph (and optionally its point labels) against a reference.

    Parameters
    ----------
    computed : TreeGraph
        The result to score, e.g. the pipeline's ``graph.json``.
    reference : TreeGraph
        The reference fork graph in the same coordinates (``docs/reference-graph.md``).
    labels, truth_labels : array of shape (n,), optional
        Predicted and true per-point label codes (:mod:`treeskel.labels`); given together, they add
        point assignment and the classification-stage scores.
    skeleton_reference : TreeGraph, optional
        The full reference skeleton (with radii): adds skeleton precision/recall/F1. The trunk
        diameter uses it when given, else ``reference`` if its trunk nodes have radii.
    params : EvalParams, optional

    Returns
    -------
    EvaluationReport

    Raises
    ------
    ReferenceFormatError
        A reference without edges, or label arrays of different lengths or with unknown codes.
    """
    params = params or EvalParams()
    check_reference(reference)
    warnings: list[str] = []
    graph = verify_graph(computed, reference, params)
    if graph.n_computed_nodes == 0:
        warnings.append("the computed graph has no nodes")
    elif not graph.matches:
        warnings.append(
            f"no computed node lies within {params.node_tolerance * 1000:g} mm of a reference node: are both graphs in the same frame?"
        )
    points = None
    stages = []
    if (labels is None) != (truth_labels is None):
        raise ReferenceFormatError("give both predicted labels and truth labels, or neither")
    if labels is not None and truth_labels is not None:
        joint = joint_counts(labels, truth_labels)  # the one pass over the points
        points = assign_from_joint(*joint, population=params.point_population)
        stages = stages_from_joint(joint)
    skeleton = None
    if skeleton_reference is not None:
        skeleton = skeleton_scores(computed, skeleton_reference, tolerance=params.skeleton_tolerance, step=params.sample_step)
    diameter = None
    radius_ref = skeleton_reference if skeleton_reference is not None else reference
    if any(n.kind == "trunk" and n.radius is not None for n in radius_ref.nodes) or measured_diameter(
        radius_ref, params.diameter_height
    ) is not None:
        diameter = trunk_diameter_error(
            computed, radius_ref, height=params.diameter_height, max_extrapolation=params.diameter_max_extrapolation
        )
    return EvaluationReport(
        treeskel_version=__version__, params=params, graph=graph, points=points, stages=stages,
        skeleton=skeleton, trunk_diameter=diameter, warnings=warnings,
    )
