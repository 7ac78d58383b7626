"""``treeskel synth``: make a synthetic orchard tree cloud and its ground truth."""

from __future__ import annotations

import argparse
import sys

from pydantic import ValidationError

from treeskel.errors import ParameterError

DESCRIPTION = """\
Make a synthetic high-stem orchard tree (trunk with a clear stem, 3-6 leading branches, sub-branches,
thin shoots and water sprouts) sampled like a 5 mm-subsampled photogrammetric cloud, with a meadow,
occlusion holes, sky-coloured fringe and outliers, tilted, rotated and offset. The same seed gives the
same tree.

With --truth-dir the truth is written beside it: labels.npy (one label per point, in the cloud's
order: 0 ground, 1 noise, 2 trunk, 3 minor branch, 10+k leading branch k), point_node.npy,
point_kind.npy, skeleton.json, reference_graph.json (the fork-only graph that `treeskel evaluate`
scores against) and truth.json (parameters, levelling transform, trunk diameters, pruning targets)."""

EPILOG = """\
examples:
  treeskel synth --seed 7 --points 200000 -o tree.ply --truth-dir truth/
  treeskel synth --seed 3 --points 1000000 --tilt 8 --holes 0.4 --no-colour -o tree.laz
  treeskel synth --seed 5 --points 50000 --offset utm -o utm-tree.las    # UTM-sized coordinates"""


def _offset(text: str) -> tuple[float, float, float]:
    from treeskel.synth import UTM_OFFSET

    if text.lower() == "utm":
        return UTM_OFFSET
    try:
        parts = tuple(float(v) for v in text.split(","))
    except ValueError:
        parts = ()
    if len(parts) != 3:
        raise ParameterError(f"--offset: expected 'utm' or three numbers X,Y,Z, got {text!r}")
    return parts  # type: ignore[return-value]


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "synth",
        help="make a synthetic tree cloud with ground truth (labels, skeleton, reference graph)",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("-o", "--output", required=True, help="cloud file to write: .ply, .las or .laz")
    p.add_argument("--seed", type=int, default=0, help="random seed (default: 0)")
    p.add_argument("--points", type=int, default=200_000, help="total points, 10,000-10,000,000 (default: 200,000)")
    p.add_argument("--truth-dir", help="also write the ground truth into this directory")
    p.add_argument("--tilt", type=float, help="scene tilt in degrees, 0-10 (default: drawn from 1-6)")
    p.add_argument("--rotation", type=float, help="rotation about z in degrees (default: drawn)")
    p.add_argument(
        "--offset",
        default="0,0,0",
        help="add X,Y,Z to all coordinates, or 'utm' for a UTM-like offset (default: 0,0,0)",
    )
    p.add_argument(
        "--holes", type=float, help="share of the tree surface lost in occlusion holes, 0-0.5 (default: 0.15)"
    )
    p.add_argument("--leading", type=int, help="number of leading branches, 3-6 (default: drawn)")
    p.add_argument("--clear-stem", type=float, help="clear stem height in m, 1.4-2.0 (default: drawn)")
    p.add_argument("--fringe", type=float, help="share of sky-fringe points, 0-0.2 (default: 0.03)")
    p.add_argument("--outliers", type=float, help="share of far outliers, 0-0.05 (default: 0.002)")
    p.add_argument(
        "--crown",
        choices=["drawn", "open-centre", "central-leader"],
        default="drawn",
        help="crown form: scaffolds only, or scaffolds around a near-vertical leader (default: drawn, a third leaders)",
    )
    p.add_argument("--no-colour", action="store_true", help="write no RGB")
    p.add_argument("--no-ground", action="store_true", help="no meadow ground")
    p.add_argument("--no-defects", action="store_true", help="plant no pruning defects")
    p.add_argument(
        "--with-labels", action="store_true", help="also store the truth labels as a 'label' field in the cloud"
    )
    p.add_argument("--compress-truth", action="store_true", help="write labels.npz (compressed) instead of .npy files")
    p.set_defaults(func=run)


def params_from_args(args: argparse.Namespace):
    from treeskel.synth import SynthParams

    values = {
        "seed": args.seed,
        "n_points": args.points,
        "tilt_deg": args.tilt,
        "rotation_deg": args.rotation,
        "offset": _offset(args.offset),
        "hole_rate": args.holes,
        "n_leading": args.leading,
        "clear_stem": args.clear_stem,
        "fringe_rate": args.fringe,
        "outlier_rate": args.outliers,
        "central_leader": {"drawn": None, "open-centre": False, "central-leader": True}[args.crown],
        "colour": not args.no_colour,
        "ground": not args.no_ground,
        "defects": not args.no_defects,
    }
    values = {k: v for k, v in values.items() if v is not None}
    if values.get("rotation_deg") is not None:
        values["rotation_deg"] = values["rotation_deg"] % 360.0
    try:
        return SynthParams(**values)
    except ValidationError as err:
        e = err.errors()[0]
        where = ".".join(map(str, e["loc"]))
        raise ParameterError(f"{where}: {e['msg']}" if where else e["msg"]) from None


def run(args: argparse.Namespace) -> int:
    from treeskel.io import write
    from treeskel.synth import make_tree, save_truth

    if not args.output.lower().endswith((".ply", ".las", ".laz")):
        raise ParameterError(f"-o {args.output}: the cloud is written as .ply, .las or .laz")
    params = params_from_args(args)
    tree = make_tree(params)
    fields = {"label": tree.labels} if args.with_labels else None
    write(tree.cloud, args.output, fields=fields)
    msg = f"wrote {len(tree.cloud):,} points to {args.output}"
    if args.truth_dir:
        save_truth(tree, args.truth_dir, compress=args.compress_truth)
        msg += f"; truth in {args.truth_dir}"
    print(msg, file=sys.stderr)
    return 0
