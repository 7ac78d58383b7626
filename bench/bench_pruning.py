"""Benchmark of branch geometry and pruning candidates on synthetic trees with planted defects.

Three settings:

- ``truth``: the generator's skeleton (radii removed) with the generator's point-to-node
  assignment, so the numbers isolate the geometry and pruning stages;
- ``skeleton``: the skeleton stages 7-10 (``treeskel.pipeline.skeletonise``) on perfect preprocessing
  (``treeskel.oracle``), then geometry and pruning: everything after the classifiers;
- ``pipeline``: the whole method end to end (``treeskel.pipeline.run``, needs trained models).

In the last two the graph and the pruning report are the pipeline's own: geometry runs inside it
on its own point-to-node assignment (the trunk slice or k-means cluster of each subsampled point).

Seeds default to 2100-2111. Development used seeds below 2000 and 2001-2005; ``min_slenderness``
was chosen on 2100-2111, ``min_support`` and ``competing_min_reach`` on the false candidates of
2100-2111, 2200-2211 and 2300-2311; 2400-2411 is untouched (docs/geometry-and-pruning.md).

Scores
------
- pruning precision / recall: a candidate matches a target (a planted defect or a natural crossing)
  when its cut is within 10 cm of the true cut (one-to-one, nearest first). Natural laterals that
  grow into the crown by the default profile's definition on the exact axes are optional targets
  (as PASCAL VOC's "difficult" objects): a candidate matched to one counts neither as right nor as
  wrong, and one not found is not a miss;
- trunk diameter error at 0.5 m and 1.3 m (mm);
- branch diameter MAE (mm) over skeleton nodes of branches of 2 cm and more (the nearest estimated
  node within 3 cm in the pipeline setting);
- elevation-angle error (deg) of the first 0.5 m of every major lateral at least 0.5 m long
  (pipeline setting only: in the truth setting node positions are exact, so angles are too).

Usage::

    python bench/bench_pruning.py [--seeds 2100-2111] [--points 200000] [--mode truth,skeleton,pipeline]
        [--profile meadow_high_stem] [--set '{"min_slenderness": 0}'] [--synth '{"hole_rate": 0.3}']
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from treeskel.geometry import describe, measure  # noqa: E402
from treeskel.geometry.topology import Topology, apply_transform  # noqa: E402
from treeskel.params import PruningParams  # noqa: E402
from treeskel.pruning import find_candidates  # noqa: E402
from treeskel.pruning.context import Context  # noqa: E402
from treeskel.synth import SynthParams, make_tree  # noqa: E402

LITERATURE = [
    ("trunk diameter error [mm]", "4.71 (AppleQSM, 84 apple trees)", "<= 2"),
    ("branch diameter MAE [mm]", "6.86 (AppleQSM)", "<= 4"),
    ("branch elevation error [deg]", "7.48 (AppleQSM)", "<= 5"),
    ("pruning precision", "-", ">= 0.90"),
    ("pruning recall", "~0.89 walnut; 0.85 long / 0.69 overlapping (apple, rules)", ">= 0.85"),
]


def match_cuts(cands: list[np.ndarray], truth: list[np.ndarray], tol: float = 0.10) -> list[tuple[int, int, float]]:
    """One-to-one matches (candidate, truth, distance), nearest pairs first, within ``tol``."""
    pairs = sorted((float(np.linalg.norm(c - t)), i, j) for i, c in enumerate(cands) for j, t in enumerate(truth))
    used_c, used_t, out = set(), set(), []
    for d, i, j in pairs:
        if d > tol:
            break
        if i not in used_c and j not in used_t:
            used_c.add(i)
            used_t.add(j)
            out.append((i, j, d))
    return out


def match_targets(cands: list[np.ndarray], truth: list[np.ndarray], optional: list[bool],
                  tol: float = 0.10) -> list[tuple[int, int, float]]:
    """:func:`match_cuts` against the required targets first, then the candidates left against the
    optional ones (a candidate near both counts for the required target)."""
    req = [j for j in range(len(truth)) if not optional[j]]
    opt = [j for j in range(len(truth)) if optional[j]]
    m = [(i, req[j], d) for i, j, d in match_cuts(cands, [truth[j] for j in req], tol)]
    left = [i for i in range(len(cands)) if i not in {a for a, _, _ in m}]
    m += [(left[i], opt[j], d) for i, j, d in match_cuts([cands[i] for i in left], [truth[j] for j in opt], tol)]
    return m


def strip_radii(graph):
    return graph.model_copy(update={"nodes": [n.model_copy(update={"radius": None}) for n in graph.nodes],
                                    "segments": [], "trunk": None})


def diameter_errors(est, truth) -> np.ndarray:
    """|d_est - d_true| over truth branch nodes with d_true >= 2 cm (nearest estimated node within 3 cm)."""
    # Both graphs are in the input frame; compare them in the true levelled frame (the estimated
    # levelling of a full run differs a little from the truth's).
    t = np.array(truth.transform)
    tl = apply_transform(t, np.array([n.xyz for n in truth.nodes]))
    el = apply_transform(t, np.array([n.xyz for n in est.nodes]))
    tr = np.array([2 * (n.radius or 0) for n in truth.nodes])
    er = np.array([2 * (n.radius or 0) for n in est.nodes])
    tk = np.array([n.kind == "branch" for n in truth.nodes])
    ek = np.array([n.kind == "branch" for n in est.nodes])
    sel = tk & (tr >= 0.02)
    if not ek.any() or not sel.any():
        return np.zeros(0)
    d, j = cKDTree(el[ek]).query(tl[sel], distance_upper_bound=0.03)
    ok = np.isfinite(d)
    return np.abs(er[ek][j[ok]] - tr[sel][ok])


def _pca_dir(p: np.ndarray, ref: np.ndarray) -> np.ndarray:
    c = p - p.mean(axis=0)
    _, vecs = np.linalg.eigh(c.T @ c)
    d = vecs[:, -1]
    return d if d @ ref >= 0 else -d


def elevation_errors(est, truth_desc, span: float = 0.5) -> tuple[np.ndarray, int]:
    """Elevation error of the first ``span`` of each truth lateral (>= span long); and how many were tried."""
    ctx = Context(truth_desc)
    et = Topology.from_graph(est, np.array(truth_desc.transform))
    etree = cKDTree(et.pos)
    errs, tried = [], 0
    for sid, seg in ctx.segments.items():
        if sid == 0 or seg.continues_parent:
            continue
        lat = ctx.lateral(sid)
        if lat is None or lat.axis_length < span:
            continue
        tried += 1
        nodes = [k for k in lat.axis_nodes if ctx.topo.depth[k] - ctx.topo.depth[lat.junction] <= span]
        if len(nodes) < 3:
            continue
        tp = ctx.topo.pos[nodes]
        tdir = _pca_dir(tp, tp[-1] - tp[0])
        d, j = etree.query(tp, distance_upper_bound=0.04)
        ok = np.isfinite(d)
        idx = np.unique(j[ok])
        if len(idx) < 3 or np.linalg.norm(et.pos[idx].max(0) - et.pos[idx].min(0)) < span / 2:
            continue
        edir = _pca_dir(et.pos[idx], tdir)
        errs.append(abs(np.degrees(np.arcsin(np.clip(edir[2], -1, 1))) - np.degrees(np.arcsin(np.clip(tdir[2], -1, 1)))))
    return np.array(errs), tried


def pipeline_result(tree, oracle: bool, pruning: PruningParams):
    """The pipeline's own graph and pruning report (or those of stages 7-10 on oracle preprocessing).

    Geometry and pruning run inside the pipeline on its own point-to-node assignment (each
    subsampled point's trunk slice or k-means cluster); a run whose geometry failed is reported.
    """
    from treeskel.params import PipelineParams
    from treeskel.pipeline import run, skeletonise

    params = PipelineParams(pruning=pruning)
    if oracle:
        from treeskel.oracle import oracle_preprocess

        res = skeletonise(tree.cloud, oracle_preprocess(tree), params)
    else:
        res = run(tree.cloud, params)
    if not res.graph.segments:
        raise RuntimeError(f"the pipeline measured no segments: {res.report.warnings}")
    return res.graph, res.pruning


def evaluate(graph, tree, truth_desc, params: PruningParams, with_angles: bool, report=None) -> dict:
    """Scores of one tree; ``report`` is the pipeline's own pruning report (computed here when None)."""
    report = find_candidates(graph, params) if report is None else report
    truth = [np.array(d["cut_xyz"]) for d in tree.pruning_truth]
    optional = [bool(d.get("optional", False)) for d in tree.pruning_truth]
    cands = [np.array(c.cut_xyz) for c in report.candidates]
    m = match_targets(cands, truth, optional)
    sel = [c.selected for c in report.candidates]
    m_sel = match_targets([c for c, s in zip(cands, sel, strict=True) if s], truth, optional)
    scored = [j for j in range(len(truth)) if not optional[j]]
    kinds = [tree.pruning_truth[j]["kind"] for j in scored]
    found = {j for _, j, _ in m}
    matched = {i for i, _, _ in m}
    n_opt, n_opt_sel = sum(optional[j] for _, j, _ in m), sum(optional[j] for _, j, _ in m_sel)
    out = {
        # a candidate on an optional target (a natural inward branch) is neither right nor wrong
        "n_truth": len(scored), "n_cand": len(cands) - n_opt, "tp": len(m) - n_opt,
        "n_sel": int(sum(sel)) - n_opt_sel, "tp_sel": len(m_sel) - n_opt_sel, "n_optional_matched": n_opt,
        "kinds": kinds, "found": [k in found for k in scored],
        "fp_rules": [[h.rule for h in c.rules] for i, c in enumerate(report.candidates) if i not in matched],
        "cut_dist": [d for _, j, d in m if not optional[j]],
    }
    # Is the planted branch in the graph at all (half of its skeleton nodes within 5 cm of a graph node)?
    tl = apply_transform(np.array(tree.skeleton.transform), np.array([n.xyz for n in tree.skeleton.nodes]))
    index = {n.id: k for k, n in enumerate(tree.skeleton.nodes)}
    est = cKDTree(apply_transform(np.array(tree.skeleton.transform), np.array([n.xyz for n in graph.nodes])))
    out["present"] = [bool(np.median(est.query(tl[[index[i] for i in d["node_ids"]]])[0]) < 0.05) if d["node_ids"] else False
                      for d in (tree.pruning_truth[j] for j in scored)]
    tm = graph.trunk
    out["trunk05"] = abs(tm.diameter_05 - tree.trunk_diameter_05) * 1000 if tm and tm.diameter_05 else np.nan
    out["trunk13"] = abs(tm.diameter_13 - tree.trunk_diameter_13) * 1000 if tm and tm.diameter_13 else np.nan
    de = diameter_errors(graph, tree.skeleton)
    out["diam_err"] = de * 1000
    if with_angles:
        ee, tried = elevation_errors(graph, truth_desc)
        out["elev_err"], out["elev_tried"] = ee, tried
    return out


def summarise(name: str, rows: list[dict]) -> dict:
    tp = sum(r["tp"] for r in rows)
    nc = sum(r["n_cand"] for r in rows)
    n_opt = sum(r["n_optional_matched"] for r in rows)
    nt = sum(r["n_truth"] for r in rows)
    tps = sum(r["tp_sel"] for r in rows)
    ns = sum(r["n_sel"] for r in rows)
    t05 = np.array([r["trunk05"] for r in rows], float)
    t13 = np.array([r["trunk13"] for r in rows], float)
    de = np.concatenate([r["diam_err"] for r in rows]) if rows else np.zeros(0)
    s = {
        "precision": tp / nc if nc else float("nan"), "recall": tp / nt if nt else float("nan"),
        "precision_selected": tps / ns if ns else float("nan"), "recall_selected": tps / nt if nt else float("nan"),
        "trunk05_mean": np.nanmean(t05), "trunk05_max": np.nanmax(t05), "trunk13_mean": np.nanmean(t13),
        "trunk13_max": np.nanmax(t13), "branch_mae": float(de.mean()) if len(de) else float("nan"),
        "n_diam": len(de), "tp": tp, "n_cand": nc, "n_truth": nt,
    }
    if "elev_err" in rows[0]:
        ee = np.concatenate([r["elev_err"] for r in rows])
        s["elev_mae"] = float(ee.mean()) if len(ee) else float("nan")
        s["elev_n"] = f"{len(ee)}/{sum(r['elev_tried'] for r in rows)}"
    by_kind: dict[str, list[bool]] = {}
    for r in rows:
        for k, f in zip(r["kinds"], r["found"], strict=True):
            by_kind.setdefault(k, []).append(f)
    s["recall_by_kind"] = {k: f"{sum(v)}/{len(v)}" for k, v in sorted(by_kind.items())}
    present = [(f, p) for r in rows for f, p in zip(r["found"], r["present"], strict=True)]
    n_present = sum(p for _, p in present)
    s["present"] = f"{n_present}/{len(present)}"
    s["recall_present"] = sum(f for f, p in present if p) / n_present if n_present else float("nan")
    fp: dict[str, int] = {}
    for r in rows:
        for rules in r["fp_rules"]:
            fp[rules[0]] = fp.get(rules[0], 0) + 1
    s["fp_by_first_rule"] = fp
    print(f"\n== {name}: {len(rows)} trees ==")
    print(f"pruning: {tp}/{nc} candidates match a planted defect (precision {s['precision']:.3f}), "
          f"{tp}/{nt} defects found (recall {s['recall']:.3f}); this season's selection: precision "
          f"{s['precision_selected']:.3f}, recall {s['recall_selected']:.3f}; {n_opt} candidate(s) on optional "
          f"targets (natural inward branches) not counted")
    print(f"recall by kind: {s['recall_by_kind']}; unmatched candidates by first rule: {fp}")
    print(f"planted branches present in the graph: {s['present']}; recall over those: {s['recall_present']:.3f}")
    print(f"trunk diameter error: 0.5 m mean {s['trunk05_mean']:.2f} mm (max {s['trunk05_max']:.2f}), "
          f"1.3 m mean {s['trunk13_mean']:.2f} mm (max {s['trunk13_max']:.2f})")
    print(f"branch diameter MAE (>= 2 cm): {s['branch_mae']:.2f} mm over {s['n_diam']} nodes")
    if "elev_mae" in s:
        print(f"branch elevation error: {s['elev_mae']:.2f} deg over {s['elev_n']} laterals")
    return s


def table(results: dict[str, dict]) -> None:
    print("\n| measure | literature | target | " + " | ".join(results) + " |")
    print("|---|---|---|" + "---|" * len(results))
    keys = [
        ("trunk diameter error [mm]", lambda s: f"{max(s['trunk05_mean'], s['trunk13_mean']):.2f}"),
        ("branch diameter MAE [mm]", lambda s: f"{s['branch_mae']:.2f}"),
        ("branch elevation error [deg]", lambda s: f"{s['elev_mae']:.2f}" if "elev_mae" in s else "exact (truth nodes)"),
        ("pruning precision", lambda s: f"{s['precision']:.3f}"),
        ("pruning recall", lambda s: f"{s['recall']:.3f}"),
    ]
    for (label, lit, target), (_, fn) in zip(LITERATURE, keys, strict=True):
        print(f"| {label} | {lit} | {target} | " + " | ".join(fn(s) for s in results.values()) + " |")


def parse_seeds(text: str) -> list[int]:
    """``"2100-2111"``, ``"2100,2105"`` or both: ``"4300-4311,4400-4411"``."""
    seeds: list[int] = []
    for part in text.split(","):
        a, _, b = part.partition("-")
        seeds += list(range(int(a), int(b) + 1)) if b else [int(a)]
    return seeds


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="2100-2111")
    ap.add_argument("--points", type=int, default=200_000)
    ap.add_argument("--mode", default="truth,skeleton", help="comma list of truth, skeleton, pipeline")
    ap.add_argument("--profile", default="meadow_high_stem")
    ap.add_argument("--set", default="{}", help='overrides of the profile, JSON, e.g. \'{"min_slenderness": 0}\'')
    ap.add_argument("--dump", default=None, help="directory to write each measured graph and the truth to")
    ap.add_argument("--synth", default="{}", help='overrides of the synthetic trees, JSON, e.g. \'{"hole_rate": 0.3}\'')
    args = ap.parse_args(argv)
    params = PruningParams.model_validate({"profile": args.profile} | json.loads(args.set))
    modes = args.mode.split(",")
    rows: dict[str, list[dict]] = {m: [] for m in modes}
    for seed in parse_seeds(args.seeds):
        t0 = time.perf_counter()
        tree = make_tree(SynthParams.model_validate({"seed": seed, "n_points": args.points} | json.loads(args.synth)))
        truth_desc = describe(tree.skeleton)
        line = f"seed {seed}: {len(tree.pruning_truth)} planted ({', '.join(d['kind'] for d in tree.pruning_truth)})"
        for mode in modes:
            t1 = time.perf_counter()
            try:
                report = None
                if mode == "truth":
                    xyz = apply_transform(np.array(tree.skeleton.transform), tree.cloud.xyz)
                    g = measure(strip_radii(tree.skeleton), xyz, tree.point_node)
                else:
                    g, report = pipeline_result(tree, oracle=(mode == "skeleton"), pruning=params)
                if args.dump:
                    out = Path(args.dump)
                    out.mkdir(parents=True, exist_ok=True)
                    (out / f"{seed}_{mode}_graph.json").write_text(g.model_dump_json())
                    (out / f"{seed}_pruning_truth.json").write_text(json.dumps(tree.pruning_truth))
                r = evaluate(g, tree, truth_desc, params, with_angles=(mode != "truth"), report=report)
            except Exception as err:  # a benchmark reports a failure and goes on
                line += f"; {mode} failed: {type(err).__name__}: {err}"
                continue
            r["seconds"] = time.perf_counter() - t1
            rows[mode].append(r)
            line += f"; {mode} {r['tp']}/{r['n_cand']} of {r['n_truth']} ({r['seconds']:.1f} s)"
        print(line + f" [{time.perf_counter() - t0:.1f} s]", flush=True)
    results = {name: summarise(name, r) for name, r in rows.items() if r}
    table(results)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
