"""Accuracy of the whole method on held-out synthetic trees, beside the paper and the issue's floors.

Trees: seeds from 1000 on (training uses seeds below 1000), 100k-1M points, tilt 0-10 deg, hole rates
0.1-0.5, with and without colour. Every tree is scored by :func:`treeskel.evaluate.evaluate` against its
fork-only reference graph and its true labels, in these settings:

- ``oracle``: stages 1-6 replaced by the truth (:mod:`treeskel.oracle`), default stages 7-10.
- ``oracle-kmeans``: the same with the k-means branch nodes instead of the geodesic level sets (with
  the improvements that go with k-means: contraction, cluster splitting, 15 cm spur folding).
- ``oracle-paper``: the paper's behaviour of stages 7-10 (:meth:`PipelineParams.paper`: k-means, no
  crown-base detection, no contraction or cluster splitting, min-distance Dijkstra weights, no hole
  bridging, no node refinement).
- ``oracle-nobridge``: default stages 7-10 without hole bridging (the gain of bridging alone).
- ``full``: ``treeskel.pipeline.run`` with the trained models (skipped without models).
- ``full-kmeans``: the same with k-means branch nodes (not run unless asked for).
- ``full-notips``: the full pipeline without cutting back branch ends that run on into shoots
  (``graph.min_tip_share = 0``; not run unless asked for): the gain of :mod:`treeskel.stages.thin_tips`.
- ``full-nocontext``: the full pipeline with the first branch forest's call standing (no context
  forest, ``branches.context_radii = ()``; not run unless asked for): the gain of
  :mod:`treeskel.stages.branch_context`.
- ``oracle-norecentre``, ``full-norecentre``: branch nodes left at their slice's mean instead of moved onto
  the axis by a circle fit (``nodes.recentre = False``; not run unless asked for): the gain of
  :mod:`treeskel.stages.recentre`.
- ``oracle-nocontacts``, ``full-nocontacts``: without hanging branches split at a contact back from
  their base (``graph.contact_tip_gap = 0``; not run unless asked for): the gain of
  :mod:`treeskel.stages.contacts`.
- ``oracle-nowinding``, ``full-nowinding``: side spurs that wind back to their fork kept
  (``graph.min_spur_straightness = 0``; not run unless asked for): the gain of folding them.
- ``oracle-norefold``, ``full-norefold``: side spurs measured against ``graph.min_spur_length`` only
  where the slices put their fork, not again once the forks are moved to where their arms meet
  (``graph.refold_spurs = False``; not run unless asked for): the gain of the second measure.
- ``oracle-nojunctionfit``, ``full-nojunctionfit``: leading-branch junctions placed from the line through
  the branch's node centres, not from a cylinder fitted to its first 25 cm of bark
  (``trunk.junction_fit = False``; not run unless asked for): the gain of the fit.
- ``oracle-noforkfit``, ``full-noforkfit``: fork arms' axes from the principal line of their node centres,
  not from cylinders fitted to their points (``graph.fork_fit = False``; not run unless asked for): the gain
  of the fit.
- ``oracle-notipgaps``, ``full-notipgaps``: branch ends left at the last major point where a hole in
  the scan comes before the thin wood they taper into (``graph.tip_gap_reach = 0``; not run unless
  asked for): the gain of :mod:`treeskel.stages.tip_gaps`.
- ``oracle-notangent``, ``full-notangent``: leading branches followed back to the trunk along the
  fitted axis of their first 25 cm, not along their direction at the base extrapolated from it and
  the first 12.5 cm (``trunk.junction_tangent = False``; not run unless asked for).
- ``oracle-noholelinks``, ``full-noholelinks``: branch ends reached the long way round through a
  touch left there, not linked across the short hole beside them (``graph.hole_reach = 0``; not run
  unless asked for): the gain of :mod:`treeskel.stages.hole_links`.
- ``full-nobark``: leading-branch points standing off the bark of their node kept on clouds without
  colour (``graph.bark_tolerance = 0``; not run unless asked for): the gain of
  :mod:`treeskel.stages.bark_shell` (with perfect pre-processing it does not run: the truth has no fringe).
- ``oracle-nobarkspurs``, ``full-nobarkspurs``: side spurs that never leave another branch's bark kept
  (``graph.min_spur_clearance = 0``; not run unless asked for): the gain of
  :func:`treeskel.stages.spurs.fold_bark_spurs`.
- ``full-nominorhalo``: the fringe off twigs left minor wood on clouds without colour
  (``nodes.minor_halo_ratio = 0``; not run unless asked for): the gain of that test, seen in the
  ``noise_filter`` row (the noise filter's OA over the points that are not truly ground; the graph
  and the point assignment do not change).
- ``full-noslack``: the context forest gated strictly, only on clouds the first forest is as sure of as
  of its least sure training tree (``branches.context_gate_slack = 1``; not run unless asked for): the
  gain of the gate's slack.

Usage::

    .venv/bin/python bench/bench_accuracy.py [--trees 8] [--settings oracle,oracle-kmeans,oracle-paper,oracle-nobridge,full,full-kmeans,full-notips,
        full-nocontext,oracle-nocontacts,full-nocontacts,oracle-norecentre,full-norecentre,oracle-nowinding,full-nowinding,full-noslack,
        oracle-norefold,full-norefold,oracle-nojunctionfit,full-nojunctionfit,oracle-noforkfit,full-noforkfit,
        oracle-notipgaps,full-notipgaps,oracle-notangent,full-notangent,oracle-noholelinks,full-noholelinks,full-nobark,
        oracle-nobarkspurs,full-nobarkspurs,full-nominorhalo]
        [--models DIR] [--scale 1.0] [--json out.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from treeskel import modelstore  # noqa: E402
from treeskel.evaluate import evaluate  # noqa: E402
from treeskel.evaluate.graphs import fork_graph  # noqa: E402
from treeskel.evaluate.params import EvalParams  # noqa: E402
from treeskel.oracle import oracle_preprocess  # noqa: E402
from treeskel.params import PipelineParams  # noqa: E402
from treeskel.pipeline import run, skeletonise  # noqa: E402
from treeskel.synth import SynthParams, make_tree  # noqa: E402

KMEANS = {"nodes": {"method": "kmeans"}, "graph": {"min_spur_length": 0.15}}
METRICS = ("nodes", "edges", "length_weighted", "point_OA", "rest", "ground_tree", "major_minor", "noise_filter")
#: Counts summed over trees: reference nodes and edges, and where the graph loses them.
LOSSES = ("ref_nodes", "lost_forks", "lost_tips", "ref_edges", "edges_unmatched_end", "edges_not_joined")
PAPER = {"nodes": 81.03, "edges": 70.59, "length_weighted": 74.48, "point_OA": 95.19, "ground_tree": 97.35,
         "major_minor": 97.28}
FLOORS = {"nodes": ">= 90", "edges": ">= 85", "length_weighted": ">= 88", "point_OA": ">= 97", "rest": "<= 2",
          "ground_tree": ">= 99", "major_minor": ">= 97.5", "noise_filter": "-"}

# (seed, points, tilt deg, hole rate, colour): spread over the ranges.
TREES = [
    (1000, 100_000, 0.0, 0.1, True),
    (1001, 150_000, 2.0, 0.3, False),
    (1002, 200_000, 4.0, 0.5, True),
    (1003, 300_000, 6.0, 0.2, False),
    (1004, 400_000, 8.0, 0.4, True),
    (1005, 500_000, 10.0, 0.1, False),
    (1006, 700_000, 3.0, 0.3, True),
    (1007, 1_000_000, 7.0, 0.5, False),
    (1008, 250_000, 5.0, 0.25, True),
    (1009, 600_000, 9.0, 0.45, False),
]


def scores(result, tree) -> dict[str, float]:
    ev = evaluate(result.graph, tree.reference, labels=result.labels, truth_labels=tree.labels)
    g = ev.graph.overall
    stage = {s.name: s.overall_accuracy for s in ev.stages}
    return losses(ev.graph, tree.reference) | {
        "nodes": g.nodes_true_pct, "edges": g.edges_true_pct, "length_weighted": g.edges_length_weighted_pct,
        "point_OA": ev.points.overall_accuracy, "rest": ev.points.rest_pct,
        "ground_tree": stage.get("ground_tree"), "major_minor": stage.get("major_minor"),
        "noise_filter": stage.get("noise_filter"),
    }


def losses(graph_scores, reference) -> dict[str, int]:
    """Lost reference forks and tips, and failed reference edges by reason (see :mod:`treeskel.evaluate.graphs`).

    A lost fork takes its edges with it; an edge whose two ends are matched but not joined directly
    has an extra fork between them (a branch hung from the wrong place) or a missing link.
    """
    p = EvalParams()
    ref = fork_graph(reference, contract=p.contract_reference, spur_length=p.spur_length)
    degree = {n.id: len(ref.incident[i]) for i, n in enumerate(ref.nodes)}
    lost = [degree[r] for r in graph_scores.unmatched_reference]
    reasons = [f.reason for f in graph_scores.failed_edges]
    return {
        "ref_nodes": graph_scores.n_reference_nodes, "lost_forks": sum(d >= 3 for d in lost),
        "lost_tips": sum(d == 1 for d in lost), "ref_edges": graph_scores.overall.n_edges,
        "edges_unmatched_end": reasons.count("unmatched end"), "edges_not_joined": reasons.count("not joined directly"),
    }


def fmt(v) -> str:
    return "   -  " if v is None else f"{v:6.2f}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trees", type=int, default=8, help="number of trees (8-10)")
    ap.add_argument("--settings", default="oracle,oracle-kmeans,oracle-paper,oracle-nobridge,full")
    ap.add_argument("--models", help="model directory (default: the installed default models)")
    ap.add_argument("--scale", type=float, default=1.0, help="multiply every tree's point count (quick runs)")
    ap.add_argument("--json", help="write all scores here")
    args = ap.parse_args(argv)
    settings = args.settings.split(",")
    models = None
    if any(s.startswith("full") for s in settings):
        if args.models:
            models = modelstore.load(args.models)
        elif modelstore.exists():
            models = modelstore.load_default()
        else:
            print("no models: skipping the full pipeline (run `treeskel train`)", file=sys.stderr)
            settings = [s for s in settings if not s.startswith("full")]
    params = {"oracle": PipelineParams(), "oracle-paper": PipelineParams.paper(),
              "oracle-kmeans": PipelineParams.model_validate(KMEANS), "full-kmeans": PipelineParams.model_validate(KMEANS),
              "oracle-nobridge": PipelineParams.model_validate({"graph": {"bridge_holes": False}}),
              "full-notips": PipelineParams.model_validate({"graph": {"min_tip_share": 0}}),
              "full-nocontext": PipelineParams.model_validate({"branches": {"context_radii": []}}),
              "oracle-nocontacts": PipelineParams.model_validate({"graph": {"contact_tip_gap": 0}}),
              "full-nocontacts": PipelineParams.model_validate({"graph": {"contact_tip_gap": 0}}),
              "oracle-norecentre": PipelineParams.model_validate({"nodes": {"recentre": False}}),
              "full-norecentre": PipelineParams.model_validate({"nodes": {"recentre": False}}),
              "oracle-nowinding": PipelineParams.model_validate({"graph": {"min_spur_straightness": 0}}),
              "full-nowinding": PipelineParams.model_validate({"graph": {"min_spur_straightness": 0}}),
              "full-noslack": PipelineParams.model_validate({"branches": {"context_gate_slack": 1}}),
              "oracle-norefold": PipelineParams.model_validate({"graph": {"refold_spurs": False}}),
              "full-norefold": PipelineParams.model_validate({"graph": {"refold_spurs": False}}),
              "oracle-nojunctionfit": PipelineParams.model_validate({"trunk": {"junction_fit": False}}),
              "full-nojunctionfit": PipelineParams.model_validate({"trunk": {"junction_fit": False}}),
              "oracle-noforkfit": PipelineParams.model_validate({"graph": {"fork_fit": False}}),
              "full-noforkfit": PipelineParams.model_validate({"graph": {"fork_fit": False}}),
              "oracle-notipgaps": PipelineParams.model_validate({"graph": {"tip_gap_reach": 0}}),
              "full-notipgaps": PipelineParams.model_validate({"graph": {"tip_gap_reach": 0}}),
              "oracle-notangent": PipelineParams.model_validate({"trunk": {"junction_tangent": False}}),
              "full-notangent": PipelineParams.model_validate({"trunk": {"junction_tangent": False}}),
              "oracle-noholelinks": PipelineParams.model_validate({"graph": {"hole_reach": 0}}),
              "full-noholelinks": PipelineParams.model_validate({"graph": {"hole_reach": 0}}),
              "full-nobark": PipelineParams.model_validate({"graph": {"bark_tolerance": 0}}),
              "oracle-nobarkspurs": PipelineParams.model_validate({"graph": {"min_spur_clearance": 0}}),
              "full-nobarkspurs": PipelineParams.model_validate({"graph": {"min_spur_clearance": 0}}),
              "full-nominorhalo": PipelineParams.model_validate({"nodes": {"minor_halo_ratio": 0}}),
              "full": PipelineParams()}
    table: dict[str, list[dict]] = {s: [] for s in settings}
    for seed, n, tilt, hole, colour in TREES[: args.trees]:
        n = max(int(n * args.scale), 20_000)
        tree = make_tree(SynthParams(seed=seed, n_points=n, tilt_deg=tilt, hole_rate=hole, colour=colour))
        pre = oracle_preprocess(tree) if any(s.startswith("oracle") for s in settings) else None
        for s in settings:
            t = time.perf_counter()
            if s.startswith("full"):
                result = run(tree.cloud, params[s], models=models)
            else:
                result = skeletonise(tree.cloud, pre, params[s])
            row = scores(result, tree) | {"seed": seed, "points": n, "tilt": tilt, "hole": hole, "colour": colour,
                                          "seconds": time.perf_counter() - t}
            table[s].append(row)
            print(f"{s:20s} seed {seed} {n:>8d} pts tilt {tilt:4.1f} holes {hole:.2f} colour {colour!s:5s} | "
                  + " ".join(f"{m} {fmt(row[m])}" for m in METRICS) + f" | {row['seconds']:.1f} s", flush=True)

    print("\nMean over trees (percent)\n")
    width = {s: max(15, len(s)) for s in settings}  # a column as wide as its setting's name
    header = f"| {'metric':16s} | {'paper':>6s} | {'floor':>7s} | " + " | ".join(f"{s:>{width[s]}s}" for s in settings) + " |"
    print(header)
    print("|" + "|".join("-" * len(c) for c in header.split("|")[1:-1]) + "|")
    for m in METRICS:
        cells = []
        for s in settings:
            vals = [r[m] for r in table[s] if r[m] is not None]
            cells.append(f"{np.mean(vals):{width[s]}.2f}" if vals else f"{'-':>{width[s]}s}")
        paper = f"{PAPER[m]:6.2f}" if m in PAPER else f"{'-':>6s}"
        print(f"| {m:16s} | {paper} | {FLOORS[m]:>7s} | " + " | ".join(cells) + " |")
    print("\nWhere the graphs lose (sums over trees)\n")
    header = f"| {'count':20s} | " + " | ".join(f"{s:>{width[s]}s}" for s in settings) + " |"
    print(header)
    print("|" + "|".join("-" * len(c) for c in header.split("|")[1:-1]) + "|")
    for m in LOSSES:
        print(f"| {m:20s} | " + " | ".join(f"{sum(r[m] for r in table[s]):{width[s]}d}" for s in settings) + " |")
    print("\n(ground_tree, major_minor and noise_filter score the classifiers: with oracle preprocessing they are ~100 by construction,"
          " short of 100 only where the 5 mm subsample merges points of two classes.)")
    if args.json:
        Path(args.json).write_text(json.dumps(table, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
