"""Parameters of every pipeline stage: frozen, validated pydantic models with the paper's values.

Each field's description says where its default comes from: "paper" for a value the method paper
(Straub, Reiser & Griepentrog) names, otherwise why it was chosen. Unknown keys are rejected, so
a typo in a job's parameters is an error, not a silently ignored setting.

Examples
--------
>>> p = PipelineParams()
>>> p.graph.max_gap
0.03
>>> PipelineParams.model_validate({"graph": {"max_gap": 0.05}}).graph.max_gap
0.05
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

_FROZEN = ConfigDict(frozen=True, extra="forbid")


class SubsampleParams(BaseModel):
    model_config = _FROZEN
    min_spacing: float = Field(0.005, gt=0, le=0.1, description="Minimum distance between kept points, m (paper: 5 mm).")


class GroundParams(BaseModel):
    model_config = _FROZEN
    ransac_distance: float = Field(0.05, gt=0, le=1, description="RANSAC plane inlier distance, m.")
    ransac_iterations: int = Field(2000, ge=10, le=100000, description="RANSAC plane iterations.")
    max_tilt_deg: float = Field(30.0, gt=0, le=60, description="A plane tilted more than this is not taken as ground.")


class GroundFilterParams(BaseModel):
    model_config = _FROZEN
    n_estimators: int = Field(100, ge=1, le=1000, description="Random-forest trees.")
    max_depth: int | None = Field(20, ge=1, le=100)


class ColourNoiseParams(BaseModel):
    model_config = _FROZEN
    enabled: bool = Field(True, description="Run the CIELAB colour-noise forest when the cloud has colour (paper).")
    n_estimators: int = Field(100, ge=1, le=1000)
    max_depth: int | None = Field(20, ge=1, le=100)


class OutlierParams(BaseModel):
    model_config = _FROZEN
    sor_neighbours: int = Field(16, ge=2, le=200, description="Statistical outlier removal: neighbours considered.")
    sor_std_ratio: float = Field(3.0, gt=0, le=20, description="SOR: points beyond mean + ratio * std are removed.")
    component_gap: float = Field(0.03, gt=0, le=1, description="Points closer than this are connected, m.")
    min_component_points: int = Field(200, ge=1, description="Components smaller than this, not touching the trunk, are removed.")


class BranchClassifierParams(BaseModel):
    model_config = _FROZEN
    n_estimators: int = Field(200, ge=1, le=2000, description="Random-forest trees (paper: 200).")
    max_depth: int | None = Field(30, ge=1, le=200, description="Maximum tree depth (paper: 30).")
    min_samples_split: int = Field(10, ge=2, le=10000, description="Minimum samples to split a node (paper: 10).")
    radii: tuple[float, float, float, float] = Field(
        (0.02, 0.04, 0.08, 0.15), description="Feature search radii, m (paper Table 1: 2, 4, 8, 15 cm)."
    )


class TrunkParams(BaseModel):
    model_config = _FROZEN
    inlier_distance: float = Field(0.05, gt=0, le=1, description="Points within this of the trunk cylinder are trunk, m (paper: 5 cm).")
    slice_factor: float = Field(0.5, gt=0, le=5, description="Slice height as a fraction of the cylinder diameter (paper: half).")
    connect_gap: float = Field(
        0.05, gt=0, le=0.5,
        description="Connectivity check: trunk candidates closer than this are connected, m (the paper gives no value; "
        "the inlier distance, so a hole in the bark smaller than the trunk shell does not cut the stem).",
    )
    crown_ring_width: float = Field(
        0.15, ge=0, le=2,
        description="Width of the shell just outside the trunk tube searched for branches leaving the stem, m; 0 keeps "
        "the whole connected tube as trunk (the paper's behaviour).",
    )
    crown_ratio: float = Field(
        1.0, gt=0, le=100,
        description="The stem ends at the first slice where the points in that shell outnumber the trunk points by this "
        "factor (scaffolds leave there).",
    )


class NodeParams(BaseModel):
    model_config = _FROZEN
    voxel_size: float = Field(0.01, gt=0, le=0.5, description="Voxel edge for counting occupied volume, m (paper: 1 cm).")
    clusters_per_100_voxels: float = Field(2.0, gt=0, le=100, description="k-means clusters per 100 occupied voxels (paper: 2).")
    algorithm: Literal["elkan", "lloyd"] = Field("elkan", description="k-means algorithm (paper: Elkan).")
    n_init: int = Field(1, ge=1, le=50, description="k-means restarts (fixed so runs are deterministic and bounded).")
    max_iter: int = Field(100, ge=1, le=1000, description="k-means iterations per run.")
    chunk_points: int = Field(
        0, ge=0,
        description="Split the points into spatial blocks of at most this many and run k-means per block, with the "
        "same clusters per voxel (0: one k-means over all points, the paper's behaviour).",
    )
    split_disconnected: bool = Field(
        True,
        description="Split a k-means cluster whose points fall apart into pieces more than one voxel apart (k-means "
        "ignores gaps, so one cluster can straddle two branches); False is the paper's behaviour.",
    )


class GraphParams(BaseModel):
    model_config = _FROZEN
    max_gap: float = Field(0.03, gt=0, le=1, description="Edges between clusters further apart than this are removed, m (paper: 30 mm).")
    edge_weight: Literal["min_distance", "centroid"] = Field(
        "centroid",
        description="Dijkstra weight: 'min_distance' between the clusters' points (paper) or the distance between "
        "cluster centres for clusters within max_gap (shortest paths then follow the branches).",
    )
    bridge_holes: bool = Field(
        True,
        description="Second pass attaching components still disconnected after Dijkstra across larger gaps (holes in "
        "the cloud, the paper's named weakness); False is the paper's behaviour.",
    )
    bridge_max_gap: float = Field(0.3, gt=0, le=5, description="Largest hole bridged, m.")
    bridge_direction_weight: float = Field(
        1.0, ge=0, le=10,
        description="How much a bridge across a hole is penalised for not following the direction of the branch it "
        "links (0: nearest link only).",
    )
    merge_small_leading: float = Field(
        0.01, ge=0, lt=1,
        description="A subtree on the trunk with fewer than this fraction of the branch points that touches a larger "
        "leading branch is merged into it (0 keeps every subtree, the paper's behaviour).",
    )
    min_spur_length: float = Field(
        0.0, ge=0, le=2,
        description="Side spurs (leaf chains off a fork) shorter than this are folded into their fork node, m (0: keep).",
    )


class PipelineParams(BaseModel):
    """All stage parameters; every field has the paper's value (or a documented choice) as default."""

    model_config = _FROZEN
    seed: int = Field(0, ge=0, description="Seed for every random step; same input and seed give the same output.")
    subsample: SubsampleParams = Field(default_factory=SubsampleParams)
    ground: GroundParams = Field(default_factory=GroundParams)
    ground_filter: GroundFilterParams = Field(default_factory=GroundFilterParams)
    colour_noise: ColourNoiseParams = Field(default_factory=ColourNoiseParams)
    outliers: OutlierParams = Field(default_factory=OutlierParams)
    branches: BranchClassifierParams = Field(default_factory=BranchClassifierParams)
    trunk: TrunkParams = Field(default_factory=TrunkParams)
    nodes: NodeParams = Field(default_factory=NodeParams)
    graph: GraphParams = Field(default_factory=GraphParams)
