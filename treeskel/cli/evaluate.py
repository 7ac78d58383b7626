"""``treeskel evaluate``: score a computed tree graph (and labels) against a reference, like the paper."""

from __future__ import annotations

import argparse
from pathlib import Path

from treeskel.errors import ReferenceFormatError

DESCRIPTION = """\
Score a computed tree graph against a reference graph with the method paper's metrics:

  node verification   share of reference forks with a computed fork within --tolerance
                      (default 50 mm) that has an equivalent connection
  edge verification   share of reference edges whose matched ends are joined directly in
                      the computed graph (plain and length-weighted)
  point assignment    with --labels and --truth-labels: overall, producer's and user's
                      accuracy of trunk / leading branches / rest, leading-branch ids
                      matched by overlap; also ground/tree, major/minor and noise scores
  skeleton geometry   with --skeleton-reference: precision/recall/F1 within 2 cm and the
                      trunk diameter error at 0.5 m above ground

Scores are printed per leading branch and overall, beside the paper's numbers. Both graphs
are graph.json files (TreeGraph) in the same coordinates as the cloud; see
docs/reference-graph.md for making a reference by hand. Exit status: 0 on success, 2 on bad
input (missing file, malformed graph or label file)."""

EPILOG = """\
examples:
  treeskel evaluate out/graph.json reference.json
  treeskel evaluate out/graph.json reference.json --labels out/labels.npy \\
      --truth-labels truth.npz --skeleton-reference skeleton.json --json scores.json"""


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "evaluate",
        help="score a tree graph (and labels) against a reference, like the method paper",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("graph", metavar="GRAPH.json", help="the computed graph (e.g. the pipeline's graph.json)")
    p.add_argument(
        "reference", metavar="REFERENCE.json",
        help="the reference fork graph in the same coordinates: a graph.json, or a CSV table of picked "
        "points with columns id,x,y,z,parent[,leading_branch]",
    )
    p.add_argument(
        "--labels", metavar="FILE",
        help="predicted per-point labels: .npy, .npz with a 'labels' array, or PLY/LAS with a 'label' field",
    )
    p.add_argument("--truth-labels", metavar="FILE", help="true per-point labels, same points and order, same formats")
    p.add_argument(
        "--skeleton-reference", metavar="SKELETON.json",
        help="full reference skeleton with radii: adds skeleton precision/recall/F1, and its trunk radii give the trunk diameter error",
    )
    p.add_argument("--json", metavar="OUT.json", help="also write the full report as JSON here")
    p.add_argument(
        "--tolerance", type=float, default=0.05, metavar="METRES",
        help="node matching distance in metres (default: 0.05, the paper's 50 mm)",
    )
    p.add_argument(
        "--spur-length", type=float, default=0.05, metavar="METRES",
        help="side spurs reaching less than this beyond their fork are pruned before forks are counted "
        "(default: 0.05; 0 keeps every fork, the paper's literal procedure)",
    )
    p.add_argument(
        "--population", choices=("union", "truth", "predicted", "both"), default="union",
        help="points scored for point assignment: major in truth or prediction (default), truth only, "
        "prediction only (the paper's case), or both",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from pydantic import ValidationError

    from treeskel.evaluate import EvalParams, evaluate, format_report, load_graph, load_labels

    if (args.labels is None) != (args.truth_labels is None):
        raise ReferenceFormatError("--labels and --truth-labels go together: give both or neither")
    try:
        params = EvalParams(node_tolerance=args.tolerance, spur_length=args.spur_length, point_population=args.population)
    except ValidationError as err:
        first = err.errors()[0]
        option = {"node_tolerance": "--tolerance", "spur_length": "--spur-length"}.get(str(first["loc"][0]), "option")
        raise ReferenceFormatError(f"{option}: {first['msg']}") from None
    computed = load_graph(args.graph, "graph")
    reference = load_graph(args.reference, "reference")
    skeleton = load_graph(args.skeleton_reference, "skeleton reference") if args.skeleton_reference else None
    labels = load_labels(args.labels, "labels") if args.labels else None
    truth = load_labels(args.truth_labels, "truth labels") if args.truth_labels else None
    report = evaluate(computed, reference, labels=labels, truth_labels=truth, skeleton_reference=skeleton, params=params)
    print(format_report(report))
    if args.json:
        out = Path(args.json)
        try:
            out.write_text(report.model_dump_json(indent=2) + "\n", encoding="utf-8")
        except OSError as err:
            raise ReferenceFormatError(f"cannot write {out}: {err.strerror}") from None
    return 0
