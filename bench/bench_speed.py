"""Speed and peak memory of the pipeline, per stage and end to end, at 100k, 1M, 2M and 10M points.

Each size runs in a fresh process (so peak RSS is that run's own), on a synthetic tree written to a
cache file first by another process (the generator's memory is not counted; the cloud's is). Mode
``full`` is ``treeskel.pipeline.run`` with the trained models; ``oracle`` runs stages 7-10 alone on
perfect preprocessing. Targets (issue): 2M points <= 20 s and <= 3 GB, 10M <= 100 s and <= 8 GB,
cost growing about linearly.

Usage::

    .venv/bin/python bench/bench_speed.py [--sizes 100000,1000000,2000000,10000000] [--mode full|oracle]
        [--runs 1] [--models DIR] [--cache /tmp/treeskel-bench]
"""

from __future__ import annotations

import argparse
import json
import resource
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
TARGETS = {2_000_000: (20.0, 3.0), 10_000_000: (100.0, 8.0)}


def _cache_path(cache: Path, n: int) -> Path:
    return cache / f"tree-{n}.npz"


def generate(n: int, cache: Path) -> None:
    from treeskel.oracle import oracle_preprocess
    from treeskel.synth import SynthParams, make_tree

    tree = make_tree(SynthParams(seed=1100, n_points=n, hole_rate=0.2, tilt_deg=4.0))
    pre = oracle_preprocess(tree)
    cache.mkdir(parents=True, exist_ok=True)
    np.savez(
        _cache_path(cache, n), xyz=tree.cloud.xyz, rgb=tree.cloud.rgb, transform=pre.transform,
        sample_index=pre.sample_index, inverse=pre.inverse, sub_xyz=pre.xyz, labels=pre.labels,
        cyl_point=pre.cylinder.point, cyl_axis=pre.cylinder.axis, cyl_radius=pre.cylinder.radius,
    )


def child(n: int, mode: str, cache: Path, models_dir: str | None) -> dict:
    from treeskel import modelstore
    from treeskel.cloud import Cloud
    from treeskel.oracle import OraclePreprocessed
    from treeskel.pipeline import run, skeletonise
    from treeskel.stages.trunk import Cylinder

    data = np.load(_cache_path(cache, n))
    cloud = Cloud(data["xyz"], rgb=data["rgb"])
    t = time.perf_counter()
    if mode == "full":
        models = modelstore.load(models_dir) if models_dir else modelstore.load_default()
        result = run(cloud, models=models)
    else:
        pre = OraclePreprocessed(
            transform=data["transform"], sample_index=data["sample_index"], inverse=data["inverse"],
            xyz=data["sub_xyz"], labels=data["labels"],
            cylinder=Cylinder(data["cyl_point"], data["cyl_axis"], float(data["cyl_radius"])),
        )
        result = skeletonise(cloud, pre)
    total = time.perf_counter() - t
    return {
        "points": n, "total": total, "peak_rss_gb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2,
        "stages": {s.stage: s.seconds for s in result.report.timings},
        "subsample": result.report.counts.get("n_subsample"), "nodes": result.report.counts.get("n_nodes"),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", default="100000,1000000,2000000,10000000")
    ap.add_argument("--mode", choices=("full", "oracle"), default="full")
    ap.add_argument("--runs", type=int, default=1, help="runs per size (the median is printed)")
    ap.add_argument("--models")
    ap.add_argument("--cache", default="/tmp/treeskel-bench")
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--generate", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    cache = Path(args.cache)
    if args.generate:
        generate(args.generate, cache)
        return 0
    if args.child:
        print(json.dumps(child(args.child, args.mode, cache, args.models)))
        return 0

    me = [sys.executable, str(Path(__file__).resolve())]
    rows = []
    for n in (int(s) for s in args.sizes.split(",")):
        if not _cache_path(cache, n).exists():
            subprocess.run(me + ["--generate", str(n), "--cache", str(cache)], check=True)
        runs = []
        for _ in range(args.runs):
            cmd = me + ["--child", str(n), "--mode", args.mode, "--cache", str(cache)]
            if args.models:
                cmd += ["--models", args.models]
            out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
            runs.append(json.loads(out.strip().splitlines()[-1]))
        med = sorted(runs, key=lambda r: r["total"])[len(runs) // 2]
        med["total"] = statistics.median(r["total"] for r in runs)
        rows.append(med)
        print(f"{n:>9d} points: {med['total']:7.1f} s, peak {med['peak_rss_gb']:.2f} GB, "
              f"subsample {med['subsample']}, nodes {med['nodes']}", flush=True)

    stages = list(dict.fromkeys(s for r in rows for s in r["stages"]))
    print(f"\nSeconds per stage ({args.mode}, median of {args.runs} run(s), 2 cores)\n")
    head = f"| {'stage':18s} | " + " | ".join(f"{r['points']:>10,d}" for r in rows) + " |"
    print(head)
    print("|" + "|".join("-" * len(c) for c in head.split("|")[1:-1]) + "|")
    for s in stages:
        print(f"| {s:18s} | " + " | ".join(f"{r['stages'].get(s, 0.0):10.2f}" for r in rows) + " |")
    print(f"| {'total':18s} | " + " | ".join(f"{r['total']:10.2f}" for r in rows) + " |")
    print(f"| {'peak RSS (GB)':18s} | " + " | ".join(f"{r['peak_rss_gb']:10.2f}" for r in rows) + " |")
    print(f"| {'s per 1M points':18s} | " + " | ".join(f"{r['total'] / r['points'] * 1e6:10.2f}" for r in rows) + " |")
    for n, (t_max, gb_max) in TARGETS.items():
        for r in rows:
            if r["points"] == n:
                ok = r["total"] <= t_max and r["peak_rss_gb"] <= gb_max
                print(f"target {n:,d} points: <= {t_max:.0f} s and <= {gb_max:.0f} GB -> "
                      f"{r['total']:.1f} s, {r['peak_rss_gb']:.2f} GB: {'met' if ok else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
