"""Run the pipeline on every real tree cloud in ``../shared/data/trees`` and render each result.

Each cloud (the ``ply/`` copy of every tree, same points as the original file) runs to a result or to
a clear, specific error; no cloud may crash the pipeline. Each result is written to
``bench/results/real/<folder>-<name>/`` and drawn as a three-view PNG (points coloured by label, the
graph over them) at ``bench/results/real/<folder>-<name>.png``.

Usage::

    .venv/bin/python bench/real_clouds.py [--data ../shared/data/trees] [--models DIR] [--only NAME]
        [--params '{"branches": {"circle_radii": []}}']
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from treeskel import io, modelstore  # noqa: E402
from treeskel.errors import TreeskelError  # noqa: E402
from treeskel.params import PipelineParams  # noqa: E402
from treeskel.pipeline import run  # noqa: E402
from treeskel.render.png import render  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(ROOT.parent / "shared" / "data" / "trees"))
    ap.add_argument("--models")
    ap.add_argument("--out", default=str(ROOT / "bench" / "results" / "real"))
    ap.add_argument("--only", help="run only clouds whose name contains this")
    ap.add_argument("--params", default="{}", help="pipeline parameters, JSON (models trained for them)")
    args = ap.parse_args(argv)
    data, out = Path(args.data), Path(args.out)
    if not data.is_dir():
        print(f"no data at {data}", file=sys.stderr)
        return 1
    models = modelstore.load(args.models) if args.models else modelstore.load_default()
    params = PipelineParams.model_validate(json.loads(args.params))
    clouds = sorted(data.glob("*/ply/*.ply"))
    failures = 0
    for path in clouds:
        name = f"{path.parent.parent.name}-{path.stem}"
        if args.only and args.only not in name:
            continue
        t = time.perf_counter()
        try:
            cloud = io.read(path)
            result = run(cloud, params, models=models)
        except TreeskelError as err:
            print(f"{name:40s} error: {err}")
            continue
        except Exception:  # a crash is a bug: say so, keep going with the other clouds
            failures += 1
            print(f"{name:40s} CRASH\n{traceback.format_exc()}")
            continue
        result.save(out / name, None)
        png = render(cloud.xyz, result.labels, result.graph, out / f"{name}.png", title=name)
        c = result.report.counts
        warn = "; ".join(result.report.warnings)
        print(f"{name:40s} {len(cloud):>8d} pts  {time.perf_counter() - t:6.1f} s  trunk nodes {c.get('n_trunk_nodes')}"
              f"  nodes {c.get('n_nodes')}  leading {c.get('n_leading_branches')}  unassigned {c.get('unassigned', 0)}"
              f"  -> {png.name}" + (f"  [warnings: {warn}]" if warn else ""), flush=True)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
