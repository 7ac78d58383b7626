"""The whole method: cloud in, tree graph and a label for every input point out.

:func:`run` is what the command line and the service's workers call. It runs the preprocessing
(stages 1-6: subsample, levelling, ground/noise/outlier filters, major/minor forest; see
:mod:`treeskel.preprocess`) and then :func:`skeletonise` (stages 7-10: trunk, branch nodes, graph,
leading branches), then the branch geometry (:func:`treeskel.geometry.measure`: node radii,
segments, trunk diameters) and the pruning candidates (:func:`treeskel.pruning.find_candidates`),
both through :func:`treeskel.stages.measure.measure_and_prune`. :func:`skeletonise` takes any
:class:`~treeskel.preprocess.Preprocessed`, which is how the benchmarks measure stages 7-10 alone
on perfectly preprocessed synthetic trees.
"""

from __future__ import annotations

import dataclasses
import resource
import time
from collections.abc import Callable

import numpy as np
from scipy.spatial import cKDTree

from treeskel import __version__
from treeskel import labels as L
from treeskel.cloud import Cloud
from treeskel.errors import PipelineError
from treeskel.params import PipelineParams
from treeskel.result import Result
from treeskel.schema import ModelInfo, RunReport, StageTiming, TreeGraph
from treeskel.stages.bark_shell import off_bark, relabel_off_bark
from treeskel.stages.branch_nodes import cluster_branches, point_spacing
from treeskel.stages.contacts import rejoin_contacts
from treeskel.stages.finish import NodeSet, finish_nodes
from treeskel.stages.graph import build_tree
from treeskel.stages.halo import halo_density, label_from_skeleton, nearest_node, sparse_halo
from treeskel.stages.leading import depth_order, find_leading_branches
from treeskel.stages.measure import empty_pruning, measure_and_prune
from treeskel.stages.recentre import recentre_nodes
from treeskel.stages.stem_labels import relabel_above_top, relabel_branch_bases, stem_top_fork
from treeskel.stages.thin_tips import major_share, thin_tips
from treeskel.stages.tip_gaps import tips_across_gaps
from treeskel.stages.trunk import Cylinder, find_trunk
from treeskel.stages.unsure_branches import node_confidence, typical_confidence, unsure_branches

Progress = Callable[[str, float], None]

#: Below this many input points the result carries a warning that it is coarse.
FEW_POINTS = 20_000
#: Fewer input points, or fewer distinct positions after subsampling, than this is an error, not a
#: result: the neighbourhood features, the ground plane and the outlier filter all need about ten
#: neighbours to say anything, so below it even "no woody structure" would be a guess. From here up,
#: a cloud with no woody structure the skeleton can use is a warning and a root-only result.
MIN_POINTS = 10

#: Relative share of the skeleton stages in the progress left after the preprocessing.
_STAGES = (
    ("trunk", 0.1), ("branch_nodes", 0.4), ("graph", 0.3), ("leading_branches", 0.1), ("geometry", 0.07), ("pruning", 0.03),
)


def peak_rss_bytes() -> int:
    """Peak resident memory of this process so far (Linux reports KiB)."""
    return int(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss) * 1024


class _Clock:
    """Per-stage timings and progress reports."""

    def __init__(self, progress: Progress | None, start_fraction: float):
        self.progress = progress
        self.done = start_fraction
        self.scale = 1.0 - start_fraction
        self.timings: list[StageTiming] = []
        self._t = time.perf_counter()

    def stage(self, name: str, share: float) -> None:
        now = time.perf_counter()
        self.timings.append(StageTiming(stage=name, seconds=now - self._t, peak_rss_bytes=peak_rss_bytes()))
        self._t = now
        self.done = min(1.0, self.done + share * self.scale)
        if self.progress is not None:
            self.progress(name, self.done)


