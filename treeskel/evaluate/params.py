"""Parameters of the evaluation: the paper's tolerances and the choices the paper leaves open.

Examples
--------
>>> EvalParams().node_tolerance
0.05
>>> EvalParams(node_tolerance=0.03).node_tolerance
0.03
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field


class EvalParams(BaseModel):
    """Tolerances of every metric; frozen and validated, unknown keys rejected."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    node_tolerance: float = Field(
        0.05, gt=0, le=1, description="A reference fork is matched by a computed fork within this distance, m (paper: 50 mm)."
    )
    connection_angle_deg: float = Field(
        45.0,
        gt=0,
        le=180,
        description=(
            "Two connections are equivalent when their directions, measured over the same arc length from "
            "their nodes, differ by at most this angle, degrees (the paper names no value: chosen so that a "
            "50 mm offset on a 10 cm edge still agrees while a connection towards another branch does not)."
        ),
    )
    spur_length: float = Field(
        0.05,
        ge=0,
        le=1,
        description=(
            "Tips whose chain to their fork is shorter than this are pruned (repeatedly) from both graphs before "
            "forks are counted, m; 0 turns it off (the paper's literal procedure). Default: the node tolerance, "
            "as a side spur that short cannot be verified."
        ),
    )
    contract_reference: bool = Field(
        True,
        description="Also remove degree-2 nodes from the reference, so hand-made bend points are not scored as forks.",
    )
    skeleton_tolerance: float = Field(
        0.02, gt=0, le=1, description="Skeleton precision/recall: a sample counts when within this of the other skeleton, m (2 cm)."
    )
    sample_step: float = Field(0.005, gt=0, le=0.1, description="Spacing of the samples along skeleton edges, m (5 mm).")
    diameter_height: float = Field(0.5, ge=0, le=10, description="Height above ground of the trunk diameter, m (paper: 0.5 m).")
    diameter_max_extrapolation: float = Field(
        0.25,
        ge=0,
        le=5,
        description="When no trunk node lies above or below the height, the nearest one is used if this close, m.",
    )
    point_population: Literal["union", "truth", "predicted", "both"] = Field(
        "union",
        description=(
            "Points scored for point assignment: major (trunk, leading branch, unassigned) in the truth or the "
            "prediction ('union'), in the truth only, in the prediction only (the paper's segmented tree), or in both."
        ),
    )
