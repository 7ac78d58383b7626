"""Putting a synthetic tree together: design, bark points, scene, placement and truth."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from treeskel import labels as L
from treeskel.cloud import Cloud, SourceInfo
from treeskel.schema import TreeGraph
from treeskel.synth import scene
from treeskel.synth.architecture import (
    MAJOR_END_RADIUS,
    MAJOR_MIN_LENGTH,
    MAJOR_MIN_RADIUS,
    MINOR_MAX_RADIUS,
    Architecture,
)
from treeskel.synth.crown import design
from treeskel.synth.defects import DEFECT_KINDS
from treeskel.synth.params import SynthParams
from treeskel.synth.pruning import pruning_truth
from treeskel.synth.surface import build_segments, sample, segment_areas
from treeskel.synth.truth import (
    index_skeleton,
    reference_graph,
    segment_table,
    skeleton_graph,
    trunk_diameter,
)

# share of sampled bark expected to fall inside other tubes at forks (removed), plus slack
_INSIDE_SLACK = 1.10


@dataclass
class SynthTree:
    """A synthetic tree cloud with its truth. See :func:`make_tree`.

    Attributes
    ----------
    cloud : Cloud
        float64 xyz in the final (rotated, tilted, offset) frame; rgb uint8 when ``params.colour``.
    labels : ndarray of int32, shape (n,)
        :mod:`treeskel.labels` codes: 0 ground (soil and grass), 1 noise (fringe, outliers, floating
        clumps), 2 trunk, 3 minor shoots, 10+k leading branch k (every major branch of scaffold k).
    skeleton : TreeGraph
        Trunk and major branches with exact radii (see :mod:`treeskel.synth.truth`), same frame.
    reference : TreeGraph
        The fork-only reference graph (root, forks, tips), ids shared with ``skeleton``.
    point_node : ndarray of int32
        For a trunk or leading-branch point, the skeleton node at the far end of the skeleton edge
        (segment) whose tube it was sampled on: the point lies on the tube around the edge from
        ``parent(point_node)`` to ``point_node`` (on a tip's cap: the tip node). -1 for other points.
    point_kind : ndarray of int8
        Finer truth, indices into :data:`treeskel.synth.POINT_KINDS` (soil, grass, trunk,
        major_branch, minor_branch, fringe, outlier, noise_clump).
    ground_transform : ndarray (4, 4)
        Input frame to the levelled frame (z up, soil surface at z = 0 with grass above it, trunk
        base at the origin).
    trunk_diameter_05, trunk_diameter_13 : float
        True trunk diameter (twice the mean radius of the section) 0.5 m and 1.3 m above ground.
    pruning_truth : list of dict
        Pruning targets (see :func:`treeskel.synth.truth.pruning_truth`).
    params, resolved : SynthParams, dict
        What was asked for and what was drawn (``resolved`` is in ``truth.json``).
    architecture : Architecture
        The generator's own structure (all axes including minor shoots), for debugging and plots.
    """

    cloud: Cloud
    labels: np.ndarray
    skeleton: TreeGraph
    reference: TreeGraph
    point_node: np.ndarray
    point_kind: np.ndarray
    ground_transform: np.ndarray
    trunk_diameter_05: float
    trunk_diameter_13: float
    pruning_truth: list[dict]
    params: SynthParams
    resolved: dict
    architecture: Architecture = field(repr=False)
    timings: dict = field(default_factory=dict, repr=False)
    node_facts: dict = field(default_factory=dict, repr=False)

    def truth_dict(self) -> dict:
        """Everything of the truth that is not an array or a graph (``truth.json``)."""
        return {
            "params": self.params.model_dump(mode="json"),
            "resolved": self.resolved,
            "ground_transform": self.ground_transform.tolist(),
            "trunk_diameter_05": self.trunk_diameter_05,
            "trunk_diameter_13": self.trunk_diameter_13,
            "pruning": self.pruning_truth,
            "segments": segment_table(
                self.skeleton,
                self.reference,
                self.ground_transform,
                self.node_facts.get("order"),
                self.node_facts.get("axis_kind"),
            ),  # fmt: skip
            "point_kinds": list(scene.POINT_KINDS),
            "major_definition": {
                "min_base_radius": MAJOR_MIN_RADIUS,
                "min_length": MAJOR_MIN_LENGTH,
                "end_radius": MAJOR_END_RADIUS,
                "minor_max_radius": MINOR_MAX_RADIUS,
            },
            "label_counts": {
                L.name(int(c)): int(n) for c, n in zip(*np.unique(self.labels, return_counts=True), strict=True)
            },
        }


def noise_factor(radius: np.ndarray) -> np.ndarray:
    """Multiplier of ``noise_sigma`` for a tube of this radius: 1 on thick wood, up to 3 on twigs."""
    return 1 + np.clip(0.006 / np.maximum(radius, 1e-4), 0, 2)


def _resolve(p: SynthParams, rng: np.random.Generator) -> dict:
    # every value is drawn even when given, so fixing one parameter does not change the others
    drawn = {
        "clear_stem": rng.uniform(1.4, 2.0),
        "n_leading": int(rng.integers(3, 7)),
        "trunk_radius": rng.uniform(0.08, 0.14),
        "tilt_deg": rng.uniform(1.0, 6.0),
        "rotation_deg": rng.uniform(0, 360),
        "tilt_azimuth_deg": rng.uniform(0, 360),
        "n_defects": int(rng.integers(2, 6)),
        "defect_order": [str(k) for k in rng.permutation(DEFECT_KINDS)],
        "central_leader": bool(rng.random() < 0.35),
    }
    for key in ("clear_stem", "n_leading", "trunk_radius", "tilt_deg", "rotation_deg", "n_defects", "central_leader"):
        if getattr(p, key) is not None:
            drawn[key] = getattr(p, key)
    if not p.defects:
        drawn["n_defects"] = 0
    return drawn


_STAGES = ("design", "bark", "scene", "colour", "place", "truth")


def make_tree(params: SynthParams, progress: Callable[[str, float], None] | None = None) -> SynthTree:
    """Make one synthetic high-stem orchard tree with full truth.

    Parameters
    ----------
    params : SynthParams
    progress : callable, optional
        Called as ``progress(stage, fraction_done)`` after each stage (design, bark, scene, colour,
        place, truth); per-stage seconds end up in ``SynthTree.timings``.

    Returns
    -------
    SynthTree
        ``cloud`` in the final (tilted, rotated, offset) frame, ``labels`` per point, the
        ``skeleton`` and ``reference`` graphs in the same frame, and the truth extras.

    Examples
    --------
    >>> from treeskel.synth import SynthParams, make_tree
    >>> t = make_tree(SynthParams(seed=7, n_points=20_000))
    >>> len(t.cloud) == len(t.labels) == 20_000
    True
    >>> t.skeleton.root
    0
    """
    timings: dict[str, float] = {}
    t_last = [time.perf_counter()]

    def tick(name: str) -> None:
        now = time.perf_counter()
        timings[name] = round(now - t_last[0], 4)
        t_last[0] = now
        if progress is not None:
            progress(name, (_STAGES.index(name) + 1) / len(_STAGES))

    seeds = np.random.SeedSequence(params.seed).spawn(5)
    r_res, r_arch, r_surf, r_scene, r_col = (np.random.default_rng(s) for s in seeds)
    res = _resolve(params, r_res)
    kinds = [res["defect_order"][i % len(DEFECT_KINDS)] for i in range(res["n_defects"])]
    arch = design(r_arch, res["clear_stem"], res["n_leading"], res["trunk_radius"], params.pipe_exponent, kinds,
                  central_leader=res["central_leader"])  # fmt: skip
    seg = build_segments(arch)
    sk = index_skeleton(arch)
    tick("design")

    n = params.n_points
    n_out = int(round(params.outlier_rate * n))
    n_fringe = int(round(params.fringe_rate * n))
    n_ground = int(round(params.ground_share * n)) if params.ground else 0
    n_tree = n - n_out - n_fringe - n_ground

    seg_mid_radius = 0.5 * (seg.r0 + seg.r1)
    density = scene.DensityField(r_surf, params.density_variation, grass=params.ground)
    areas = segment_areas(seg)
    mean_keep = float(np.sum(areas * density(0.5 * (seg.a + seg.b))) / areas.sum())
    want = n_tree * _INSIDE_SLACK / (1 - params.hole_rate) / mean_keep
    spacing = float(np.sqrt(areas.sum() / want))
    for _ in range(4):
        xyz, nrm, sid = sample(seg, arch, spacing, r_surf)
        keep = r_surf.random(len(xyz), dtype=np.float32) < density(xyz)
        xyz, nrm, sid = xyz[keep], nrm[keep], sid[keep]
        keep = scene.hole_mask(r_surf, xyz, nrm, seg.axis[sid], len(arch.axes), params.hole_rate, arch.trunk_top,
                               radius=seg_mid_radius[sid])  # fmt: skip
        xyz, nrm, sid = xyz[keep], nrm[keep], sid[keep]
        if len(xyz) >= n_tree:
            break
        # rare: fewer points than expected (small trees, many forks); sample a little denser
        spacing *= float(np.sqrt(len(xyz) / (n_tree * 1.05)))
    if len(xyz) > n_tree:
        xyz, nrm, sid = _thin_to(r_surf, n_tree, xyz, nrm, sid)
    elif len(xyz) < n_tree:
        # never seen in practice: make up a deficit with doubly reconstructed points (the noise
        # added below separates them)
        extra = r_surf.integers(0, len(xyz), n_tree - len(xyz))
        xyz, nrm, sid = np.vstack([xyz, xyz[extra]]), np.vstack([nrm, nrm[extra]]), np.concatenate([sid, sid[extra]])
    tick("bark")
    if params.noise_sigma > 0:
        # photogrammetry reconstructs thin wood less sharply: noise grows on thin branches
        sigma = params.noise_sigma * noise_factor(seg_mid_radius[sid])
        xyz = xyz + r_surf.normal(0, 1, xyz.shape) * sigma[:, None]

    # per-segment truth, then per point
    leading = np.array([ax.leading for ax in arch.axes])
    seg_label = np.where(seg.trunk, L.TRUNK, np.where(seg.major, L.LEADING_BASE + leading[seg.axis], L.MINOR))
    seg_kind = np.where(seg.trunk, scene.TRUNK_BARK, np.where(seg.major, scene.MAJOR_BARK, scene.MINOR_BARK))
    seg_node = np.array(
        [sk.ids[(a, j)] if m else -1 for a, j, m in zip(seg.axis, seg.node, seg.major, strict=True)], dtype=np.int32
    )
    tree_label = seg_label[sid].astype(L.DTYPE)
    tree_kind = seg_kind[sid].astype(np.int8)
    tree_node = seg_node[sid]

    f_xyz, f_src = scene.fringe_points(r_scene, n_fringe, xyz, nrm, seg_mid_radius[sid])
    parts_xyz = [xyz, f_xyz]
    parts_kind = [tree_kind, np.full(len(f_xyz), scene.FRINGE, np.int8)]
    parts_nrm = [nrm, nrm[f_src] if len(f_xyz) else np.empty((0, 3), np.float32)]
    if n_ground:
        rho = np.hypot(xyz[:, 0], xyz[:, 1])
        crown_r = float(np.quantile(rho, 0.995))
        g_xyz, g_kind = scene.ground_points(
            r_scene,
            n_ground,
            max(crown_r, 1.5),
            max(crown_r, 1.5) + r_scene.uniform(0.6, 1.5),
            float(arch.axes[0].r_in[0]),
        )
        parts_xyz.append(g_xyz)
        parts_kind.append(g_kind)
        parts_nrm.append(np.tile(np.array([[0, 0, 1]], np.float32), (len(g_xyz), 1)))
    if n_out:
        o_xyz, o_kind = scene.outlier_points(r_scene, n_out, xyz.min(axis=0), xyz.max(axis=0))
        parts_xyz.append(o_xyz)
        parts_kind.append(o_kind)
        parts_nrm.append(np.tile(np.array([[0, 0, 1]], np.float32), (len(o_xyz), 1)))
    tick("scene")
    all_xyz = np.vstack(parts_xyz)
    all_kind = np.concatenate(parts_kind)
    n_all = len(all_xyz)
    labels = np.full(n_all, L.NOISE, L.DTYPE)
    labels[: len(xyz)] = tree_label
    is_ground = (all_kind == scene.SOIL) | (all_kind == scene.GRASS)
    labels[is_ground] = L.GROUND
    point_node = np.full(n_all, -1, np.int32)
    point_node[: len(xyz)] = tree_node
    rgb = None
    if params.colour:
        all_nrm = np.vstack(parts_nrm)
        rgb = scene.colours(r_col, all_xyz, all_nrm, all_kind)
        if len(f_xyz):
            fr = slice(len(xyz), len(xyz) + len(f_xyz))
            a = r_col.uniform(0.45, 1.0, (len(f_xyz), 1))
            rgb[fr] = np.clip(a * rgb[fr] + (1 - a) * rgb[f_src], 0, 255).astype(np.uint8)
        del all_nrm
    tick("colour")
    # points in a scanner-like arbitrary order, not grouped by what they are
    order = r_scene.permutation(n_all)
    all_kind, labels, point_node = all_kind[order], labels[order], point_node[order]
    rgb = None if rgb is None else rgb[order]
    M = scene.scene_matrix(res["rotation_deg"], res["tilt_deg"], res["tilt_azimuth_deg"], params.offset)
    G = scene.invert_rigid(M)
    world = scene.place(all_xyz, order, M)
    del all_xyz
    tick("place")
    cloud = Cloud(world, rgb=rgb, source=SourceInfo(format="memory", header={"generator": "treeskel.synth"}))

    node_points = np.bincount(point_node[point_node >= 0], minlength=len(sk.radius))
    lead_base = {}
    for ax in arch.axes:
        if ax.kind == "scaffold" and len(ax.pts) > 1:
            lead_base[ax.leading] = sk.ids[(ax.id, 1)]
    lead_pts = {k: int(np.sum(labels == L.leading(k))) for k in lead_base}
    skeleton = skeleton_graph(sk, M, G, node_points, lead_base, lead_pts)
    reference = reference_graph(skeleton)
    trunk = arch.axes[0]
    tick("truth")
    res = res | {
        "clear_stem_actual": arch.clear_stem,
        "trunk_top": arch.trunk_top,
        "spacing": spacing,
        "n_axes": len(arch.axes),
        "n_major_axes": len(arch.majors()),
    }
    return SynthTree(
        cloud=cloud,
        labels=labels,
        skeleton=skeleton,
        reference=reference,
        point_node=point_node,
        point_kind=all_kind,
        ground_transform=G,
        trunk_diameter_05=trunk_diameter(trunk, 0.5),
        trunk_diameter_13=trunk_diameter(trunk, 1.3),
        pruning_truth=pruning_truth(arch, sk, M),
        params=params,
        resolved=res,
        architecture=arch,
        timings=timings,
        node_facts={"order": sk.extra["order"], "axis_kind": sk.extra["axis_kind"]},
    )


def _thin_to(rng: np.random.Generator, n: int, *arrays):
    """Exactly ``n`` of the rows, chosen at random, order kept (cheaper than a full permutation)."""
    m = len(arrays[0])
    keep = rng.random(m) < n / m
    diff = int(keep.sum()) - n
    idx = np.flatnonzero(keep if diff >= 0 else ~keep)
    flip = idx[rng.choice(len(idx), abs(diff), replace=False)]
    keep[flip] = diff < 0
    return tuple(a[keep] for a in arrays)
