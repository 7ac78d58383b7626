"""Branch geometry on the skeleton graph: node radii, fork-to-fork segments, trunk diameters.

:func:`measure` is the last step of the pipeline before pruning. It fits a radius at every node
from the node's own points (a robust circle fit in the plane normal to the local branch axis,
tolerant of one-sided coverage and holes, see :mod:`treeskel.geometry.circle`), smooths the radii
along each segment, splits the graph into segments with their lengths, diameters and angles, and
measures the trunk at 0.5 m and 1.3 m above ground. Lengths are metres; angles are degrees in the
levelled frame (z up), because "vertical" means nothing in a tilted scan's own frame.
"""

from __future__ import annotations

import numpy as np

from treeskel.errors import TreeskelError
from treeskel.geometry.radius import fit_node_radii, smooth_radii
from treeskel.geometry.segments import measure_segments
from treeskel.geometry.topology import Topology, split_segments
from treeskel.geometry.trunk import measure_trunk
from treeskel.params import GeometryParams, PipelineParams
from treeskel.schema import TreeGraph

__all__ = ["describe", "measure"]


def _params(params) -> GeometryParams:
    if params is None:
        return GeometryParams()
    if isinstance(params, PipelineParams):
        return params.geometry
    if isinstance(params, GeometryParams):
        return params
    raise TreeskelError(f"measure() takes GeometryParams or PipelineParams, not {type(params).__name__}")


def measure(
    graph: TreeGraph,
    xyz_levelled: np.ndarray,
    point_node: np.ndarray,
    transform: np.ndarray | None = None,
    params: GeometryParams | PipelineParams | None = None,
) -> TreeGraph:
    """Add radii, segments and trunk diameters to a skeleton graph.

    Parameters
    ----------
    graph : TreeGraph
        The skeleton, positions in the input frame.
    xyz_levelled : ndarray of shape (m, 3)
        Points in the levelled frame (z up, ground at z = 0).
    point_node : ndarray of shape (m,)
        Node id of each point, -1 for points on no node.
    transform : ndarray of shape (4, 4), optional
        Input-to-levelled transform; ``graph.transform`` when omitted.
    params : GeometryParams or PipelineParams, optional
        Geometry parameters (defaults when omitted).

    Returns
    -------
    TreeGraph
        A copy of ``graph`` with ``radius`` on every node, ``segments`` and ``trunk`` filled.

    Examples
    --------
    >>> from treeskel.schema import Edge, Node
    >>> t = np.linspace(0, 2 * np.pi, 40, endpoint=False)
    >>> ring = lambda z, r: np.c_[r * np.cos(t), r * np.sin(t), np.full(40, z)]
    >>> nodes = [Node(id=i, xyz=(0, 0, 0.5 * i), kind="trunk") for i in range(4)]
    >>> edges = [Edge(source=i, target=i + 1, length=0.5) for i in range(3)]
    >>> pts = np.vstack([ring(0.5 * i + dz, 0.1) for i in range(4) for dz in (-0.04, 0.0, 0.04)])
    >>> owner = np.repeat(np.arange(4), 120)
    >>> g = measure(TreeGraph(root=0, nodes=nodes, edges=edges), pts, owner)
    >>> round(g.nodes[1].radius, 3), round(g.trunk.diameter_05, 3)
    (0.1, 0.2)
    """
    p = _params(params)
    xyz = np.asarray(xyz_levelled, dtype=float)
    point_node = np.asarray(point_node).astype(np.int64)
    if xyz.ndim != 2 or xyz.shape[1] != 3 or len(point_node) != len(xyz):
        raise TreeskelError(f"measure needs xyz (m, 3) and point_node (m,), got {xyz.shape} and {point_node.shape}")
    if not graph.nodes:
        return graph
    t = np.asarray(graph.transform if transform is None else transform, dtype=float)
    topo = Topology.from_graph(graph, t)
    # Node ids -> positions in topo arrays; unknown ids count as unassigned.
    lookup_ids = topo.ids
    sorter = np.argsort(lookup_ids)
    pos_in_sorted = np.searchsorted(lookup_ids, point_node, sorter=sorter)
    pos_in_sorted = np.clip(pos_in_sorted, 0, len(lookup_ids) - 1)
    node_of_point = sorter[pos_in_sorted]
    node_of_point = np.where((point_node >= 0) & (lookup_ids[node_of_point] == point_node), node_of_point, -1)

    raw_radius, weight = fit_node_radii(
        topo, xyz, node_of_point, axis_span=p.axis_span, min_points=p.min_points,
        min_coverage_deg=p.min_coverage_deg, tolerance=p.fit_tolerance, max_radius=p.max_radius,
        max_points=p.max_fit_points,
    )
    raw_segments, _ = split_segments(topo)
    radius = smooth_radii(topo, raw_segments, raw_radius, weight, p.smoothing, p.smoothing_window, p.default_radius)
    counts = np.bincount(node_of_point[node_of_point >= 0], minlength=len(topo.ids))
    trunk = measure_trunk(
        topo, xyz, node_of_point, half_slice=p.trunk_half_slice, tolerance=p.trunk_fit_tolerance,
        max_radius=p.max_radius, min_points=p.min_points, max_points=4 * p.max_fit_points,
    )
    return _finish(graph, topo, raw_segments, radius, counts, trunk, p)


def _finish(graph, topo, raw_segments, radius, counts, trunk, p: GeometryParams) -> TreeGraph:
    segments = measure_segments(
        topo, raw_segments, radius, counts, direction_span=p.direction_span,
        continuation_max_angle=p.continuation_max_angle_deg, into_crown_angle=p.into_crown_angle_deg,
        radial_min_offset=p.radial_min_offset, radial_max_elevation=p.radial_max_elevation_deg,
        crown_base_length=p.crown_base_length,
    )
    nodes = [
        n.model_copy(update={"radius": float(radius[topo.index[n.id]]),
                             "n_points": n.n_points or int(counts[topo.index[n.id]])})
        for n in graph.nodes
    ]
    return graph.model_copy(update={"nodes": nodes, "segments": segments, "trunk": trunk})


def describe(graph: TreeGraph, params: GeometryParams | PipelineParams | None = None) -> TreeGraph:
    """Segments of a graph whose node radii are already known (a reference or hand-made skeleton).

    Nodes without a radius get ``params.default_radius``; no points are needed, so ``trunk`` is
    left empty.

    Examples
    --------
    >>> from treeskel.schema import Edge, Node
    >>> nodes = [Node(id=0, xyz=(0, 0, 0), kind="trunk", radius=0.1), Node(id=1, xyz=(0, 0, 1), kind="trunk", radius=0.1),
    ...          Node(id=2, xyz=(1, 0, 2), kind="branch", leading_branch=1, radius=0.03)]
    >>> g = describe(TreeGraph(root=0, nodes=nodes, edges=[Edge(source=0, target=1, length=1), Edge(source=1, target=2, length=1.41)]))
    >>> s = g.segments[1]
    >>> round(s.elevation_deg), s.order, round(s.diameter_ratio, 2)
    (45, 1, 0.3)
    """
    p = _params(params)
    if not graph.nodes:
        return graph
    topo = Topology.from_graph(graph)
    radius = np.array([n.radius if n.radius is not None else p.default_radius for n in graph.nodes], dtype=float)
    raw_segments, _ = split_segments(topo)
    counts = np.array([n.n_points for n in graph.nodes], dtype=np.int64)
    return _finish(graph, topo, raw_segments, radius, counts, graph.trunk, p)
