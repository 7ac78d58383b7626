"""``pruning.json``: scored pruning candidates, the rules that produced them and the season cap."""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

Vec3 = tuple[float, float, float]


class RuleHit(BaseModel):
    """One rule that fired for a candidate, with what was measured and the threshold it crossed."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    rule: str = Field(description="Rule name: water_sprout, competing, codominant, inward, crossing, narrow_crotch, "
                      "crowded, hanger.")
    measured: float = Field(description="The measured value the rule tested.")
    threshold: float = Field(description="The profile's threshold for that value.")
    comparison: Literal[">", ">=", "<", "<="] = Field(description="How measured relates to threshold when the rule fires.")
    unit: str = Field(description="Unit of measured and threshold: deg, m, ratio.")
    detail: str = Field(default="", description="A readable sentence, e.g. which branch it rubs against.")
    other_segment: int | None = Field(
        default=None, ge=0,
        description="For the rules that judge a pair of branches (crossing, crowded): the segment of the other "
        "branch, which stays. Null for the others.")


class PruningCandidate(BaseModel):
    """A cut: where, what it removes, why, and how urgent."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    id: int = Field(ge=1, description="Candidate id, 1 = highest priority.")
    segment: int = Field(ge=0, description="Id of the segment the cut is on (see graph.json segments).")
    cut_xyz: Vec3 = Field(description="Cut position at the branch collar, in the input's coordinates, m.")
    cut_normal: Vec3 = Field(description="Unit direction of the removed branch at the cut, input frame.")
    removed_nodes: list[int] = Field(description="Every node id the cut removes (the segment and all it carries).")
    diameter_at_cut: float = Field(ge=0, description="Branch diameter at the cut, m.")
    removed_volume: float = Field(ge=0, description="Wood volume removed (frusta along the removed edges), m^3.")
    rules: list[RuleHit] = Field(description="Every rule that fired for this branch.")
    priority: float = Field(ge=0, description="Priority score: sum of rule weights times how far past the threshold.")
    selected: bool = Field(description="True if the cut fits in this season's cap; false means defer to a later year.")


class PruningReport(BaseModel):
    """All candidates of a tree, ordered by priority, and what the season cap kept."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    profile: str = Field(description="Name of the rule profile used.")
    parameters: dict[str, Any] = Field(description="The full effective parameter set (profile plus overrides).")
    crown_volume: float = Field(ge=0, description="Wood volume of every branch (the trunk excluded), m^3.")
    season_cap_share: float = Field(ge=0, le=1, description="Largest share of the crown volume one season may remove.")
    selected_volume: float = Field(ge=0, description="Wood volume of the selected cuts, m^3.")
    candidates: list[PruningCandidate] = Field(default_factory=list)
    warnings: list[str] = Field(default_factory=list)
