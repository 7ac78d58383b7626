"""Pre-processing, stages 1-6: from an input cloud to levelled, labelled subsample points.

:func:`run` subsamples (5 mm), levels on the ground plane, removes ground (forest), colour noise
(forest, when the cloud has colour), statistical outliers and disconnected bits, fits the trunk
cylinder and splits the remaining wood into major and minor branches (forest on the Table 1
features and the wood's cross-section, its calls read again in their neighbourhood by the context forest where the cloud is like
its training trees). Everything after it (trunk, nodes, graph, leading branches) works on its result.

Labels of :attr:`Preprocessed.labels`: ``GROUND``, ``NOISE``, ``MINOR``, and ``UNASSIGNED`` for
major-branch wood (trunk included), which the skeleton stages assign to the trunk or a leading branch.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from treeskel import labels as L
from treeskel.cloud import Cloud
from treeskel.errors import ModelError, PipelineError
from treeskel.modelstore import ModelSet, StoredModel
from treeskel.params import PipelineParams
from treeskel.stages import branch_context, colour_noise, features, ground_filter, outliers
from treeskel.stages.branch_context import context_names
from treeskel.stages.cylinder import TrunkCylinder, fit_trunk
from treeskel.stages.ground import apply_transform, fit_ground
from treeskel.stages.subsample import subsample

#: Share of the whole pipeline's progress each pre-processing stage reports (the rest is the skeleton's).
_STAGE_SHARE = {
    "subsample": 0.05, "ground": 0.02, "ground_filter": 0.05, "colour_noise": 0.04,
    "outliers": 0.06, "cylinder": 0.01, "features": 0.12, "branch_classifier": 0.10,
}  # fmt: skip
PROGRESS_SHARE = sum(_STAGE_SHARE.values())


@dataclass(frozen=True)
class Preprocessed:
    """Result of :func:`run`; every array refers to the subsample unless said otherwise.

    Attributes
    ----------
    transform : ndarray of shape (4, 4)
        Input coordinates to the levelled frame (z up, ground at z = 0).
    sample_index : ndarray of shape (m,), int64
        Indices of the subsampled points into the input cloud.
    inverse : ndarray of shape (n,), int64
        For each input point, the index (0..m-1) of its representative in the subsample.
    xyz : ndarray of shape (m, 3), float64
        Levelled coordinates of the subsample.
    labels : ndarray of shape (m,), int32
        ``GROUND``, ``NOISE``, ``MINOR`` or ``UNASSIGNED`` (major wood, trunk included).
    major_probability : ndarray of shape (m,) or None
        The probability of major wood of the forest that made the final call (the context forest
        where it ran, else the branch forest) for the points classified (1 elsewhere).
    cylinder : TrunkCylinder or None
        The trunk cylinder in the levelled frame.
    warnings : list of str
    timings : list of (stage, seconds)
    counts : dict of str to int
        Points removed or kept by each stage (subsample points).
    colour_filtered : bool
        Whether the colour-noise forest ran (the cloud had usable colour): it removes most of the
        photogrammetric fringe, so the skeleton stages need not look for it on the bark.
    """

    transform: np.ndarray
    sample_index: np.ndarray
    inverse: np.ndarray
    xyz: np.ndarray
    labels: np.ndarray
    cylinder: TrunkCylinder | None
    warnings: list[str] = field(default_factory=list)
    major_probability: np.ndarray | None = None
    timings: list[tuple[str, float]] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    colour_filtered: bool = False


def model_feature_names(params: PipelineParams) -> dict[str, tuple[str, ...]]:
    """The feature names each model role must have been trained on to serve ``params``."""
    branches = features.feature_names(params.branches.normalise_counts, params.branches.circle_radii)
    return {"ground": ground_filter.FEATURE_NAMES, "colour_noise": colour_noise.FEATURE_NAMES, "branches": branches,
            "branch_context": branches + context_names(params.branches.context_radii)}  # fmt: skip


def stale_features_version(model: StoredModel) -> int | None:
    """The features version ``model`` was trained on when it is not this treeskel's, else None.

    The names say which columns a model reads, the version what they mean: a definition can change
    under the same name (the forest would then read other numbers than it learnt from, silently).
    """
    version = model.metadata.get("features_version")
    return None if version is None or version == features.FEATURES_VERSION else version


def _check_features(model: StoredModel, names: tuple[str, ...]) -> None:
    version = stale_features_version(model)
    if version is not None:
        raise ModelError(
            f"the {model.info.name} model was trained on features of version {version}, this treeskel computes "
            f"version {features.FEATURES_VERSION}; run `treeskel train` to rebuild the models"
        )
    if not model.feature_names or tuple(model.feature_names) == tuple(names):
        return

    def table_1(cols) -> tuple[str, ...]:
        return tuple(c for c in cols if not c.startswith("circle_"))

    def circles(cols) -> str:
        return ", ".join(c[len("circle_radius_"):] + " cm" for c in cols if c.startswith("circle_radius_")) or "none"

    if table_1(model.feature_names) == table_1(names):
        raise ModelError(
            f"the {model.info.name} model was trained for cross-section radii {circles(model.feature_names)}, not "
            f"{circles(names)}; set branches.circle_radii to those radii or train models for these "
            "(`treeskel train --circle-radii`)"
        )
    if "p_major" in names and tuple(model.feature_names[: names.index("p_major") + 1]) == names[: names.index("p_major") + 1]:
        def radii(cols) -> str:
            return ", ".join(c[len("mean_p_"):] for c in cols if c.startswith("mean_p_")) or "none"

        raise ModelError(
            f"the {model.info.name} model was trained for context radii {radii(model.feature_names)}, not "
            f"{radii(names)}; use those radii or train models for these (`treeskel train`)"
        )
    raise ModelError(
        f"the {model.info.name} model was trained on other features than this treeskel computes; "
        "run `treeskel train` to rebuild the models"
    )


def _colour_usable(rgb: np.ndarray | None) -> str | None:
    """Why the colour cannot be used, or None when it can."""
    if rgb is None:
        return "the cloud has no colour"
    if len(rgb) and (rgb == rgb[0]).all():
        return "the cloud's colour is the same for every point"
    return None


def trunk_points(xyz: np.ndarray, cylinder: TrunkCylinder | None, distance: float) -> np.ndarray | None:
    """Mask of points within ``distance`` of the cylinder surface, or None without a cylinder."""
    if cylinder is None:
        return None
    return np.abs(cylinder.distance(xyz)) <= distance


def run(
    cloud: Cloud,
    params: PipelineParams | None = None,
    models: ModelSet | None = None,
    progress: Callable[[str, float], None] | None = None,
) -> Preprocessed:
    """Stages 1-6 on one cloud.

    Parameters
    ----------
    cloud : Cloud
    params : PipelineParams, optional
    models : ModelSet, optional
        Defaults to :func:`treeskel.modelstore.load_default`.
    progress : callable(stage, fraction), optional
        Called after each stage with the fraction of the whole pipeline done so far (this function
        reports up to :data:`PROGRESS_SHARE`).

    Returns
    -------
    Preprocessed

    Raises
    ------
    PipelineError
        When the cloud has fewer than 3 points.
    ModelError
        When the models are missing or were trained on other features.
    """
    params = params or PipelineParams()
    if models is None:
        from treeskel.modelstore import load_default

        models = load_default()
    for role, names in model_feature_names(params).items():
        if role != "branch_context" or params.branches.context_radii:
            _check_features(getattr(models, role), names)
    if len(cloud) < 3:
        raise PipelineError(f"the cloud has {len(cloud)} points; at least 3 are needed")
    timings: list[tuple[str, float]] = []
    warnings: list[str] = []
    counts: dict[str, int] = {}
    done = [0.0]
    clock = [time.perf_counter()]

    def finished(stage: str) -> None:
        now = time.perf_counter()
        timings.append((stage, now - clock[0]))
        clock[0] = now
        done[0] += _STAGE_SHARE[stage]
        if progress is not None:
            progress(stage, done[0])

    sub = subsample(cloud.xyz, params.subsample)
    counts["subsample"] = len(sub.index)
    finished("subsample")

    plane = fit_ground(cloud.xyz[sub.index], params.ground, seed=params.seed)
    warnings.extend(plane.warnings)
    xyz = apply_transform(plane.transform, cloud.xyz[sub.index])
    labels = np.full(len(xyz), L.UNASSIGNED, dtype=L.DTYPE)
    finished("ground")

    if plane.found:
        labels[ground_filter.classify(models.ground.estimator, xyz, params.ground_filter)] = L.GROUND
    else:
        warnings.append("ground/tree classification skipped: no ground plane")
    counts["ground"] = int((labels == L.GROUND).sum())
    finished("ground_filter")

    why_not = _colour_usable(cloud.rgb) if params.colour_noise.enabled else "disabled by parameter"
    if why_not is None:
        tree = np.flatnonzero(labels == L.UNASSIGNED)
        noise = colour_noise.classify(models.colour_noise.estimator, xyz[tree], cloud.rgb[sub.index][tree])
        labels[tree[noise]] = L.NOISE
        counts["colour_noise"] = int(noise.sum())
    else:
        warnings.append(f"colour-noise classification skipped: {why_not}")
    finished("colour_noise")

    tree = np.flatnonzero(labels == L.UNASSIGNED)
    first_cyl = fit_trunk(xyz[tree], params.cylinder, seed=params.seed)
    out = outliers.remove_outliers(
        xyz[tree], params.outliers, trunk_points(xyz[tree], first_cyl, params.trunk.inlier_distance)
    )
    labels[tree[~out.keep]] = L.NOISE
    counts["statistical_outliers"], counts["disconnected"] = out.n_statistical, out.n_disconnected
    if out.gap > params.outliers.component_gap:
        warnings.append(
            f"sparse cloud: components linked at {100 * out.gap:.1f} cm instead of "
            f"{100 * params.outliers.component_gap:.1f} cm"
        )
    finished("outliers")

    tree = np.flatnonzero(labels == L.UNASSIGNED)
    cylinder = fit_trunk(xyz[tree], params.cylinder, seed=params.seed) if len(tree) else None
    if cylinder is None:
        warnings.append("no trunk cylinder found in the stem band: the cylinder-distance feature is 0")
    finished("cylinder")

    bp = params.branches
    X = features.compute(
        xyz[tree], bp.radii, bp.feature_grids, cylinder, normalise_counts=bp.normalise_counts,
        circle_radii=bp.circle_radii,
    )
    finished("features")

    floor = float(models.branch_context.metadata.get("min_typical_confidence", 0.0))
    gate = branch_context.confidence_gate(floor, bp.context_gate_slack)
    call = branch_context.classify(
        models.branches.estimator, models.branch_context.estimator, X, xyz[tree], bp.predict_voxel, bp.context_radii, gate
    )
    major, probability = call.major, call.probability
    if bp.context_radii and not call.context_applied and len(tree):
        warnings.append(
            f"branch context not applied: the branch forest is less sure of this cloud (typical confidence "
            f"{call.typical:.3f}) than the context model allows ({gate:.3f}: its least sure training tree "
            f"({floor:.3f}) with {bp.context_gate_slack:g} times the uncertainty)"
        )
    labels[tree[~major]] = L.MINOR
    major_probability = np.ones(len(xyz))
    major_probability[tree] = probability
    counts["minor"] = int((~major).sum())
    counts["major"] = int(major.sum())
    finished("branch_classifier")
    return Preprocessed(
        transform=plane.transform,
        sample_index=sub.index,
        inverse=sub.inverse,
        xyz=xyz,
        labels=labels,
        cylinder=cylinder,
        warnings=warnings,
        timings=timings,
        counts=counts,
        major_probability=major_probability,
        colour_filtered="colour_noise" in counts,
    )