def run(
    cloud: Cloud,
    params: PipelineParams | None = None,
    progress: Progress | None = None,
    models=None,
) -> Result:
    """Run the whole pipeline on one tree cloud.

    Parameters
    ----------
    cloud : Cloud
        The input, in any frame and at any offset (coordinates in metres).
    params : PipelineParams, optional
        Defaults to the paper's values.
    progress : callable(stage_name, fraction), optional
        Called after each stage with the overall fraction done (0..1).
    models : ModelSet, optional
        The classifiers; the default set (:func:`treeskel.modelstore.load_default`) when omitted.

    Returns
    -------
    Result
        Graph in the input frame with node radii, segments and trunk diameters, one label per input
        point, the run report and the pruning candidates.

    Raises
    ------
    PipelineError
        When no result is possible: fewer than :data:`MIN_POINTS` points (or distinct positions at
        the subsample spacing), all points at one position, non-finite coordinates, or no tree
        points at all left after the ground and noise filters. A cloud whose filters leave no
        woody structure (no major-branch points, or no trunk in them) is not an error: the result
        keeps every point's filter label, has a single root node and says why in its warnings.
    ModelError
        When no models are given and the default set is missing.

    Examples
    --------
    >>> from treeskel.synth import SynthParams, make_tree     # doctest: +SKIP
    >>> tree = make_tree(SynthParams(seed=1000, n_points=100_000))  # doctest: +SKIP
    >>> result = run(tree.cloud)                                # doctest: +SKIP
    >>> result.labels.shape == (len(tree.cloud),)               # doctest: +SKIP
    True
    """
    from treeskel import modelstore, preprocess

    params = params or PipelineParams()
    started = time.perf_counter()
    if len(cloud) == 0:
        raise PipelineError("the cloud has no points")
    if not np.isfinite(cloud.xyz).all():
        raise PipelineError("the cloud has non-finite coordinates (NaN or infinity)")
    if len(cloud) < MIN_POINTS:
        raise PipelineError(f"the cloud has only {len(cloud)} points; at least {MIN_POINTS} are needed")
    if not np.ptp(cloud.xyz, axis=0).any():
        raise PipelineError(f"all {len(cloud)} points have the same coordinates")
    if models is None:
        models = modelstore.load_default()

    pre = preprocess.run(cloud, params, models, progress)
    return skeletonise(
        cloud, pre, params, progress, models=models, started=started, progress_start=preprocess.PROGRESS_SHARE
    )


