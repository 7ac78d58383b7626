"""Branch geometry and pruning candidates on a finished skeleton, without ever losing the skeleton.

The last two steps of :func:`treeskel.pipeline.skeletonise`: :func:`treeskel.geometry.measure`
(node radii, segments, trunk diameters) and :func:`treeskel.pruning.find_candidates`. A graph they
cannot use (a :class:`~treeskel.errors.TreeskelError`) costs the result its segments and cuts, with
a warning, not the whole run: the skeleton and the labels are still worth returning.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from treeskel.errors import TreeskelError
from treeskel.geometry import measure
from treeskel.params import PipelineParams, PruningParams
from treeskel.pruning import find_candidates
from treeskel.schema import PruningReport, TreeGraph

__all__ = ["empty_pruning", "measure_and_prune"]


def empty_pruning(params: PruningParams, warning: str) -> PruningReport:
    """A pruning report with no candidates, for a tree whose graph could not be measured."""
    return PruningReport(
        profile=params.profile, parameters=params.model_dump(mode="json"), crown_volume=0.0,
        season_cap_share=params.season_cap_share, selected_volume=0.0, candidates=[], warnings=[warning],
    )


def measure_and_prune(
    graph: TreeGraph,
    xyz_levelled: np.ndarray,
    point_node: np.ndarray,
    transform: np.ndarray,
    params: PipelineParams,
    stage: Callable[[str], None] | None = None,
) -> tuple[TreeGraph, PruningReport, list[str]]:
    """Branch geometry, then pruning candidates, without ever losing the skeleton.

    Parameters
    ----------
    graph : TreeGraph
        The skeleton (input frame).
    xyz_levelled : ndarray of shape (m, 3)
        The points the nodes were built from, levelled frame.
    point_node : ndarray of shape (m,)
        Graph node id of each point, -1 for none.
    transform : ndarray of shape (4, 4)
        Input-to-levelled transform.
    params : PipelineParams
        Its ``geometry`` and ``pruning`` sections are used.
    stage : callable(name), optional
        Called once ``"geometry"`` and once ``"pruning"`` are done (the pipeline's timings).

    Returns
    -------
    graph : TreeGraph
        Measured (radii, ``segments``, ``trunk``); the input graph unchanged when the geometry failed.
    pruning : PruningReport
        Empty, with the reason, when the geometry or the pruning failed.
    warnings : list of str
        For the run report: the pruning's own warnings, or why a step failed.

    Only :class:`~treeskel.errors.TreeskelError` is caught (a graph the geometry cannot use); any
    other exception is a bug and propagates.

    Examples
    --------
    >>> from treeskel.schema import Edge, Node
    >>> g = TreeGraph(root=0, nodes=[Node(id=i, xyz=(0, 0, i), kind="trunk") for i in range(3)],
    ...               edges=[Edge(source=0, target=2, length=2), Edge(source=1, target=2, length=1)])
    >>> g2, report, warnings = measure_and_prune(g, np.zeros((0, 3)), np.zeros(0), np.eye(4), PipelineParams())
    >>> g2 is g, report.candidates, warnings[0][:23]
    (True, [], 'branch geometry failed,')
    """
    stage = stage or (lambda name: None)
    try:
        measured = measure(graph, xyz_levelled, point_node, np.asarray(transform, float), params.geometry)
    except TreeskelError as err:
        msg = f"branch geometry failed, the graph has no segments and no pruning candidates: {err}"
        stage("geometry")
        stage("pruning")
        return graph, empty_pruning(params.pruning, msg), [msg]
    stage("geometry")
    try:
        pruning = find_candidates(measured, params.pruning)
    except TreeskelError as err:
        msg = f"pruning failed, no pruning candidates: {err}"
        pruning, warnings = empty_pruning(params.pruning, msg), [msg]
    else:
        warnings = [f"pruning: {w}" for w in pruning.warnings]
    stage("pruning")
    return measured, pruning, warnings
