"""``treeskel train``: train the ground, colour-noise, branch and branch-context classifiers (the default models)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from treeskel import modelstore
from treeskel.train import DEFAULT_TREES, FIRST_EVALUATION_SEED, TRAINING_VERSION, train

DESCRIPTION = f"""\
Train the four random forests the pipeline needs (ground/tree, colour noise, major/minor branches,
and the context forest that reads the branch forest's calls around every voxel) and save them with
their version, sha256 and training metadata.

By default they are trained on {DEFAULT_TREES} synthetic trees (seeds seed*trees .. seed*trees+trees-1,
all below {FIRST_EVALUATION_SEED}: synthetic seeds from {FIRST_EVALUATION_SEED} on are kept for evaluation), with
varied tilt, holes, colour and ground. The same arguments give the same models. With --from-clouds
they are trained on your own clouds: PLY or LAS/LAZ with a per-point 'label' field holding the codes
of treeskel.labels (0 ground, 1 noise, 2 trunk, 3 minor branch, 10+k leading branch k); a model the
clouds cannot teach (no ground, no colour) is trained on synthetic trees.

Models go to --out, else $TREESKEL_MODEL_DIR, else ~/.local/share/treeskel/models; the pipeline and the
workers load them from there without any network."""

EPILOG = """\
examples:
  treeskel train                              # default models (a few minutes on 2 cores)
  treeskel train --if-missing                 # only when there are none yet (used by `make models`)
  treeskel train --out models/mine --from-clouds labelled1.ply labelled2.laz"""


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "train",
        help="train the default classifiers (or your own from labelled clouds)",
        description=DESCRIPTION,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--out", type=Path, help="model directory (default: $TREESKEL_MODEL_DIR or ~/.local/share/treeskel/models)")
    p.add_argument(
        "--if-missing", action="store_true",
        help="do nothing when the directory already holds four usable models (retrain damaged or outdated ones)",
    )
    p.add_argument("--trees", type=int, default=DEFAULT_TREES, help=f"synthetic training trees (default: {DEFAULT_TREES})")
    p.add_argument("--seed", type=int, default=0, help="seed of the forests and the training trees (default: 0)")
    p.add_argument("--from-clouds", nargs="+", type=Path, metavar="CLOUD", help="labelled PLY/LAS/LAZ clouds to train on")
    p.add_argument(
        "--context-radii", type=_radii, default=None, metavar="R1,R2,...",
        help="radii (m) of the context forest's neighbourhoods, or 'none' (default: 0.03,0.06,0.12); "
        "jobs must then use the same branches.context_radii",
    )
    p.add_argument(
        "--circle-radii", type=_radii, default=None, metavar="R1,R2,...",
        help="radii (m) of the branch forests' cross-section columns, or 'none' for Table 1 alone, the paper's "
        "(default: 0.03,0.045); jobs must then use the same branches.circle_radii",
    )
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.set_defaults(func=run)


def _radii(text: str) -> tuple[float, ...]:
    if text.strip().lower() == "none":
        return ()
    try:
        return tuple(float(r) for r in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated radii in metres or 'none', got {text!r}") from None


def _params(args: argparse.Namespace):
    from treeskel.errors import ParameterError
    from treeskel.params import PipelineParams

    branches = {}
    for option in ("context_radii", "circle_radii"):
        if getattr(args, option, None) is not None:
            branches[option] = getattr(args, option)
    try:
        return PipelineParams.model_validate({"branches": branches})
    except ValueError as err:
        option = "--" + str(err.errors()[0]["loc"][-1]).replace("_", "-")
        raise ParameterError(f"{option}: {err.errors()[0]['msg']}") from None


def _unusable(directory: Path, params=None) -> str | None:
    """Why the models in ``directory`` cannot serve this treeskel, or None when they can."""
    from treeskel.errors import ModelError
    from treeskel.params import PipelineParams
    from treeskel.preprocess import model_feature_names, stale_features_version
    from treeskel.stages import features

    try:
        ms = modelstore.load(directory)
    except ModelError as err:
        return str(err)
    expected = model_feature_names(params or PipelineParams())
    for role in modelstore.ROLES:
        model = getattr(ms, role)
        if tuple(model.feature_names) != tuple(expected[role]):
            return f"the {role} model was trained on other features"
        version = stale_features_version(model)
        if version is not None:
            return f"the {role} model was trained on features of version {version}, not {features.FEATURES_VERSION}"
        synthetic = model.metadata.get("training", {}).get("source") == "synthetic"
        recipe = model.metadata.get("training_version", 1)
        if synthetic and recipe < TRAINING_VERSION:
            return f"the {role} model was trained by an older training recipe (version {recipe})"
    return None


def run(args: argparse.Namespace) -> int:
    from treeskel.errors import ParameterError

    out = args.out or modelstore.default_dir()
    if args.trees < 1:
        raise ParameterError(f"--trees must be at least 1, got {args.trees}")
    if args.seed < 0:
        raise ParameterError(f"--seed must be >= 0, got {args.seed}")
    params = _params(args)
    if args.if_missing and modelstore.exists(out):
        problem = _unusable(out, params)
        if problem is None:
            if not args.quiet:
                print(f"models already present in {out}")
            return 0
        print(f"retraining: the models in {out} cannot be used ({problem})", file=sys.stderr)
    for path in args.from_clouds or ():
        if not path.is_file():
            raise ParameterError(f"{path}: no such file")

    def say(msg: str) -> None:
        if not args.quiet:
            print(msg, file=sys.stderr, flush=True)

    result = train(out, n_trees=args.trees, seed=args.seed, from_clouds=args.from_clouds, params=params, progress=say)
    if not args.quiet:
        for role in modelstore.ROLES:
            print(f"{role}: version {result[role].version}, sha256 {result[role].sha256[:12]}")
        print(f"saved in {out} ({result['seconds']:.0f} s)")
    return 0