def skeletonise(
    cloud: Cloud,
    pre,
    params: PipelineParams | None = None,
    progress: Progress | None = None,
    *,
    models=None,
    started: float | None = None,
    progress_start: float = 0.0,
) -> Result:
    """Stages 7-10 on a preprocessed cloud: trunk, branch nodes, graph, leading branches, labels;
    then branch geometry and pruning candidates.

    Geometry and pruning run on the levelled subsample with each point's own node (its trunk slice
    or k-means cluster). When either fails on an odd graph (a :class:`~treeskel.errors.TreeskelError`),
    the skeleton is kept: the result carries the graph without segments, an empty pruning report
    and a warning saying why.

    Parameters
    ----------
    cloud : Cloud
        The input cloud (for its size; labels are per input point).
    pre : Preprocessed
        ``transform``, ``sample_index``, ``inverse``, ``xyz``, ``labels``, ``cylinder``, ``warnings``, ``timings``;
        optionally ``major_probability`` (per subsampled point, of the forest that made the final
        major/minor call: the context forest where it ran, else the branch forest), without which the
        side-branch confidence stage (``graph.min_side_confidence``) does not run.
    params : PipelineParams, optional
    progress : callable, optional
    models : ModelSet, optional
        Only used to name the models in the report.
    started : float, optional
        ``time.perf_counter()`` at the start of the run, for the total time.
    progress_start : float
        Overall fraction already done when this starts (the preprocessing's share).

    Returns
    -------
    Result
    """
    params = params or PipelineParams()
    started = time.perf_counter() if started is None else started
    clock = _Clock(progress, progress_start)
    warnings = list(getattr(pre, "warnings", []) or [])
    xyz = np.asarray(pre.xyz, float)
    sub_labels = np.asarray(pre.labels, np.int32).copy()
    inverse = np.asarray(pre.inverse, np.int64)
    if len(inverse) != len(cloud):
        raise PipelineError(f"preprocessing mapped {len(inverse)} points, the cloud has {len(cloud)}")

    if len(xyz) < MIN_POINTS:
        raise PipelineError(
            f"the cloud has only {len(xyz)} distinct positions at {1000 * params.subsample.min_spacing:.0f} mm "
            f"spacing ({len(cloud)} input points); at least {MIN_POINTS} are needed"
        )
    major = sub_labels == L.UNASSIGNED
    on_tree = major | (sub_labels == L.MINOR)
    if not on_tree.any():
        raise PipelineError(
            f"no tree points left after the ground and noise filters ({len(sub_labels)} subsampled points: "
            f"{_label_summary(sub_labels)}): is this a tree cloud?"
        )
    if len(cloud) < FEW_POINTS:
        warnings.append(f"only {len(cloud)} points: the skeleton of so sparse a cloud is coarse")
    if not major.any():
        return _root_only(
            cloud, pre, sub_labels, params, models, clock, started, warnings,
            f"no woody structure found: 0 major-branch points after filtering ({len(cloud)} input points, "
            f"{len(sub_labels)} subsampled: {_label_summary(sub_labels)})",
        )

    # Stage 8a (before the trunk, which takes its points from the same major mask): the sparse halo.
    wood = np.flatnonzero(on_tree)
    wood_xyz = xyz[wood]
    halo = np.zeros(len(xyz), bool)
    fringe = np.zeros(len(xyz), bool)
    node_params = params.nodes
    # Without colour nothing else tells the fringe off twigs from the twigs; it is relabelled last, as
    # the tip stages read the minor wood around the skeleton as the scan saw it. In a cloud sparser
    # than the gap rule assumes, a twig's points are as far apart as the fringe is off it.
    twig_test = node_params.minor_halo_ratio > 0 and not getattr(pre, "colour_filtered", False)
    # one KD-tree of the wood serves the spacing and the density
    wood_tree = cKDTree(wood_xyz) if node_params.halo_ratio > 0 or twig_test else None
    twig_test = twig_test and 3 * point_spacing(wood_xyz, tree=wood_tree) <= params.graph.max_gap
    if (node_params.halo_ratio > 0 or twig_test) and len(wood) > node_params.halo_neighbours:
        density = halo_density(wood_xyz, node_params.halo_neighbours, tree=wood_tree)
        halo[wood] = sparse_halo(wood_xyz, major[wood], node_params.halo_ratio, node_params.halo_neighbours,
                                 node_params.halo_offset, density=density)
        if twig_test:
            fringe[wood] = sparse_halo(wood_xyz, (sub_labels == L.MINOR)[wood], node_params.minor_halo_ratio,
                                       node_params.halo_neighbours, offset=0, density=density)
    major &= ~halo

    # Stage 7: trunk.
    trunk = find_trunk(xyz, major, pre.cylinder, params.trunk)
    if trunk is None:
        trunk = find_trunk(xyz, major, _fallback_cylinder(xyz[major]), params.trunk)
        if trunk is not None:
            warnings.append("no trunk cylinder was found: the trunk is taken as a vertical stem under the lowest branch points")
    if trunk is None:
        return _root_only(
            cloud, pre, sub_labels, params, models, clock, started, warnings,
            f"no woody structure found: no trunk in {int(major.sum())} major-branch points ({len(cloud)} input "
            "points); they stay unassigned",
        )
    n_trunk = trunk.n_slices
    clock.stage("trunk", _STAGES[0][1])

    # Stage 8: branch nodes.
    branch_idx = np.nonzero(major & ~trunk.mask)[0]
    clusters = cluster_branches(xyz[branch_idx], params.nodes, seed=params.seed, roots=xyz[trunk.mask])
    clock.stage("branch_nodes", _STAGES[1][1])

    # Stage 9: graph over trunk slices (0..t-1) and clusters (t..).
    node_of_sub = np.full(len(xyz), -1, np.int64)
    node_of_sub[trunk.mask] = trunk.slice_of_point[trunk.mask]
    node_of_sub[branch_idx] = n_trunk + clusters.cluster_of_point
    centres = np.vstack([trunk.centres, clusters.centres])
    in_graph = np.nonzero(node_of_sub >= 0)[0]
    graph_params = params.graph
    spacing = point_spacing(xyz[in_graph])
    if 3 * spacing > graph_params.max_gap:
        # A cloud sparser than the gap rule leaves every cluster isolated: link at three point spacings.
        gap = round(3 * spacing, 4)
        warnings.append(f"sparse cloud (median point spacing {100 * spacing:.1f} cm): clusters linked at {100 * gap:.1f} cm instead of {100 * graph_params.max_gap:.1f} cm")
        graph_params = graph_params.model_copy(update={"max_gap": gap, "bridge_max_gap": max(graph_params.bridge_max_gap, 2 * gap)})
    tree = build_tree(xyz[in_graph], node_of_sub[in_graph], centres, n_trunk, graph_params)
    rejoined_parent, n_rejoined = rejoin_contacts(
        tree.parent, tree.reached, n_trunk, centres, (tree.adjacency.i, tree.adjacency.j),
        max_tip_gap=graph_params.contact_tip_gap,
        max_deviation_deg=graph_params.contact_max_deviation_deg, min_opposite_cos=graph_params.contact_opposite_cos)
    tree = dataclasses.replace(tree, parent=rejoined_parent)
    thin = np.zeros(len(centres), bool)
    if graph_params.min_tip_share > 0:
        share = major_share(xyz[in_graph], node_of_sub[in_graph], xyz[sub_labels == L.MINOR], len(centres),
                            graph_params.tip_share_radius)
        thin = thin_tips(tree.parent, tree.reached, n_trunk, share, centres,
                         min_share=graph_params.min_tip_share, max_length=graph_params.max_tip_cut)
        tree = dataclasses.replace(tree, reached=tree.reached & ~thin, parent=np.where(thin, -1, tree.parent))
    unsure = np.zeros(len(centres), bool)
    probability = getattr(pre, "major_probability", None)
    if graph_params.min_side_confidence > 0 and probability is not None:
        graph_probability = np.asarray(probability)[in_graph]
        confidence, node_points = node_confidence(node_of_sub[in_graph], graph_probability, len(centres))
        typical = typical_confidence(graph_probability[node_of_sub[in_graph] >= n_trunk])
        unsure = unsure_branches(tree.parent, tree.reached, n_trunk, confidence, node_points,
                                 min_confidence=graph_params.min_side_confidence, typical=typical)
        tree = dataclasses.replace(tree, reached=tree.reached & ~unsure, parent=np.where(unsure, -1, tree.parent))
    clock.stage("graph", _STAGES[2][1])

    # Stage 10: leading branches and labels.
    sub_points = np.bincount(node_of_sub[in_graph], minlength=len(centres)).astype(float)
    lead = find_leading_branches(
        tree.parent, tree.reached, n_trunk, centres, sub_points, tree.adjacency, params.graph.merge_small_leading,
        min_length=params.graph.min_spur_length, split_share=params.trunk.top_fork_share,
        split_reach=params.trunk.top_fork_reach,
        in_stem=_in_stem(trunk, centres, params.trunk.inlier_distance), stem_axis=trunk.cylinder.axis,
    )
    if lead.stem_top >= 0:
        # The stem continues above its last tube slice up to where it divides: junctions may sit up there.
        cyl = trunk.cylinder
        trunk = dataclasses.replace(trunk, top=max(trunk.top, float((centres[lead.stem_top] - cyl.point) @ cyl.axis)))
    stub = lead.trunk_stub >= 0
    sub_labels[trunk.mask] = L.TRUNK
    node_code = np.where(lead.branch_of_node > 0, L.LEADING_BASE + lead.branch_of_node, L.UNASSIGNED).astype(np.int32)
    node_code[:n_trunk] = L.TRUNK
    node_code[stub] = L.TRUNK
    node_code[thin | unsure] = L.MINOR
    sub_labels[branch_idx] = node_code[node_of_sub[branch_idx]]
    sub_labels = relabel_branch_bases(xyz, sub_labels, trunk.centres, trunk.radii, trunk.cylinder.axis,
                                      margin=params.trunk.label_margin, reach=params.trunk.label_reach)
    sub_labels = label_from_skeleton(xyz, halo, sub_labels, node_of_sub >= 0, graph_params.max_gap, L.NOISE)

    # Stub nodes are folded into their trunk node: their points count there.
    node_of_sub = np.where((node_of_sub >= 0) & stub[np.maximum(node_of_sub, 0)], lead.trunk_stub[np.maximum(node_of_sub, 0)], node_of_sub)
    node_of_input = node_of_sub[inverse]
    input_points = np.bincount(node_of_input[node_of_input >= 0], minlength=len(centres))
    radii = np.concatenate([trunk.radii, _cluster_radii(xyz[branch_idx], clusters.cluster_of_point, clusters.n_clusters)])
    if node_params.recentre:
        centres, _ = recentre_nodes(centres, xyz, node_of_sub, lead.parent, tree.reached & ~stub, n_trunk,
                                    span=node_params.recentre_span, min_coverage_deg=node_params.recentre_min_coverage_deg)
    nodes = finish_nodes(
        trunk, clusters, centres, lead.parent, tree.reached & ~stub, lead, radii, input_points,
        refine_trunk=params.trunk.refine_nodes, tip_nodes=params.graph.tip_nodes,
        min_spur_length=params.graph.min_spur_length, min_spur_support=params.graph.min_spur_support,
        min_spur_straightness=params.graph.min_spur_straightness, min_spur_clearance=params.graph.min_spur_clearance,
        refold_spurs=params.graph.refold_spurs,
        place_forks="arm_meeting" if params.nodes.method == "level_sets" else "parent_axis",
        point_xyz=xyz, node_of_point=node_of_sub, junction_fit=params.trunk.junction_fit, fork_fit=params.graph.fork_fit,
        junction_tangent=params.trunk.junction_tangent,
    )
    if params.graph.tip_gap_reach > 0:
        moved = tips_across_gaps(nodes.xyz, nodes.parent, nodes.in_tree, nodes.is_trunk, xyz[sub_labels == L.MINOR],
                                 reach=params.graph.tip_gap_reach)
        nodes = dataclasses.replace(nodes, xyz=moved)
    if params.graph.bark_tolerance > 0 and (params.graph.bark_with_colour or not getattr(pre, "colour_filtered", False)):
        off = off_bark(xyz, node_of_sub, nodes.xyz, nodes.parent, nodes.is_trunk, nodes.in_tree,
                       tolerance=params.graph.bark_tolerance,
                       tested_node=nearest_node(xyz, halo, node_of_sub, graph_params.max_gap))
        sub_labels = relabel_off_bark(xyz, sub_labels, off)
    if params.trunk.top_label_margin is not None and params.trunk.refine_nodes and len(nodes.trunk_chain) > 1:
        cyl = trunk.cylinder
        top = float((nodes.xyz[stem_top_fork(nodes.parent, nodes.in_tree, nodes.trunk_chain)] - cyl.point) @ cyl.axis)
        sub_labels = relabel_above_top(xyz, sub_labels, cyl.point, cyl.axis, top,
                                       margin=params.trunk.top_label_margin, reach=params.trunk.top_label_reach)
    sub_labels[fringe & (sub_labels == L.MINOR)] = L.NOISE
    labels = sub_labels[inverse]
    graph, new_id = _tree_graph(pre.transform, nodes, lead, labels)
    clock.stage("leading_branches", _STAGES[3][1])

    # Geometry and pruning: each subsampled point measured on the node that owns it.
    point_node = _graph_node_of_points(node_of_sub, new_id, nodes)
    shares = dict(_STAGES)
    graph, pruning, more = measure_and_prune(
        graph, xyz, point_node, pre.transform, params, stage=lambda name: clock.stage(name, shares[name])
    )
    warnings += more

    report = _report(cloud, pre, labels, params, models, clock, started, warnings, dict(
        n_subsample=int(len(xyz)),
        n_nodes=len(graph.nodes),
        n_trunk_nodes=int(n_trunk),
        n_leading_branches=len(graph.leading_branches),
        n_hole_bridges=int(tree.bridges),
        n_hole_links=int(tree.hole_links),
        n_halo_points=int(halo.sum()),
        n_nodes_left_out=int((~tree.reached).sum()),
        n_tip_nodes_cut=int(thin.sum()),
        n_unsure_nodes_cut=int(unsure.sum()),
        n_contacts_rejoined=int(n_rejoined),
        n_segments=len(graph.segments),
        n_pruning_candidates=len(pruning.candidates),
    ))
    return Result(graph=graph, labels=labels.astype(np.int32), report=report, pruning=pruning)


