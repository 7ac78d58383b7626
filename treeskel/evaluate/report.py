"""The evaluation report (a JSON-serialisable pydantic model) and its printing beside the paper.

Every score is a percentage (0-100) or ``None`` when its population is empty (no reference edges on
a branch, no noise points...), never NaN, so the JSON stays valid.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from treeskel.evaluate.params import EvalParams

_MODEL = ConfigDict(frozen=True, extra="forbid")

#: The paper's overall results (Straub, Reiser & Griepentrog: Table 2, Figures 2 and 4), percent.
PAPER = {
    "nodes_true_pct": 81.03,
    "edges_true_pct": 70.59,
    "edges_length_weighted_pct": 74.48,
    "point_oa": 95.19,
    "ground_tree_oa": 97.35,
    "major_minor_oa": 97.28,
}


def pct(num: float, den: float) -> float | None:
    """``100 * num / den``, or None for an empty population."""
    return None if den <= 0 else 100.0 * (float(num) / float(den))


class GroupScore(BaseModel):
    """Node and edge verification of one group of reference nodes (a leading branch, the trunk, or all)."""

    model_config = _MODEL
    group: str = Field(description="'LB k', 'trunk' or 'all'.")
    leading_branch: int | None = Field(default=None, description="Reference leading-branch id, None for trunk and all.")
    n_nodes: int = Field(ge=0, description="Reference fork nodes in the group.")
    nodes_true: int = Field(ge=0, description="Of them, matched by a computed fork with an equivalent connection.")
    nodes_true_pct: float | None = None
    n_edges: int = Field(ge=0, description="Reference edges in the group (an edge belongs to its child node's group).")
    edges_true: int = Field(ge=0, description="Of them, joined directly in the computed fork graph.")
    edges_true_pct: float | None = None
    edge_length: float = Field(ge=0, description="Total reference edge length, m.")
    edge_length_true: float = Field(ge=0, description="Length of the true edges, m.")
    edges_length_weighted_pct: float | None = None


class NodeMatch(BaseModel):
    """One reference fork and the computed fork it was matched to (one-to-one)."""

    model_config = _MODEL
    reference: int
    computed: int
    distance: float = Field(ge=0, description="m")


class EdgeFailure(BaseModel):
    """A reference edge that was not verified, and why (for finding what to fix)."""

    model_config = _MODEL
    source: int = Field(description="Reference node id, end nearer the root.")
    target: int = Field(description="Reference node id, other end.")
    group: str
    reason: str = Field(description="'unmatched end' or 'not joined directly'.")
    computed_hops: int | None = Field(
        default=None, description="Fork-graph edges between the two partners (None: not connected or an end unmatched)."
    )


class GraphScores(BaseModel):
    """Node and edge verification, overall and per leading branch."""

    model_config = _MODEL
    n_reference_nodes: int = Field(ge=0, description="Reference nodes scored (after contraction if enabled).")
    n_computed_nodes: int = Field(ge=0, description="Computed nodes left after removing degree-2 nodes.")
    n_computed_edges: int = Field(ge=0, description="Edges of the computed fork graph.")
    overall: GroupScore
    groups: list[GroupScore] = Field(description="Trunk first, then leading branches by id.")
    matches: list[NodeMatch]
    unmatched_reference: list[int] = Field(description="Reference node ids with no true match.")
    failed_edges: list[EdgeFailure] = Field(default_factory=list, description="Reference edges not verified.")


class ClassAccuracy(BaseModel):
    """Producer's and user's accuracy of one point class."""

    model_config = _MODEL
    name: str = Field(description="'trunk', 'LB k' (reference id) or 'rest'.")
    predicted_id: int | None = Field(default=None, description="Predicted leading-branch id matched to this class.")
    n_true: int = Field(ge=0, description="Points of this class in the truth (row sum).")
    n_predicted: int = Field(ge=0, description="Points predicted as this class (column sum).")
    producers_accuracy: float | None = Field(default=None, description="Correct / n_true, percent (recall).")
    users_accuracy: float | None = Field(default=None, description="Correct / n_predicted, percent (precision).")


class PointScores(BaseModel):
    """Point assignment to trunk, leading branches and rest (the paper's Figure 4)."""

    model_config = _MODEL
    population: str = Field(description="Which points were scored (see EvalParams.point_population).")
    n_points: int = Field(ge=0)
    overall_accuracy: float | None = Field(default=None, description="percent")
    rest_pct: float | None = Field(default=None, description="Share of scored points predicted 'rest' (unassignable), percent.")
    classes: list[ClassAccuracy]
    confusion: list[list[int]] = Field(description="Rows: truth class, columns: predicted class, in the order of classes.")
    leading_branch_map: dict[int, int] = Field(description="Predicted leading-branch id -> reference id (by overlap).")
    unmatched_predicted: list[int] = Field(description="Predicted leading-branch ids with no reference counterpart.")


class StageScore(BaseModel):
    """A binary classification stage of the pipeline (ground, noise, major branches)."""

    model_config = _MODEL
    name: str
    positive: str = Field(description="The positive class of precision and recall.")
    n_points: int = Field(ge=0)
    overall_accuracy: float | None = Field(default=None, description="percent")
    precision: float | None = Field(default=None, description="percent")
    recall: float | None = Field(default=None, description="percent")
    confusion: list[list[int]] = Field(description="[[true neg, false pos], [false neg, true pos]]")


class SkeletonScore(BaseModel):
    """Share of one skeleton lying within a tolerance of the other."""

    model_config = _MODEL
    tolerance: float = Field(description="m")
    precision: float | None = Field(default=None, description="Computed samples near the reference, percent.")
    recall: float | None = Field(default=None, description="Reference samples near the computed skeleton, percent.")
    f1: float | None = Field(default=None, description="percent")
    computed_length: float = Field(ge=0, description="m")
    reference_length: float = Field(ge=0, description="m")


class TrunkDiameter(BaseModel):
    """Trunk diameter at a height above ground, computed vs reference."""

    model_config = _MODEL
    height: float = Field(description="m above ground (levelled frame)")
    computed: float | None = Field(default=None, description="m")
    reference: float | None = Field(default=None, description="m")
    error: float | None = Field(default=None, description="computed - reference, m")
    error_pct: float | None = Field(default=None, description="error / reference, percent")
    computed_source: str | None = Field(default=None, description="'trunk measures' (graph.trunk) or 'node radii'.")
    reference_source: str | None = Field(default=None, description="'trunk measures' (graph.trunk) or 'node radii'.")
    note: str | None = None


class EvaluationReport(BaseModel):
    """Everything :func:`treeskel.evaluate.evaluate` measured."""

    model_config = _MODEL
    treeskel_version: str
    params: EvalParams
    graph: GraphScores
    points: PointScores | None = None
    stages: list[StageScore] = Field(default_factory=list)
    skeleton: SkeletonScore | None = None
    trunk_diameter: TrunkDiameter | None = None
    warnings: list[str] = Field(default_factory=list)


def _f(v: float | None, unit: str = "%") -> str:
    if v is None:
        return "-"
    return f"{v:.2f} {unit}".rstrip() if unit else f"{v:.2f}"


def format_report(report: EvaluationReport) -> str:
    """The report as plain-text tables: a summary beside the paper's numbers, then the details.

    Examples
    --------
    >>> from treeskel.schema import TreeGraph
    >>> from treeskel.evaluate import evaluate
    >>> g = TreeGraph.model_validate({"root": 0, "nodes": [
    ...     {"id": 0, "xyz": [0, 0, 0], "kind": "trunk"}, {"id": 1, "xyz": [0, 0, 1], "kind": "trunk"}],
    ...     "edges": [{"source": 0, "target": 1, "length": 1.0}]})
    >>> print(format_report(evaluate(g, g)).splitlines()[2])
    nodes true                           100.00 %     81.03 %
    """
    g = report.graph
    rows: list[tuple[str, float | None, float | None]] = [
        ("nodes true", g.overall.nodes_true_pct, PAPER["nodes_true_pct"]),
        ("edges true", g.overall.edges_true_pct, PAPER["edges_true_pct"]),
        ("edges true, length-weighted", g.overall.edges_length_weighted_pct, PAPER["edges_length_weighted_pct"]),
    ]
    if report.points is not None:
        rows.append(("point assignment OA", report.points.overall_accuracy, PAPER["point_oa"]))
        rows.append(("unassigned points (rest)", report.points.rest_pct, None))
    paper_stage = {"ground_tree": PAPER["ground_tree_oa"], "major_minor": PAPER["major_minor_oa"]}
    for s in report.stages:
        rows.append((f"{s.name} OA", s.overall_accuracy, paper_stage.get(s.name)))
        if s.name == "noise_filter":
            rows.append(("noise_filter precision", s.precision, None))
            rows.append(("noise_filter recall", s.recall, None))
    if report.skeleton is not None:
        tol = f"{report.skeleton.tolerance * 100:g} cm"
        rows += [
            (f"skeleton precision ({tol})", report.skeleton.precision, None),
            (f"skeleton recall ({tol})", report.skeleton.recall, None),
            (f"skeleton F1 ({tol})", report.skeleton.f1, None),
        ]
    out = [f"{'metric':<32} {'this result':>12} {'paper':>11}", "-" * 57]
    out += [f"{name:<32} {_f(v):>12} {_f(p):>11}" for name, v, p in rows]
    d = report.trunk_diameter
    if d is not None:
        mm = lambda v: None if v is None else v * 1000  # noqa: E731
        out.append(
            f"trunk diameter at {d.height:g} m: computed {_f(mm(d.computed), 'mm')}, reference {_f(mm(d.reference), 'mm')}, "
            f"error {_f(mm(d.error), 'mm')} ({_f(d.error_pct)})" + (f" [{d.note}]" if d.note else "")
        )

    out += ["", "Node and edge verification per group", f"{'group':<8} {'nodes':>7} {'true':>10} {'edges':>7} {'true':>10} {'length-wt':>10}"]
    for s in [*g.groups, g.overall]:
        out.append(
            f"{s.group:<8} {s.n_nodes:>7} {_f(s.nodes_true_pct):>10} {s.n_edges:>7} {_f(s.edges_true_pct):>10} "
            f"{_f(s.edges_length_weighted_pct):>10}"
        )
    if g.failed_edges:
        unmatched = sum(f.reason == "unmatched end" for f in g.failed_edges)
        out.append(
            f"failed edges: {len(g.failed_edges)} ({unmatched} with an unmatched end, "
            f"{len(g.failed_edges) - unmatched} with matched ends not joined directly)"
        )
    if g.unmatched_reference:
        out.append("unmatched reference nodes: " + ", ".join(map(str, g.unmatched_reference)))
    p = report.points
    if p is not None:
        names = [c.name for c in p.classes]
        w = max(8, *(len(n) for n in names))
        out += ["", f"Point assignment ({p.population} population, {p.n_points} points): rows truth, columns prediction"]
        out.append(" " * (w + 1) + " ".join(f"{n:>{w}}" for n in names) + f" {'PA':>9}")
        for c, row in zip(p.classes, p.confusion, strict=True):
            out.append(f"{c.name:<{w}} " + " ".join(f"{v:>{w}}" for v in row) + f" {_f(c.producers_accuracy):>9}")
        out.append(f"{'UA':<{w}} " + " ".join(f"{_f(c.users_accuracy):>{w}}" for c in p.classes))
        if p.leading_branch_map:
            out.append("predicted -> reference leading branch: " + ", ".join(f"{k}->{v}" for k, v in p.leading_branch_map.items()))
    for wmsg in report.warnings:
        out.append(f"warning: {wmsg}")
    return "\n".join(out)
