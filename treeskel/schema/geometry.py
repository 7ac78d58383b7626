"""Branch geometry in ``graph.json``: segments between forks and the trunk diameters.

All lengths are metres, all angles degrees. Angles are measured in the levelled frame (z up,
ground at z = 0, see ``TreeGraph.transform``) because "vertical" and "downward" only mean
something there; positions stay in the input frame like every other position in the graph.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field


class Segment(BaseModel):
    """One branch piece from a fork (or the trunk) to the next fork or to a tip.

    ``nodes`` lists the segment's node ids from base to tip; the base node's parent (the fork it
    grows from) is ``junction_node``. The trunk is segment 0 with order 0.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    id: int = Field(ge=0, description="Segment id; 0 is the trunk.")
    nodes: list[int] = Field(description="Node ids from the base to the tip of the segment.")
    junction_node: int | None = Field(
        default=None, description="The parent node the segment grows from (a fork or a trunk node); null for the trunk."
    )
    parent_segment: int | None = Field(default=None, description="Segment the junction node belongs to.")
    continues_parent: bool = Field(
        default=False,
        description="True for the child of a fork that carries the parent's axis on (thickest and straightest); "
        "it keeps the parent's order, the other children get order + 1.",
    )
    order: int = Field(ge=0, description="Branching order from the trunk: 0 trunk, 1 leading branch, 2 its laterals ...")
    length: float = Field(ge=0, description="Path length from the junction node to the tip node, m.")
    base_diameter: float | None = Field(default=None, ge=0, description="Diameter at the base (first node), m.")
    tip_diameter: float | None = Field(default=None, ge=0, description="Diameter at the last node, m.")
    elevation_deg: float = Field(
        ge=-90, le=90, description="Angle of the base-to-tip direction above the horizontal, degrees (90 = straight up)."
    )
    azimuth_deg: float = Field(
        ge=0, lt=360, description="Compass direction of the base-to-tip direction in the levelled frame, degrees "
        "counter-clockwise from +x."
    )
    junction_angle_deg: float | None = Field(
        default=None, ge=0, le=180,
        description="Angle between the segment's initial direction and the parent's direction at the junction, degrees.",
    )
    diameter_ratio: float | None = Field(
        default=None, ge=0, description="Base diameter divided by the parent's diameter at the junction."
    )
    radial_angle_deg: float | None = Field(
        default=None, ge=0, le=180,
        description="Angle between the horizontal direction of the segment and the outward direction from the trunk "
        "axis at its base, degrees: 0 grows straight out, 180 straight in toward the trunk; null when near-vertical.",
    )
    points_into_crown: bool = Field(
        default=False, description="True when the segment grows toward the trunk axis (radial angle over the threshold)."
    )
    n_points: int = Field(default=0, ge=0, description="Input points assigned to the segment's nodes.")


class TrunkMeasures(BaseModel):
    """Trunk diameters from circle fits to horizontal slices of the trunk points."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    diameter_05: float | None = Field(default=None, ge=0, description="Trunk diameter at 0.5 m above ground, m.")
    diameter_13: float | None = Field(
        default=None, ge=0, description="Trunk diameter at 1.3 m above ground (breast height), m; null if the trunk is shorter."
    )
    height: float = Field(default=0.0, ge=0, description="Height of the highest trunk node above ground, m.")
    fit_rms_05: float | None = Field(default=None, ge=0, description="RMS residual of the 0.5 m circle fit, m.")
    fit_rms_13: float | None = Field(default=None, ge=0, description="RMS residual of the 1.3 m circle fit, m.")