def _report(cloud, pre, labels, params, models, clock, started, warnings, more_counts) -> RunReport:
    """The run report: label counts plus ``more_counts``, timings of both halves, memory."""
    counts = {L.name(int(c)): int(n) for c, n in zip(*np.unique(labels, return_counts=True), strict=True)}
    counts.update(more_counts)
    return RunReport(
        treeskel_version=__version__,
        parameters=params.model_dump(mode="json"),
        models=_model_infos(models),
        n_input_points=len(cloud),
        counts=counts,
        warnings=warnings,
        timings=_pre_timings(getattr(pre, "timings", None)) + clock.timings,
        total_seconds=time.perf_counter() - started,
        peak_memory_bytes=peak_rss_bytes(),
    )


def _label_summary(labels: np.ndarray) -> str:
    return ", ".join(f"{int(n)} {L.name(int(c))}" for c, n in zip(*np.unique(labels, return_counts=True), strict=True))


def _root_only(cloud, pre, sub_labels, params, models, clock, started, warnings, why: str) -> Result:
    """The honest minimal result when the filters leave no woody structure to skeletonise.

    Every input point keeps what the filters decided (ground, noise, minor branch, or unassigned
    for major-branch points no trunk could be built from); the graph is a single root node at the
    base of the tree points (the coordinate-wise median of the tree points within 10 cm of the
    lowest one, at the lowest one's height, levelled frame), with no points, edges or leading
    branches; the pruning report is empty. ``why`` is the warning that says what happened.
    """
    xyz = np.asarray(pre.xyz, float)
    tree = xyz[(sub_labels == L.UNASSIGNED) | (sub_labels == L.MINOR)]
    low = tree[tree[:, 2] <= tree[:, 2].min() + 0.1]
    base = np.append(np.median(low, axis=0)[:2], tree[:, 2].min())
    transform = np.asarray(pre.transform, float)
    inv = np.linalg.inv(transform)
    root = base @ inv[:3, :3].T + inv[:3, 3]
    graph = TreeGraph(
        transform=transform.tolist(), root=0, edges=[],
        nodes=[{"id": 0, "xyz": tuple(float(v) for v in root), "kind": "trunk", "n_points": 0}],
    )
    warnings = [*warnings, f"{why}: the graph is a single root node at the base of the tree points"]
    pruning = empty_pruning(params.pruning, "no pruning candidates: no woody structure to measure")
    labels = sub_labels[np.asarray(pre.inverse, np.int64)].astype(np.int32)
    clock.stage("minimal_result", 1.0)
    report = _report(cloud, pre, labels, params, models, clock, started, warnings, dict(
        n_subsample=int(len(xyz)), n_nodes=1, n_trunk_nodes=0, n_leading_branches=0, n_hole_bridges=0, n_hole_links=0,
        n_nodes_left_out=0, n_tip_nodes_cut=0, n_unsure_nodes_cut=0, n_contacts_rejoined=0, n_segments=0, n_pruning_candidates=0,
    ))
    return Result(graph=graph, labels=labels, report=report, pruning=pruning)


