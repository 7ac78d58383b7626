"""Benchmark of the pre-processing (stages 1-6): classifier accuracy, forest-size trade-off, speed.

Three parts (``--part``):

- ``accuracy``: ``treeskel.preprocess.run`` with the trained models on held-out synthetic trees
  (seeds from 1000 on; training uses seeds below 1000), each coloured tree also with its colour
  removed, scored on every input point: ground/tree OA, major/minor OA (on points that are wood in
  both truth and result), noise recall/precision, and tree points lost as noise. Printed beside
  the paper's numbers.
- ``forest``: what a smaller major/minor forest costs. Rows are collected from the training trees
  and the held-out trees once; forests of several sizes are fitted on the same rows and scored on the
  held-out rows, with fit time and prediction time per million points (2 cores).
- ``speed``: per-stage seconds of ``preprocess.run`` at several point counts (median of ``--runs``).

Usage::

    .venv/bin/python bench/bench_classifiers.py [--models DIR] [--seeds 1000-1007] [--part accuracy,forest,speed]
        [--sizes 1000000,2000000] [--runs 1] [--train-trees 16]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from treeskel import labels as L  # noqa: E402
from treeskel import modelstore, preprocess  # noqa: E402
from treeskel.params import PipelineParams  # noqa: E402
from treeskel.train import synthetic_tree, training_rows  # noqa: E402

PAPER = {"ground/tree OA": 97.35, "major/minor OA": 97.28}
TARGET = {"ground/tree OA": 99.0, "major/minor OA": 97.5}
FOREST_SIZES = [(200, 30), (100, 30), (50, 30), (50, 20), (20, 20)]


def _seeds(text: str) -> list[int]:
    out: list[int] = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out.extend(range(int(lo), int(hi or lo) + 1))
    return out


def score(truth: np.ndarray, result: np.ndarray) -> dict[str, float]:
    """Scores on input points (``result`` mapped to every input point)."""
    wood = L.is_tree(truth) & L.is_tree(result)
    noise_t, noise_r = truth == L.NOISE, result == L.NOISE
    return {
        "ground/tree OA": 100 * np.mean((truth == L.GROUND) == (result == L.GROUND)),
        "major/minor OA": 100 * np.mean(L.is_major(truth[wood]) == L.is_major(result[wood])),
        "noise recall": 100 * (noise_t & noise_r).sum() / max(noise_t.sum(), 1),
        "noise precision": 100 * (noise_t & noise_r).sum() / max(noise_r.sum(), 1),
        "wood lost as noise": 100 * (L.is_tree(truth) & noise_r).sum() / max(L.is_tree(truth).sum(), 1),
    }


def part_accuracy(models, seeds: list[int], params: PipelineParams) -> None:
    from treeskel.cloud import Cloud

    rows: dict[str, list[dict[str, float]]] = {"as generated": [], "colour removed": []}
    for s in seeds:
        cloud, truth = synthetic_tree(s)
        variants = [("as generated", cloud)]
        if cloud.has_colour:
            variants.append(("colour removed", Cloud(cloud.xyz)))
        for variant, c in variants:
            pre = preprocess.run(c, params, models)
            sc = score(truth, pre.labels[pre.inverse])
            rows[variant].append(sc)
            extra = f"colour={c.has_colour!s:5} ground={'yes' if (truth == L.GROUND).any() else 'no ':3}"
            print(f"seed {s}: {len(c):>7} pts {extra} " + "  ".join(f"{k} {v:6.2f}" for k, v in sc.items()), flush=True)
    for variant, rs in rows.items():
        if not rs:
            continue
        print(f"\n{variant} ({len(rs)} trees)\n\n| score | this (mean, min over trees) | paper | target |\n|---|---|---|---|")
        for k in rs[0]:
            vals = [r[k] for r in rs]
            print(f"| {k} | {np.mean(vals):.2f} ({np.min(vals):.2f}) | {PAPER.get(k, '-')} | {TARGET.get(k, '-')} |")


def part_forest(seeds: list[int], train_trees: int, params: PipelineParams, rows_per_tree: int = 4000) -> None:
    from sklearn.ensemble import RandomForestClassifier

    def rows_of(tree_seeds):
        X, y = [], []
        for s in tree_seeds:
            cloud, truth = synthetic_tree(s)
            r = training_rows(cloud, truth, params, s, rows_per_tree).get("branches")
            if r is not None:
                X.append(r[0])
                y.append(r[1])
        return np.concatenate(X), np.concatenate(y)

    Xtr, ytr = rows_of(range(train_trees))
    rows_per_tree = 10**9  # every held-out row
    Xte, yte = rows_of(seeds)
    big = np.tile(Xte, (max(1, 1_000_000 // len(Xte)) + 1, 1))[:1_000_000]
    print(f"\nforest trade-off: {len(ytr)} training rows, {len(yte)} held-out rows")
    print("| trees | depth | held-out OA % | fit s | predict s / 1M points |\n|---|---|---|---|---|")
    for n, depth in FOREST_SIZES:
        f = RandomForestClassifier(n, max_depth=depth, min_samples_split=10, random_state=0, n_jobs=-1)
        t = time.perf_counter()
        f.fit(Xtr, ytr)
        fit = time.perf_counter() - t
        oa = 100 * np.mean(f.predict(Xte) == yte)
        t = time.perf_counter()
        f.predict(big)
        pred = time.perf_counter() - t
        print(f"| {n} | {depth} | {oa:.2f} | {fit:.1f} | {pred:.2f} |", flush=True)


def part_speed(models, sizes: list[int], runs: int, params: PipelineParams) -> None:
    print("\n| points | subsample points | " + " | ".join(preprocess._STAGE_SHARE) + " | total s |")
    print("|---" * (len(preprocess._STAGE_SHARE) + 3) + "|")
    for n in sizes:
        cloud, _ = synthetic_tree(1000, points=(n, n))
        per: dict[str, list[float]] = {}
        totals = []
        for _ in range(runs):
            t = time.perf_counter()
            pre = preprocess.run(cloud, params, models)
            totals.append(time.perf_counter() - t)
            for stage, sec in pre.timings:
                per.setdefault(stage, []).append(sec)
        cells = " | ".join(f"{statistics.median(per[s]):.2f}" for s in preprocess._STAGE_SHARE)
        print(f"| {len(cloud):,} | {len(pre.sample_index):,} | {cells} | {statistics.median(totals):.2f} |", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--models", type=Path, default=None, help="model directory (default: the default one)")
    ap.add_argument("--seeds", default="1000-1007", help="held-out synthetic seeds (>= 1000)")
    ap.add_argument("--part", default="accuracy,speed")
    ap.add_argument("--sizes", default="1000000,2000000")
    ap.add_argument("--runs", type=int, default=1)
    ap.add_argument("--train-trees", type=int, default=16, help="training trees for the forest part")
    args = ap.parse_args()
    params = PipelineParams()
    seeds = _seeds(args.seeds)
    if min(seeds) < 1000:
        sys.exit("held-out seeds must be >= 1000 (seeds below are training trees)")
    parts = args.part.split(",")
    models = None
    if "accuracy" in parts or "speed" in parts:
        models = modelstore.load(args.models) if args.models else modelstore.load_default()
    if "accuracy" in parts:
        part_accuracy(models, seeds, params)
    if "forest" in parts:
        part_forest(seeds, args.train_trees, params)
    if "speed" in parts:
        part_speed(models, [int(x) for x in args.sizes.split(",")], args.runs, params)


if __name__ == "__main__":
    main()
