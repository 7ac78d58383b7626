"""Training the four classifiers (``treeskel train``), deterministically, on synthetic or labelled trees.

Default models are trained on synthetic trees (:func:`treeskel.synth.make_tree`) with seeds
``seed * n_trees + i`` for ``i < n_trees``, which must stay below :data:`FIRST_EVALUATION_SEED`
(1000): synthetic seeds from 1000 on are reserved for evaluation and benchmarks, so no benchmark
tree is ever a training tree. Every training tree draws its own tilt (0-10 deg), hole rate
(0.05-0.5), point count (80 k - 1.2 M, log-uniform: the features count neighbours, so the forest
must see sparse clouds and clouds that saturate the 5 mm spacing), and whether it has colour and
ground, from the training seed.

Users can train on their own clouds instead: PLY/LAS files with a per-point ``label`` field holding
the codes of :mod:`treeskel.labels` (0 ground, 1 noise, 2 trunk, 3 minor, 10+k leading branch k).
A role the clouds cannot teach (no ground points, no colour) is trained on synthetic trees, and the
model's metadata says so.

Rows per tree and role are capped (``rows_per_tree``) so training time does not grow with the point
count; the same rows come out for the same inputs and seed. Making a synthetic tree and its rows is
mostly single-threaded, so the trees are made in parallel processes (one per core); each tree's rows
depend on its seed alone, so the models are the same whatever the number of processes.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from treeskel import labels as L
from treeskel.cloud import Cloud
from treeskel.errors import ParameterError, TreeskelError
from treeskel.params import PipelineParams

FIRST_EVALUATION_SEED = 1000
DEFAULT_TREES = 32
#: Cap on the rows each training tree gives each model.
DEFAULT_ROWS = 8_000
#: Bumped whenever the training rows or targets change: ``treeskel train --if-missing`` retrains
#: synthetic models of an older version. 2: fringe-dominated voxels are minor targets. 3: the
#: context forest (``branch_context``) joins the set. 4: 32 trees of 8000 rows (was 12 of 4000).
#: 5: the branch forests also learn the cross-section columns (``branches.circle_radii``).
TRAINING_VERSION = 5


def synthetic_tree(seed: int, points: tuple[int, int] = (80_000, 1_200_000)):
    """The synthetic training (or evaluation) tree of ``seed``, with conditions drawn from the seed.

    Returns ``(cloud, labels)``.
    """
    from treeskel.synth.params import SynthParams
    from treeskel.synth.tree import make_tree

    rng = np.random.default_rng(10_000 + seed)
    sp = SynthParams(
        seed=seed,
        # log-uniform: sparse clouds (above the 5 mm spacing) and saturated ones are both common
        n_points=int(np.clip(np.exp(rng.uniform(np.log(points[0]), np.log(points[1]))), points[0], points[1])),
        tilt_deg=float(rng.uniform(0, 10)),
        hole_rate=float(rng.uniform(0.05, 0.5)),
        colour=bool(rng.random() < 0.5),
        ground=bool(rng.random() < 0.85),
    )
    tree = make_tree(sp)
    return tree.cloud, tree.labels


def _cap(rng: np.random.Generator, n: int, cap: int) -> np.ndarray:
    return np.arange(n) if n <= cap else np.sort(rng.choice(n, cap, replace=False))


def training_rows(
    cloud: Cloud, truth: np.ndarray, params: PipelineParams, seed: int, rows_per_tree: int, with_voxels: bool = False
):
    """Feature rows and targets per role from one labelled cloud, as the pipeline would see them.

    The ground rows come from the pipeline's own subsample, levelling and candidate band; the colour
    rows from the points that are not ground; the branch rows from the tree wood (trunk, minor,
    leading, unassigned), with features computed on what that stage sees at run time (wood, plus
    the fringe noise when the cloud has no colour, after outlier removal, with the trunk cylinder),
    as voxel rows when ``params.branches.predict_voxel`` is set (target: at least half of the voxel's points are major wood). Target 1 is ground, noise and major respectively.

    Returns a dict role -> ``(X, y)``; with ``with_voxels``, also the tree's :class:`BranchVoxels`
    (None when it teaches no branch rows), for the context forest.
    """
    from treeskel.stages import branch_classifier, colour_noise, features, ground_filter, outliers
    from treeskel.stages.cylinder import fit_trunk
    from treeskel.stages.ground import apply_transform, fit_ground
    from treeskel.stages.subsample import subsample

    rng = np.random.default_rng(seed)
    voxels = None
    truth = np.asarray(truth)
    sub = subsample(cloud.xyz, params.subsample)
    lab = truth[sub.index]
    plane = fit_ground(cloud.xyz[sub.index], params.ground, seed=params.seed)
    xyz = apply_transform(plane.transform, cloud.xyz[sub.index])
    rows: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    if plane.found and (lab == L.GROUND).any():
        cand, X = ground_filter.band_features(xyz, params.ground_filter)
        Xv, inverse = branch_classifier.voxel_rows(xyz[cand], X, params.ground_filter.predict_voxel)
        yv = branch_classifier.voxel_targets(inverse, lab[cand] == L.GROUND)
        pick = _cap(rng, len(yv), rows_per_tree)
        rows["ground"] = (Xv[pick], yv[pick])
    not_ground = np.flatnonzero(lab != L.GROUND)
    if cloud.rgb is not None and (lab[not_ground] == L.NOISE).any():
        X = colour_noise.features(xyz[not_ground], cloud.rgb[sub.index][not_ground])
        pick = _cap(rng, len(not_ground), rows_per_tree)
        rows["colour_noise"] = (X[pick], (lab[not_ground[pick]] == L.NOISE).astype(np.int8))
    # The branch forest sees the wood plus whatever noise the earlier stages leave (with colour the
    # colour forest takes nearly all of it; without colour the fringe stays), after outlier removal:
    # the features are computed on that, the rows and targets come from its wood.
    ctx = np.flatnonzero(L.is_tree(lab) | ((lab == L.NOISE) & (cloud.rgb is None)))
    if len(ctx) and (lab[ctx] == L.MINOR).any():
        first = fit_trunk(xyz[ctx], params.cylinder, seed=params.seed)
        near = None if first is None else np.abs(first.distance(xyz[ctx])) <= params.trunk.inlier_distance
        ctx = ctx[outliers.remove_outliers(xyz[ctx], params.outliers, near).keep]
        cyl = fit_trunk(xyz[ctx], params.cylinder, seed=params.seed)
        X = features.compute(
            xyz[ctx], params.branches.radii, params.branches.feature_grids, cyl,
            normalise_counts=params.branches.normalise_counts, circle_radii=params.branches.circle_radii,
        )
        Xv, inverse, centroids, counts = branch_classifier.voxel_table(xyz[ctx], X, params.branches.predict_voxel)
        # Target: at least half of the voxel's points are major wood. Voxels of fringe alone, and
        # voxels the fringe outnumbers the wood in, are minor: at run time their points take the
        # voxel's class, and fringe taken for major wood grows false nodes and links between
        # branches (held-out trees without colour lost up to 20 points of node matching to it).
        yv = branch_classifier.voxel_targets(inverse, L.is_major(lab[ctx]))
        pick = _cap(rng, len(yv), rows_per_tree)
        rows["branches"] = (Xv[pick], yv[pick])
        if with_voxels:
            voxels = BranchVoxels(Xv, yv, centroids, counts, pick)
    return (rows, voxels) if with_voxels else rows


@dataclass(frozen=True)
class BranchVoxels:
    """Every branch row of one training tree (uncapped), where it lies, and which rows were kept."""

    X: np.ndarray
    y: np.ndarray
    centroids: np.ndarray
    counts: np.ndarray
    pick: np.ndarray


def context_training_rows(tables: list[BranchVoxels], params: PipelineParams, seed: int, n_jobs: int):
    """Rows and targets of the context forest, from out-of-fold first-forest probabilities, and each
    tree's :func:`~treeskel.stages.branch_context.typical_confidence` under them.

    At run time the first forest has never seen the tree it classifies, so its probabilities on a
    training tree must come from a forest that did not learn from that tree: the trees are split in
    two alternating halves, each classified by a forest fitted on the other half's rows. A single tree
    is split instead into two checkerboards of 0.5 m cells (the halves then never share a cell). That
    is a weaker separation (neighbouring cells are the same tree, and the 15 cm features reach across
    cell borders), so with one labelled cloud the probabilities, and the gate's floor taken from them,
    come out somewhat surer than at run time.
    """
    from treeskel.stages.branch_classifier import predict_rows
    from treeskel.stages.branch_context import context_features, context_rows, settled, typical_confidence

    if len(tables) >= 2:
        groups = [np.full(len(t.y), i % 2) for i, t in enumerate(tables)]
    else:
        groups = [np.floor(t.centroids / 0.5).astype(np.int64).sum(axis=1) % 2 for t in tables]
    proba = [np.zeros(len(t.y)) for t in tables]
    for g in (0, 1):
        X = np.concatenate([t.X[t.pick][gr[t.pick] != g] for t, gr in zip(tables, groups, strict=True)])
        y = np.concatenate([t.y[t.pick][gr[t.pick] != g] for t, gr in zip(tables, groups, strict=True)])
        if len(np.unique(y)) < 2:
            raise TreeskelError("a half of the branch training rows holds only one class; add clouds that have both")
        half = _forest("branches", params, seed, n_jobs).fit(X, y)
        for t, gr, p in zip(tables, groups, proba, strict=True):
            if (gr == g).any():
                p[gr == g] = settled(predict_rows(half, t.X[gr == g])[1])
    radii = params.branches.context_radii
    X = [context_rows(t.X[t.pick], p[t.pick], context_features(t.centroids, t.counts, p, radii)[t.pick]) for t, p in zip(tables, proba, strict=True)]
    typical = [typical_confidence(p, t.counts) for t, p in zip(tables, proba, strict=True)]
    return np.concatenate(X), np.concatenate([t.y[t.pick] for t in tables]), typical


def _one_synthetic(s: int, tree_points: tuple[int, int], params: PipelineParams, seed: int, rows_per_tree: int):
    cloud, truth = synthetic_tree(s, tree_points)
    taught, voxels = training_rows(cloud, truth, params, seed + s, rows_per_tree, with_voxels=True)
    return s, len(cloud), taught, voxels


def _synthetic_rows(seeds, tree_points, params, seed, rows_per_tree, n_jobs) -> Iterator[tuple]:
    """``(seed, points, rows, voxels)`` of every synthetic training tree, in seed order.

    Several trees are made at once in spawned processes (never forked: the parent may already run
    OpenMP threads); a handful of trees is made here, where starting processes would cost more.
    """
    workers = min(len(seeds), os.cpu_count() or 1) if n_jobs < 0 else min(len(seeds), n_jobs)
    if workers < 2 or len(seeds) < 4:
        for s in seeds:
            yield _one_synthetic(s, tree_points, params, seed, rows_per_tree)
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor
    from functools import partial

    job = partial(_one_synthetic, tree_points=tree_points, params=params, seed=seed, rows_per_tree=rows_per_tree)
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        yield from pool.map(job, seeds)


def _forest(role: str, params: PipelineParams, seed: int, n_jobs: int):
    from sklearn.ensemble import RandomForestClassifier

    if role == "branches":
        from treeskel.stages.branch_classifier import make_forest

        return make_forest(params.branches, seed, n_jobs)
    p = params.ground_filter if role == "ground" else params.colour_noise
    return RandomForestClassifier(
        n_estimators=p.n_estimators, max_depth=p.max_depth, min_samples_leaf=2, random_state=seed, n_jobs=n_jobs
    )


def _read_labelled(path: Path) -> tuple[Cloud, np.ndarray]:
    from treeskel import io

    cloud = io.read(path)
    for key in ("label", "labels", "Label"):
        if key in cloud.extra:
            return cloud, np.asarray(cloud.extra[key]).astype(L.DTYPE)
    raise ParameterError(f"{path} has no per-point 'label' field (codes of treeskel.labels) to train on")


def train(
    out_dir: Path | str,
    n_trees: int = DEFAULT_TREES,
    seed: int = 0,
    from_clouds: Iterable[Path | str] | None = None,
    params: PipelineParams | None = None,
    rows_per_tree: int = DEFAULT_ROWS,
    tree_points: tuple[int, int] = (80_000, 1_200_000),
    n_jobs: int = -1,
    progress: Callable[[str], None] | None = None,
) -> dict:
    """Train the ground, colour-noise and branch forests and save them in ``out_dir``.

    Parameters
    ----------
    out_dir : path
    n_trees : int
        Synthetic training trees (ignored for roles the ``from_clouds`` teach).
    seed : int
        Seed of the forests and of the training-tree seeds.
    from_clouds : paths, optional
        Labelled clouds to train on instead of synthetic trees.
    params : PipelineParams, optional
        Forest sizes and feature settings (the paper's by default).
    rows_per_tree : int
        Cap on the rows each tree gives each role.
    tree_points : (int, int)
        Range the synthetic trees' point counts are drawn from.

    Returns
    -------
    dict
        Role to :class:`~treeskel.schema.ModelInfo`, plus ``"seconds"``.
    """
    from treeskel.modelstore import FORMAT_VERSION, ROLES, save
    from treeskel.preprocess import model_feature_names
    from treeskel.stages import features

    params = params or PipelineParams()
    say = progress or (lambda msg: None)
    t0 = time.perf_counter()
    rows: dict[str, list[tuple[np.ndarray, np.ndarray]]] = {r: [] for r in ROLES}
    # The context forest learns from the branch forest's out-of-fold calls on the same trees.
    tables: list[BranchVoxels] = []
    sources: dict[str, str] = {}
    for path in from_clouds or ():
        cloud, truth = _read_labelled(Path(path))
        taught, voxels = training_rows(cloud, truth, params, seed, rows_per_tree, with_voxels=True)
        for role, r in taught.items():
            rows[role].append(r)
            sources[role] = "user"
        tables += [voxels] if voxels is not None else []
        say(f"rows from {path}")
    missing = [r for r in ROLES if not rows[r] and r != "branch_context"]
    seeds = [seed * n_trees + i for i in range(n_trees)]
    if missing and seeds and max(seeds) >= FIRST_EVALUATION_SEED:
        raise ParameterError(
            f"training seeds reach {max(seeds)}; synthetic seeds from {FIRST_EVALUATION_SEED} on are for evaluation"
        )
    for s, n_points, taught, voxels in _synthetic_rows(seeds if missing else [], tree_points, params, seed, rows_per_tree, n_jobs):
        for role, r in taught.items():
            if role in missing:
                rows[role].append(r)
                sources.setdefault(role, "synthetic")
        if "branches" in missing and voxels is not None:
            tables.append(voxels)
        say(f"rows from synthetic tree {s} ({n_points} points)")
    extra: dict[str, dict] = {r: {} for r in ROLES}
    if tables:
        Xc, yc, typical = context_training_rows(tables, params, seed, n_jobs)
        rows["branch_context"] = [(Xc, yc)]
        sources["branch_context"] = sources["branches"]
        # The context forest is trusted only on clouds the first forest is as sure of as of these.
        extra["branch_context"] = {"min_typical_confidence": min(typical), "typical_confidence": typical}
        say(f"out-of-fold branch calls on {len(tables)} trees")
    result: dict = {}
    names = model_feature_names(params)
    for role in ROLES:
        if not rows[role]:
            raise TreeskelError(f"no training rows for the {role} model (no tree had the classes it separates)")
        X = np.concatenate([r[0] for r in rows[role]])
        y = np.concatenate([r[1] for r in rows[role]])
        if len(np.unique(y)) < 2:
            raise TreeskelError(f"the {role} training rows hold only one class; add clouds that have both")
        t = time.perf_counter()
        model = _forest("branches" if role == "branch_context" else role, params, seed, n_jobs).fit(X, y)
        n_trees_role = len(tables) if role == "branch_context" else len(rows[role])
        kind = "synth" if sources[role] == "synthetic" else "user"
        version = f"{FORMAT_VERSION}.{features.FEATURES_VERSION}-{kind}{n_trees_role}-s{seed}"
        meta = {
            "features_version": features.FEATURES_VERSION,
            "training_version": TRAINING_VERSION,
            "training": {
                "source": sources[role],
                "trees": n_trees_role,
                "synthetic_seeds": seeds if sources[role] == "synthetic" else [],
                "rows": int(len(y)),
                "positive_share": float(y.mean()),
                "seed": seed,
                "forest": {k: v for k, v in model.get_params().items() if k in
                           ("n_estimators", "max_depth", "min_samples_split", "min_samples_leaf")},
                "fit_seconds": round(time.perf_counter() - t, 2),
            },
            **extra[role],
        }  # fmt: skip
        result[role] = save(model, out_dir, role, version, names[role], meta)
        say(f"{role}: {len(y)} rows, {time.perf_counter() - t:.1f} s")
    result["seconds"] = time.perf_counter() - t0
    return result