def _graph_node_of_points(node_of_sub: np.ndarray, new_id: np.ndarray, nodes: NodeSet) -> np.ndarray:
    """Graph node id of each subsampled point, -1 for points on no node.

    Trunk slices above the highest junction were folded into the top trunk node (their points
    count there), so their points go to it; points of folded side spurs stay unassigned: they
    sit beside their fork, not around its axis, and would widen its fitted radius.
    """
    node_id = new_id.copy()
    folded_trunk = nodes.is_trunk & (new_id < 0)
    if len(nodes.trunk_chain):
        node_id[folded_trunk] = new_id[nodes.trunk_chain[-1]]
    return np.where(node_of_sub >= 0, node_id[np.maximum(node_of_sub, 0)], -1)


def _in_stem(trunk, centres: np.ndarray, tolerance: float) -> np.ndarray:
    """Nodes inside the trunk's tube extended upwards from its top slice along the cylinder axis."""
    axis = trunk.cylinder.axis
    rel = centres - trunk.centres[-1]
    along = rel @ axis
    radial = np.linalg.norm(rel - np.outer(along, axis), axis=1)
    return (radial <= trunk.cylinder.radius + tolerance) & (along > -trunk.cylinder.radius)


def _fallback_cylinder(pts: np.ndarray) -> Cylinder | None:
    """A vertical stem under the lowest woody points, for clouds where no trunk cylinder was fitted."""
    if len(pts) < 10:
        return None
    low = pts[pts[:, 2] <= pts[:, 2].min() + 0.3]
    centre = np.median(low, axis=0)
    radius = float(np.clip(np.median(np.linalg.norm(low[:, :2] - centre[:2], axis=1)), 0.01, 1.0))
    return Cylinder(np.array([centre[0], centre[1], pts[:, 2].min()]), np.array([0.0, 0.0, 1.0]), radius)


