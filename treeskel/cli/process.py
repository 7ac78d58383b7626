"""``treeskel process CLOUD -o OUTDIR``: run the whole pipeline on one tree cloud.

Writes ``graph.json`` (skeleton with branch geometry), ``labels.npy``, ``result.json``,
``pruning.json`` (pruning candidates), ``labels.ply``, ``labels.laz``, ``preview.png`` and
``scene.glb`` into OUTDIR (``--no-pictures`` skips the last two) and prints one progress line per
stage on stderr (``--quiet`` turns them off).

Parameters come from the defaults (the paper's values), then ``--params FILE`` (JSON, same shape as
``result.json``'s ``parameters``), then each ``--set section.field=value`` (value parsed as JSON
when it is JSON, else taken as a string), e.g. ``--set graph.max_gap=0.04 --set seed=3``.

Examples
--------
::

    treeskel process tree.laz -o out/tree --set graph.bridge_holes=false
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from pydantic import ValidationError

from treeskel.errors import ParameterError, TreeskelError


def parse_set(items: list[str], base: dict[str, Any] | None = None) -> dict[str, Any]:
    """Apply ``key.sub=value`` overrides to a nested parameter dict.

    Examples
    --------
    >>> parse_set(["graph.max_gap=0.04", "seed=3", "nodes.algorithm=lloyd"])
    {'graph': {'max_gap': 0.04}, 'seed': 3, 'nodes': {'algorithm': 'lloyd'}}
    """
    out: dict[str, Any] = json.loads(json.dumps(base or {}))
    for item in items:
        key, sep, raw = item.partition("=")
        if not sep or not key.strip():
            raise ParameterError(f"--set expects section.field=value, got {item!r}")
        try:
            value = json.loads(raw)
        except json.JSONDecodeError:
            value = raw
        parts = key.strip().split(".")
        node = out
        for part in parts[:-1]:
            nxt = node.setdefault(part, {})
            if not isinstance(nxt, dict):
                raise ParameterError(f"--set {key}: {part!r} is a value, not a section")
            node = nxt
        node[parts[-1]] = value
    return out


def load_params(params_file: str | None, overrides: list[str]):
    """The validated :class:`~treeskel.params.PipelineParams` from a JSON file and ``--set`` overrides."""
    from treeskel.params import PipelineParams

    base: dict[str, Any] = {}
    if params_file:
        try:
            base = json.loads(Path(params_file).read_text())
        except OSError as err:
            raise ParameterError(f"cannot read the parameter file {params_file}: {err.strerror}") from None
        except json.JSONDecodeError as err:
            raise ParameterError(f"the parameter file {params_file} is not JSON: {err.msg} (line {err.lineno})") from None
        if not isinstance(base, dict):
            raise ParameterError(f"the parameter file {params_file} must hold a JSON object")
    try:
        return PipelineParams.model_validate(parse_set(overrides, base))
    except ValidationError as err:
        first = err.errors()[0]
        where = ".".join(str(p) for p in first["loc"]) or "parameters"
        more = f" (and {err.error_count() - 1} more)" if err.error_count() > 1 else ""
        raise ParameterError(f"invalid parameter {where}: {first['msg']}{more}") from None


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "process",
        help="run the pipeline on one tree cloud",
        description="Turn one tree cloud (PLY, LAS/LAZ, XYZ) into graph.json, labels.npy, result.json, pruning.json, "
        "labelled PLY/LAZ, a PNG preview and a GLB scene.",
    )
    p.add_argument("cloud", help="input point cloud")
    p.add_argument("-o", "--output", required=True, metavar="OUTDIR", help="directory for the result files")
    p.add_argument("--params", metavar="FILE", help="JSON file with parameters (defaults: the paper's values)")
    p.add_argument(
        "--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
        help="override one parameter, e.g. graph.max_gap=0.04 (repeatable)",
    )
    p.add_argument("--units", choices=("mm", "cm", "m"), default="m", help="unit of the file's coordinates (default m)")
    p.add_argument("--models", metavar="DIR", help="model directory (default: the installed default models)")
    p.add_argument("--no-pictures", dest="pictures", action="store_false", help="do not write preview.png and scene.glb")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from treeskel import io, modelstore, pipeline

    params = load_params(args.params, args.overrides)
    started = time.perf_counter()

    def progress(stage: str, fraction: float) -> None:
        if not args.quiet:
            print(f"treeskel: [{100 * fraction:3.0f}%] {stage} ({time.perf_counter() - started:.1f} s)", file=sys.stderr)

    cloud = io.read(args.cloud, units=args.units)
    models = modelstore.load(args.models) if args.models else None
    result = pipeline.run(cloud, params, progress, models)
    try:
        paths = result.save(args.output, cloud, pictures=args.pictures)
    except OSError as err:
        raise TreeskelError(f"cannot write the result to {args.output}: {err.strerror or err}") from None
    if not args.quiet:
        for warning in result.report.warnings:
            print(f"treeskel: warning: {warning}", file=sys.stderr)
    counts = result.report.counts
    print(
        f"{args.cloud}: {len(cloud)} points, {counts.get('n_leading_branches', 0)} leading branches, "
        f"{counts.get('n_nodes', 0)} nodes, {counts.get('n_pruning_candidates', 0)} pruning candidates, "
        f"{result.report.total_seconds:.1f} s -> {Path(args.output)}"
    )
    for name in paths:
        print(f"  {paths[name]}")
    return 0