def _cluster_radii(pts: np.ndarray, cluster: np.ndarray, k: int) -> np.ndarray:
    """Branch radius per cluster from its covariance: points around an axis at radius r have
    variance r^2/2 in each of the two directions across it."""
    if k == 0:
        return np.zeros(0)
    cnt = np.maximum(np.bincount(cluster, minlength=k), 1).astype(float)
    mean = np.column_stack([np.bincount(cluster, pts[:, d], k) for d in range(3)]) / cnt[:, None]
    rel = pts - mean[cluster]
    cov = np.empty((k, 3, 3))
    for a in range(3):
        for b in range(a, 3):
            cov[:, a, b] = cov[:, b, a] = np.bincount(cluster, rel[:, a] * rel[:, b], k) / cnt
    val = np.linalg.eigvalsh(cov)
    return np.sqrt(np.maximum(val[:, 0] + val[:, 1], 0.0))


def _tree_graph(transform, nodes: NodeSet, lead, labels) -> tuple[TreeGraph, np.ndarray]:
    """The nodes as a TreeGraph in the input frame, and the graph id of each node (-1: not in the graph).

    Ids: trunk bottom to top, then branches parents first.
    """
    transform = np.asarray(transform, float)
    inv = np.linalg.inv(transform)
    xyz_in = nodes.xyz @ inv[:3, :3].T + inv[:3, 3]
    order = np.concatenate([nodes.trunk_chain, depth_order(nodes.parent, nodes.in_tree & ~nodes.is_trunk)])
    new_id = np.full(len(nodes.xyz), -1, np.int64)
    new_id[order] = np.arange(len(order))
    out_nodes, edges = [], []
    for old in order:
        k = int(nodes.leading[old])
        r = float(nodes.radius[old])
        out_nodes.append(
            {
                "id": int(new_id[old]),
                "xyz": tuple(float(v) for v in xyz_in[old]),
                "kind": "trunk" if nodes.is_trunk[old] else "branch",
                "leading_branch": k if k > 0 else None,
                "radius": r if np.isfinite(r) and r > 0 else None,
                "n_points": int(nodes.points[old]),
            }
        )
        p = int(nodes.parent[old])
        if p >= 0:
            edges.append(
                {"source": int(new_id[p]), "target": int(new_id[old]), "length": float(np.linalg.norm(xyz_in[old] - xyz_in[p]))}
            )
    lb_points = np.bincount(L.leading_id(labels), minlength=len(lead.base_nodes) + 1)
    leading = [
        {"id": k, "base_node": int(new_id[b]), "n_points": int(lb_points[k])}
        for k, b in enumerate(lead.base_nodes, start=1)
    ]
    graph = TreeGraph(transform=transform.tolist(), root=0, nodes=out_nodes, edges=edges, leading_branches=leading)
    return graph, new_id


def _pre_timings(timings) -> list[StageTiming]:
    if not timings:
        return []
    if isinstance(timings, dict):
        return [StageTiming(stage=str(k), seconds=float(v)) for k, v in timings.items()]
    out = []
    for t in timings:
        if isinstance(t, StageTiming):
            out.append(t)
        elif isinstance(t, dict):
            out.append(StageTiming.model_validate(t))
        else:
            stage, seconds = t[0], t[1]
            out.append(StageTiming(stage=str(stage), seconds=float(seconds)))
    return out


def _model_infos(models) -> list[ModelInfo]:
    if models is None:
        return []
    infos = getattr(models, "infos", None)
    infos = infos() if callable(infos) else infos
    if infos is None:
        return []
    return [i if isinstance(i, ModelInfo) else ModelInfo.model_validate(i) for i in infos]
