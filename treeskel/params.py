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

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

_FROZEN = ConfigDict(frozen=True, extra="forbid")


class SubsampleParams(BaseModel):
    model_config = _FROZEN
    min_spacing: float = Field(0.005, gt=0, le=0.1, description="Minimum distance between kept points, m (paper: 5 mm).")


class GroundParams(BaseModel):
    model_config = _FROZEN
    ransac_distance: float = Field(0.05, gt=0, le=1, description="RANSAC plane inlier distance, m.")
    ransac_iterations: int = Field(2000, ge=10, le=100000, description="RANSAC plane iterations.")
    max_tilt_deg: float = Field(30.0, gt=0, le=60, description="A plane tilted more than this is not taken as ground.")
    column_size: float = Field(0.25, gt=0, le=10, description="Side of the x/y columns whose lowest points may vote for the ground, m.")
    candidate_band: float = Field(0.2, gt=0, le=5, description="Points within this of their column's lowest point are ground candidates, m.")
    min_coverage: float = Field(0.3, ge=0, le=1, description="The plane's inliers must reach this fraction of the occupied columns.")
    max_below_fraction: float = Field(0.02, ge=0, le=1, description="At most this fraction of the cloud may lie below the plane.")
    fallback_percentile: float = Field(0.1, ge=0, le=50, description="Without a ground plane, z = 0 at this percentile of heights.")


class GroundFilterParams(BaseModel):
    model_config = _FROZEN
    n_estimators: int = Field(50, ge=1, le=1000, description="Random-forest trees (used by `treeskel train`; the paper names none).")
    max_depth: int | None = Field(16, ge=1, le=100, description="Maximum tree depth (used by `treeskel train`).")
    max_height: float = Field(0.6, gt=0, le=10, description="Points higher than this above the ground plane are tree without asking the forest, m.")
    predict_voxel: float = Field(0.01, ge=0, le=0.2, description="Classify voxels of this edge (mean features) instead of points, m; 0: every point.")


class ColourNoiseParams(BaseModel):
    model_config = _FROZEN
    enabled: bool = Field(True, description="Run the CIELAB colour-noise forest when the cloud has colour (paper).")
    n_estimators: int = Field(50, ge=1, le=1000, description="Random-forest trees (used by `treeskel train`; the paper names none).")
    max_depth: int | None = Field(16, ge=1, le=100, description="Maximum tree depth (used by `treeskel train`).")


class OutlierParams(BaseModel):
    model_config = _FROZEN
    sor_neighbours: int = Field(16, ge=2, le=200, description="Statistical outlier removal: neighbours considered.")
    sor_std_ratio: float = Field(
        5.0, gt=0, le=20,
        description="SOR: points beyond mean + ratio * std are removed (the paper names no value; 3 also cuts the tips of "
        "thin twigs on clean clouds, isolated outliers lie far beyond 5).",
    )
    component_gap: float = Field(0.03, gt=0, le=1, description="Points closer than this are connected, m.")
    min_component_points: int = Field(200, ge=1, description="Components smaller than this, not touching the trunk, are removed.")
    adaptive_gap_factor: float = Field(
        2.5, ge=0, le=20,
        description="The linking gap is at least this times the median 16-neighbour distance (sparse clouds); 0: always component_gap.",
    )
    fragment_distance: float = Field(
        0.2, ge=0, le=1,
        description="Small components this close to the kept tree stay (twig pieces beyond a hole), m; 0: all small ones go (paper).",
    )


class BranchClassifierParams(BaseModel):
    model_config = _FROZEN
    n_estimators: int = Field(200, ge=1, le=2000, description="Random-forest trees (paper: 200).")
    max_depth: int | None = Field(30, ge=1, le=200, description="Maximum tree depth (paper: 30).")
    min_samples_split: int = Field(10, ge=2, le=10000, description="Minimum samples to split a node (paper: 10).")
    max_samples: float | None = Field(
        None, gt=0, le=1,
        description="Share of the training rows each tree's bootstrap sample draws (None: as many as there are rows, "
        "scikit-learn's default; the paper does not say).",
    )
    radii: tuple[float, float, float, float] = Field(
        (0.02, 0.04, 0.08, 0.15), description="Feature search radii, m (paper Table 1: 2, 4, 8, 15 cm)."
    )
    feature_grids: tuple[float, float, float, float] = Field(
        (0.0, 0.01, 0.02, 0.0375),
        description="Voxel edge each radius is evaluated on, m (0: the subsample itself); coarser levels keep large radii cheap.",
    )
    normalise_counts: bool = Field(
        True,
        description="Neighbour counts relative to the cloud's own sampling density, so one model serves sparse and dense "
        "clouds; False: raw counts as CloudCompare computes them (paper).",
    )
    circle_radii: tuple[float, ...] = Field(
        (0.03, 0.045), max_length=4,
        description="Radii at which the branch forest also sees the wood's cross-section: a circle fitted across the "
        "local axis (radius, residual, sector cover; treeskel.stages.cross_section), m; the models are trained for "
        "these radii. Empty: the 20 features of Table 1 alone (paper).",
    )
    predict_voxel: float = Field(
        0.02, ge=0, le=0.2,
        description="Classify voxels of this edge (mean features; faster and on synthetic trees slightly more accurate) instead of points, m; 0: every point (paper).",
    )
    context_radii: tuple[float, ...] = Field(
        (0.03, 0.06, 0.12), max_length=6,
        description="Radii at which a second forest reads the first forest's calls around every voxel (mean, share "
        "major, maximum) before the final call, m; the context model is trained for these radii. Empty: the first "
        "forest's call stands (paper).",
    )
    context_gate_slack: float = Field(
        2.0, ge=1, le=100,
        description="The context forest runs on a cloud when the first forest's typical uncertainty there (1 minus its "
        "typical confidence) is at most this many times that on the least sure tree the context model learnt from; "
        "otherwise the first call stands and the result says why. 1: only clouds the first forest is as sure of as of "
        "every training tree (a held-out synthetic tree fell short of that by 0.001 and lost 15 points of edges).",
    )

    @field_validator("context_radii")
    @classmethod
    def _context_radii(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if any(not 0 < r <= 1 for r in v) or list(v) != sorted(set(v)):
            raise ValueError("context_radii must be increasing, distinct and in (0, 1] m")
        return v

    @field_validator("circle_radii")
    @classmethod
    def _circle_radii(cls, v: tuple[float, ...]) -> tuple[float, ...]:
        if any(not 0.01 <= r <= 0.15 for r in v) or list(v) != sorted(set(v)):
            raise ValueError("circle_radii must be increasing, distinct and in [0.01, 0.15] m")
        return v


class CylinderParams(BaseModel):
    model_config = _FROZEN
    band_low: float = Field(0.3, ge=0, le=10, description="Lower edge of the stem band the trunk cylinder is fitted to, m above ground.")
    band_high: float = Field(1.3, gt=0, le=20, description="Upper edge of that band, m above ground.")
    slice_height: float = Field(0.1, gt=0, le=2, description="Height of the slices a circle is fitted to, m.")
    ransac_iterations: int = Field(300, ge=10, le=100000, description="Three-point circle hypotheses per slice.")
    ransac_tolerance: float = Field(0.01, gt=0, le=0.5, description="Circle RANSAC inlier distance and robust-loss scale, m.")
    inlier_distance: float = Field(0.02, gt=0, le=0.5, description="Band points this close to the surface count as cylinder inliers, m.")
    min_radius: float = Field(0.02, gt=0, le=1, description="Smallest trunk radius accepted, m.")
    max_radius: float = Field(0.5, gt=0, le=5, description="Largest trunk radius accepted, m (an old meadow tree's stem is up to about 1 m thick).")
    min_slices: int = Field(3, ge=1, le=100, description="Slices whose circles must agree on one axis.")
    min_points: int = Field(50, ge=3, description="Fewest band points to try a fit.")
    max_tilt_deg: float = Field(45.0, gt=0, le=90, description="A trunk tilted more than this from vertical is rejected.")

    @model_validator(mode="after")
    def _band_order(self) -> CylinderParams:
        if self.band_high <= self.band_low:
            raise ValueError("cylinder band_high must be above band_low")
        if self.max_radius <= self.min_radius:
            raise ValueError("cylinder max_radius must exceed min_radius")
        return self


class TrunkParams(BaseModel):
    model_config = _FROZEN
    inlier_distance: float = Field(0.05, gt=0, le=1, description="Points within this of the trunk cylinder are trunk, m (paper: 5 cm).")
    slice_factor: float = Field(0.5, gt=0, le=5, description="Slice height as a fraction of the cylinder diameter (paper: half).")
    label_margin: float = Field(
        0.01, ge=0, le=1,
        description="Trunk points (of the cylinder's shell and of stub nodes) more than this outside the stem's radius at "
        "their trunk slice (the smallest fitted radius of the slice and the slices next to it: a branch leaving a slice "
        "widens its circle) take the label of the nearest leading-branch point: they are the bases of the branches "
        "leaving the stem (treeskel.stages.stem_labels; labels only; 0: all stay trunk, the paper's behaviour), m. "
        "Held-out synthetic trees: 99 % of the true trunk points lie within 1.6-2.5 cm of their slice's radius.",
    )
    label_reach: float = Field(0.1, gt=0, le=1, description="A trunk point is relabelled only to a leading-branch point this close, m.")
    top_label_margin: float | None = Field(
        0.05, ge=0, le=2,
        description="Trunk points more than this above the trunk's highest junction (along its axis) take the label of "
        "the nearest leading-branch point within top_label_reach: the tube there holds the last scaffolds' bases, "
        "and the graph's trunk ends at that junction (treeskel.stages.stem_labels; labels only; None: they stay trunk, "
        "the paper's behaviour), m.",
    )
    top_label_reach: float = Field(
        0.5, gt=0, le=2, description="A trunk point above the top junction is relabelled only to a leading-branch point this close, m."
    )
    connect_gap: float = Field(
        0.1, gt=0, le=0.5,
        description="Connectivity check: trunk candidates closer than this are connected, m (the paper gives no value; "
        "10 cm so that an occlusion hole across the bark does not cut the stem, measured on hole rates up to 0.5).",
    )
    crown_ring_width: float = Field(
        0.15, ge=0, le=2,
        description="Width of the shell just outside the trunk tube searched for branches leaving the stem, m; 0 keeps "
        "the whole connected tube as trunk (the paper's behaviour).",
    )
    crown_ratio: float = Field(
        1.2, gt=0, le=100,
        description="The stem ends at the first slice where the major-wood points in that shell outnumber the trunk "
        "points by this factor (scaffolds leave there). 1.2 rather than 1: with the cross-section columns the forest "
        "calls more of a scaffold's base major, and at 1 the stem of two real orchard-sized clouds (rtwig, pytlidar "
        "tree_2) ended at the first scaffold, its continuation and every scaffold above taken for one leading branch; "
        "on 48 synthetic trees 1 and 1.2 score within 0.15 points.",
    )
    top_fork_share: float = Field(
        0.15, ge=0, le=0.5,
        description="Where a piece of stem above the last trunk slice (inside the extended tube, within top_fork_reach) "
        "divides "
        "into branches each carrying at least this share of it, that piece is trunk and each branch a leading branch "
        "(0: off).",
    )
    top_fork_reach: float = Field(
        0.3, gt=0, le=2,
        description="How far above the last trunk slice (rise along the stem axis) the stem is followed to where it "
        "divides, m (the synthetic "
        "trees spread their scaffold junctions over 20-45 cm; 0.5 m already split a scaffold's own first fork).",
    )
    refine_nodes: bool = Field(
        True,
        description="Root the graph at the stem foot, give each leading branch a trunk node at the height where its axis "
        "meets the trunk, and fold trunk slices above the last junction into it (False: slice centres only, the paper).",
    )
    junction_fit: bool = Field(
        True,
        description="With refine_nodes, follow the axis of a cylinder fitted to the points of a leading branch's first "
        "25 cm back to the trunk for its junction (False: the line through its node centres, which sit off the axis "
        "where the trunk's shell cuts the branch base).",
    )
    junction_tangent: bool = Field(
        True,
        description="With junction_fit, follow a leading branch back to the trunk along its direction at its base, "
        "carried on from the turn between the fitted axes of its first 12.5 cm and its first 25 cm (False: along the "
        "25 cm axis, which runs along the chord of a scaffold curving up and meets the trunk too low). Full pipeline, "
        "64 synthetic trees, nodes / edges / length-weighted, with graph.tip_gap_reach on in both: 84.65 / 71.33 / 70.70 -> "
        "84.92 / 72.12 / 71.04.",
    )
    core_radius: float = Field(0.4, gt=0, lt=1, description="Core of a slice, as a fraction of the trunk radius.")
    core_fraction: float = Field(
        0.05, gt=0, le=1,
        description="The stem ends at the first slice with more than this fraction of its tube points in the core "
        "(a stem slice is a hollow ring; where the last scaffolds split it, their bark crosses the centre).",
    )


class NodeParams(BaseModel):
    model_config = _FROZEN
    voxel_size: float = Field(0.01, gt=0, le=0.5, description="Voxel edge for counting occupied volume, m (paper: 1 cm).")
    clusters_per_100_voxels: float = Field(2.0, gt=0, le=100, description="k-means clusters per 100 occupied voxels (paper: 2).")
    algorithm: Literal["elkan", "lloyd"] = Field("elkan", description="k-means algorithm (paper: Elkan).")
    n_init: int = Field(1, ge=1, le=50, description="k-means restarts (fixed so runs are deterministic and bounded).")
    max_iter: int = Field(100, ge=1, le=1000, description="k-means iterations per run.")
    chunk_points: int = Field(
        5000, ge=0,
        description="Split the points into spatial blocks of at most this many and run k-means per block, with the "
        "same clusters per voxel, so the cost grows linearly (0: one k-means over all points, the paper's behaviour; "
        "bench/bench_accuracy.py shows both score alike).",
    )
    split_disconnected: bool = Field(
        True,
        description="Split a k-means cluster whose points fall apart into pieces more than one voxel apart (k-means "
        "ignores gaps, so one cluster can straddle two branches); False is the paper's behaviour.",
    )
    contract_radius: float = Field(
        0.1, ge=0, le=1,
        description="Before k-means, pull points towards the branch axis by neighbourhood means of this radius, m, so "
        "clusters on thick branches are slices with centres on the axis, not patches on the bark (0: the paper's "
        "k-means on the raw points).",
    )
    contract_iterations: int = Field(3, ge=0, le=20, description="Neighbourhood-mean steps of the contraction.")
    method: Literal["kmeans", "level_sets"] = Field(
        "level_sets",
        description="'kmeans': the paper's k-means clusters; 'level_sets': slices of equal geodesic distance from the "
        "trunk, split into connected pieces, so nodes fork where the branches part (treeskel/stages/level_sets.py).",
    )
    level_width: float = Field(0.03, gt=0, le=1, description="With 'level_sets': width of a geodesic slice, m.")
    level_link: float = Field(
        0.015, gt=0, le=0.5,
        description="With 'level_sets': points further apart than this are not neighbours for the geodesic distance "
        "and the slice pieces, m (raised to three point spacings in sparser clouds).",
    )
    level_neighbours: int = Field(10, ge=2, le=64, description="With 'level_sets': neighbours linked per point.")
    level_min_points: int = Field(10, ge=1, le=10_000, description="With 'level_sets': smaller pieces join the nearest piece.")
    recentre: bool = Field(
        True,
        description="Move each branch node inside a chain to the centre of a robust circle fitted to its points across "
        "the local axis, so nodes sit on the axis where the bark is seen from one side or has holes "
        "(treeskel/stages/recentre.py); False: the cluster mean, the paper.",
    )
    recentre_span: float = Field(
        0.1, gt=0, le=1,
        description="With recentre: a node's local axis is the line through the chain nodes about this far up and down "
        "from it, m.",
    )
    recentre_min_coverage_deg: float = Field(
        90.0, ge=0, le=360,
        description="With recentre: a node moves only when its fitted circle's inliers cover at least this much of the "
        "circumference, degrees.",
    )
    halo_ratio: float = Field(
        1.5, ge=0, le=10,
        description="Major points whose mean distance to their halo_neighbours nearest wood points is over this times "
        "the median of their neighbours' own (a sparse halo: the photogrammetric fringe off thin wood, mostly in clouds "
        "without colour) build no node; they take the nearest skeleton point's label within graph.max_gap, else noise. "
        "0: every major point builds nodes (paper).",
    )
    halo_neighbours: int = Field(8, ge=2, le=64, description="Neighbours of the halo test.")
    minor_halo_ratio: float = Field(
        1.5, ge=0, le=10,
        description="On clouds whose colour the colour-noise forest did not read, minor-branch points whose mean "
        "distance to their halo_neighbours nearest wood points is over this times the median of their neighbours' own "
        "are noise: the fringe off twigs, which nothing else can tell from them without colour (no plane test: a "
        "twig's points lie along a line). Not on clouds sparser than graph.max_gap / 3 (median spacing of the wood), "
        "where twig points are as far apart as the fringe is off them. Relabelled after the graph is built, which it "
        "does not change. 32 synthetic "
        "trees without colour, full pipeline: noise filter OA 96.0 -> 97.0 %. 0: keep them minor (paper).",
    )
    halo_offset: float = Field(
        0.5, ge=0, le=10,
        description="A halo point must also lie off the plane of its halo_neighbours by more than this times its mean "
        "distance to them (bark at the edge of a hole is sparse too, but lies in its neighbours' surface); 0: no plane test.",
    )


class GraphParams(BaseModel):
    model_config = _FROZEN
    max_gap: float = Field(0.03, gt=0, le=1, description="Edges between clusters further apart than this are removed, m (paper: 30 mm).")
    edge_weight: Literal["min_distance", "centroid"] = Field(
        "centroid",
        description="Dijkstra weight: 'min_distance' between the clusters' points (paper) or the distance between "
        "cluster centres for clusters within max_gap (shortest paths then follow the branches).",
    )
    gap_weight: float = Field(
        4.0, ge=0, le=100,
        description="With 'centroid' weights, each edge also costs this times its squared gap between the clusters' "
        "points: clusters of one branch touch (gap about the point spacing), a 2-3 cm gap is mostly a jump to a "
        "neighbouring branch (1: gap and centre distance count alike; held-out trees: node match +0.7, edges +0.5 points).",
    )
    bridge_holes: bool = Field(
        True,
        description="Second pass attaching components still disconnected after Dijkstra across larger gaps (holes in "
        "the cloud, the paper's named weakness); False is the paper's behaviour.",
    )
    bridge_max_gap: float = Field(
        0.8, gt=0, le=5,
        description="Largest hole bridged, m. Full pipeline, nodes / edges / length-weighted / point OA, 0.5 -> 0.8 m: "
        "held-out synthetic trees 77.6 / 56.8 / 54.5 / 92.7 -> 78.4 / 58.7 / 55.8 / 93.8, development 78.2 / 55.0 / "
        "56.0 / 92.7 -> 78.5 / 55.5 / 56.3 / 94.0, check 74.7 / 54.3 / 53.9 / 91.5 -> 75.9 / 55.9 / 56.0 / 92.1 "
        "(1.0 and 1.3 m gain on the development and check trees too, less on the held-out ones).",
    )
    bridge_large_gap: float = Field(
        2.0, gt=0, le=20,
        description="A disconnected piece holding at least bridge_large_fraction of the points is linked across gaps up "
        "to this, m (a stem or scaffold base hidden behind foliage would otherwise lose the whole crown part).",
    )
    bridge_large_fraction: float = Field(0.02, gt=0, le=1, description="Share of the graph's points that makes a piece large.")
    hole_reach: float = Field(
        0.15, ge=0, le=1,
        description="A branch end the shortest paths reach the long way round (through a touch with another branch) "
        "while a node within this of it, between node centres, is reached by a route at least hole_min_detour and 4 "
        "times the gap shorter is linked to that node across the hole, weighted as a hole bridge, and the paths are "
        "taken again (treeskel.stages.hole_links; 0: no such links, the paper's behaviour), m. A hole at a fork cuts "
        "the arm off, which then hangs from the branch it touches and carries its points into that leading branch. "
        "24 synthetic trees (seeds 1000-1007, 500-507, 510-517), nodes / edges / length-weighted / point OA: full "
        "pipeline 84.07 / 71.99 / 70.08 / 94.46 -> 84.27 / 72.22 / 70.53 / 95.23 (three trees change: +9.4 and +10.7 "
        "OA points on two, -1.5 on one, where a second branch then hangs from the rejoined one), perfect "
        "pre-processing 91.75 / 81.03 / 80.63 / 96.28 -> 91.96 / 81.83 / 81.49 / 97.23 (two trees change, both "
        "gain); 40 more trees (seeds 6700-7017): no change. 0.25 m with hole_min_detour 0.5 m links two "
        "branches 17 cm apart on one of those 40 (-7.3 OA points on it).",
    )
    hole_min_detour: float = Field(
        1.0, ge=0, le=20,
        description="Shortest route saved by a link of hole_reach, m (with 0.5 the same on the 24 trees).",
    )
    bridge_direction_weight: float = Field(
        1.0, ge=0, le=10,
        description="How much a bridge across a hole is penalised for not following the direction of the branch it "
        "links (0: nearest link only).",
    )
    merge_small_leading: float = Field(
        0.15, ge=0, lt=1,
        description="A subtree on the trunk with fewer than this fraction of the points of a leading branch it touches "
        "is a piece of that branch and is merged into it (0 keeps every subtree, the paper's behaviour).",
    )
    tip_nodes: bool = Field(
        True, description="Give every branch end a node at the far end of its last cluster (False: cluster centres only, the paper)."
    )
    min_spur_length: float = Field(
        0.10, ge=0, le=2,
        description="Side spurs (leaf chains off a branch fork) shorter than this are folded into their fork, m: a "
        "node on the flank of a branch hanging off the path is a false fork (0: keep, the paper's behaviour; dev trees: "
        "0.10 for level-set nodes, 0.15 for k-means clusters).",
    )
    min_spur_support: float = Field(
        0.1, ge=0, le=10,
        description="Side spurs (leaf chains off a branch fork) carrying less than this share of the tree's typical "
        "points per metre of axis and per metre of diameter are folded into their fork: a few clusters of stray twig "
        "or fringe points strung off a branch, not a branch the scan saw (0: keep, the paper's behaviour). Development "
        "trees, full pipeline: 0.1 / 0.2 / 0.3 gain 1.3 / 1.9 / 1.7 points of edge matching; above 0.1 real branches in "
        "large holes go too (0.2: node matching -0.6, and -1.2 on held-out trees with perfect labels).",
    )
    refold_spurs: bool = Field(
        True,
        description="Measure side spurs against min_spur_length again once the forks are placed (where their arms meet, "
        "or on the parent's axis for k-means), which can leave a spur short, and fold those too (False: only where the slices put the fork). Nodes / "
        "edges / length-weighted over 40 synthetic test trees, perfect pre-processing 89.98 / 73.80 / 74.57 -> "
        "89.98 / 75.08 / 75.46, full pipeline 79.84 / 62.28 / 61.48 -> 79.65 / 63.11 / 62.06.",
    )
    fork_fit: bool = Field(
        True,
        description="Where forks go to the meeting of their arms' axes (level-set nodes), take each arm's axis from a "
        "cylinder fitted to the points of its nodes, where one fits (False: the principal line through the node "
        "centres, which sit off the axis where a slice cuts the bark obliquely or sees it from one side).",
    )
    min_spur_straightness: float = Field(
        0.6, ge=0, lt=1,
        description="Side spurs whose tip lies closer to their fork than this share of their path's length (and within "
        "15 cm of it) are folded into the fork: a chain that winds back on itself follows the bark round a hole or a "
        "fork's flank, not a branch (0: keep, the paper's behaviour). On the synthetic test trees with perfect "
        "pre-processing 1 in 557 spurs whose tip matched a reference tip wound so, against 46 of 169 whose tip matched "
        "none.",
    )
    min_spur_clearance: float = Field(
        0.05, ge=0, le=0.5,
        description="Side spurs none of whose nodes gets further than this outside the bark of the rest of the tree "
        "(the nearest other nodes' centres and radii) are folded into their fork: a strip of bark the slices split off "
        "a branch where a hole or a slanting cut broke its ring, strung along it, not a branch "
        "(treeskel.stages.spurs.fold_bark_spurs; 0: keep, the paper's behaviour), m. 40 synthetic trees, perfect "
        "pre-processing, at 0 / 3 / 5 / 8 / 12 cm: edges 79.68 / 81.01 / 81.70 / 82.38 / 81.61 %, nodes 92.13 / 91.95 / "
        "91.88 / 91.88 / 91.03 %: 8 cm scored higher, but at 12 cm real short branches go, so the default keeps a margin.",
    )
    min_tip_share: float = Field(
        0.5, ge=0, le=1,
        description="Nodes at the end of a leaf chain whose points are less than this share of the wood around them "
        "(their own major points plus the minor points within tip_share_radius) are cut back and their points become "
        "minor wood: a branch strung on along a shoot by patches the branch forest called major (0: keep, the paper's "
        "behaviour). Development and check trees, full pipeline: node matching +2.3, length-weighted edges +2.6 "
        "points; with perfect labels -0.4 nodes (a real tip with a shoot growing on from it).",
    )
    tip_share_radius: float = Field(0.015, gt=0, le=0.2, description="Minor points this close to a node's points count as wood around it, m.")
    max_tip_cut: float = Field(0.5, ge=0, le=5, description="A leaf chain is cut back at most this far, m.")
    min_side_confidence: float = Field(
        0.7, ge=0, le=1,
        description="Side branches (subtrees off a fork, other than the child carrying most points) whose points' mean "
        "major probability from the branch forest is under this share of the tree's typical one (the median over the "
        "branch points that build nodes) are cut and their points become minor wood: twigs and fringe the forest called "
        "major only just (treeskel.stages.unsure_branches; 0: keep, the paper's behaviour). Held-out synthetic trees, "
        "full pipeline: side branches off the true skeleton have a median confidence of 0.67, those on major wood 0.94, "
        "the typical one is 0.97-1.0; on real clouds the forest is less sure of everything (typical 0.51-0.95), hence "
        "the share. Not used with preprocessing that gives no probabilities (perfect labels).",
    )
    bark_tolerance: float = Field(
        0.008, ge=0, le=0.1,
        description="Points of a plain stretch of branch further than this (or 3 robust standard deviations of the "
        "bark about the fit, where larger) outside the circle fitted to their node's points across the branch stand off its bark: a "
        "photogrammetric fringe, or the base of a shoot. They lose the branch's label and become minor wood where minor "
        "wood touches them, else noise (treeskel.stages.bark_shell). Run on clouds the colour-noise forest did not "
        "filter (no usable colour) unless bark_with_colour; 0 keeps them (the paper's behaviour); m. The points still "
        "count in the node radii and the pruning. 64 synthetic trees, full pipeline, point OA: +0.48 on average, every "
        "one of the 32 without colour up; on with colour too, +0.11 on those (7 of 32 lower) and -0.12 with perfect "
        "labels.",
    )
    bark_with_colour: bool = Field(
        False, description="Look for points off the bark also on clouds whose colour the colour-noise forest read.",
    )
    tip_gap_reach: float = Field(
        0.25, ge=0, le=1,
        description="A branch end with minor wood seen ahead of it within this distance (in a narrow cone along its "
        "last 10 cm) stopped at a hole in the scan: the major wood tapers on into that thin wood somewhere in the "
        "unseen stretch, so the tip moves halfway across it (treeskel.stages.tip_gaps; 0: keep the tip at the last "
        "major point, the paper's behaviour), m.",
    )
    contact_tip_gap: float = Field(
        0.45, ge=0, le=1,
        description="Two branch tips this close (between their nodes), heading at each other, are one branch reached "
        "from both ends through a contact with another branch (a crossing); the piece hanging at the contact is turned "
        "round and hung from the other tip (treeskel.stages.contacts; 0: keep, the paper's behaviour), m. Tips whose "
        "points do not touch (a hole between them) count only when the crossing branch's part beyond the contact is "
        "found. On the pruning seed sets the split tips that touched lay 3 cm apart, those parted by a hole 7-14 cm; "
        "two tips of different branches heading for the crown's centre lay 13 cm apart. 0.15 -> 0.45 m (holes of a "
        "hole rate of 0.5 part split tips by up to 40 cm), full pipeline on 64 synthetic trees, nodes / edges / "
        "length-weighted / point OA: 84.86 / 73.09 / 71.84 / 94.63 -> 84.88 / 73.18 / 71.93 / 94.73 (0.3 m: "
        "84.88 / 73.22 / 71.94 / 94.70); the 20 real clouds and the pruning seed sets 2100-2111 unchanged. A crossing branch reached "
        "through the contact all the way to its base, so that no tip faces it there, is hung from the branch its end "
        "touches or heads for across a hole this wide, when its part beyond the contact is found.",
    )
    contact_max_deviation_deg: float = Field(
        45.0, ge=0, le=90, description="Largest angle between one tip's heading and the reverse of the other's, deg."
    )
    contact_opposite_cos: float = Field(
        0.8, ge=0, le=1,
        description="A branch leaving a junction within 12 cm with a cosine of at least this to the reverse of a piece "
        "marks the junction as a contact (the crossing branch goes on beyond what it touches; at a fork nothing leaves "
        "straight backward). On the pruning seed sets the pieces at a contact scored 0.84-0.99, those at a fork 0-0.55.",
    )


class GeometryParams(BaseModel):
    """Branch geometry on the graph (node radii, segments, trunk diameters); see :mod:`treeskel.geometry`."""

    model_config = _FROZEN
    axis_span: float = Field(0.06, gt=0, le=1, description="Graph distance each side of a node used for its branch axis, m (a few node spacings).")
    min_points: int = Field(8, ge=5, le=1000, description="Fewest points on a node for a radius fit.")
    min_coverage_deg: float = Field(
        100.0, ge=30, le=360,
        description="A circle fit whose inliers cover less of the circumference is replaced by the half-width fallback "
        "(circle-fit tests: radius error grows fast below ~100 deg of arc at mm noise).",
    )
    fit_tolerance: float = Field(0.002, gt=0, le=0.05, description="Inlier band of the circle fits, m (scanner/photogrammetry noise of 1-3 mm).")
    max_radius: float = Field(0.6, gt=0, le=5, description="Largest plausible branch or trunk radius, m.")
    max_fit_points: int = Field(400, ge=20, le=100000, description="Points per fit at most (fixed-seed subset), for speed.")
    smoothing: Literal["isotonic", "median", "none"] = Field(
        "isotonic", description="Along-segment smoothing: running median then non-increasing toward the tip, median only, or raw."
    )
    smoothing_window: int = Field(5, ge=1, le=51, description="Running-median window, nodes.")
    default_radius: float = Field(0.01, gt=0, le=1, description="Radius given to a node no fit reaches at all, m.")
    direction_span: float = Field(0.2, gt=0, le=5, description="Length over which a segment's initial direction (junction angle) is taken, m.")
    continuation_max_angle_deg: float = Field(
        45.0, ge=0, le=180, description="A fork's child deviating more than this from its parent never carries the parent's axis on."
    )
    crown_base_length: float = Field(
        0.5, ge=0, le=3,
        description="Forks this close to the stem, along the tree, still start leading branches (order 1), m: "
        "a meadow tree's scaffolds leave the top 30-50 cm of its stem, and the trunk slices often stop a "
        "little below the top (on the synthetic trees 0.1 m or more on one in ten, up to 0.5 m).",
    )
    into_crown_angle_deg: float = Field(
        120.0, ge=90, le=180, description="Radial angle from which a segment counts as pointing into the crown (30 deg past sideways)."
    )
    radial_min_offset: float = Field(0.1, ge=0, le=5, description="Junctions closer to the trunk axis than this get no radial angle, m.")
    radial_max_elevation_deg: float = Field(75.0, ge=0, le=90, description="Steeper segments get no radial angle (their horizontal part is noise).")
    trunk_half_slice: float = Field(0.1, gt=0, le=0.5, description="Half height of the trunk slab fitted at 0.5 m and 1.3 m, m (taller slabs see past more holes; the taper over it averages out).")
    trunk_fit_tolerance: float = Field(0.003, gt=0, le=0.05, description="Inlier band of the trunk circle fits, m.")


#: Rule names, in the order they are evaluated and reported.
PRUNING_RULES = ("water_sprout", "competing", "codominant", "inward", "crossing", "narrow_crotch", "crowded", "hanger")

#: Named rule profiles. Every value is documented in ``PruningParams``' field descriptions.
PRUNING_PROFILES: dict[str, dict[str, object]] = {
    # A meadow high-stem tree (Oeschberg-type crown: a stem of 1.6-1.8 m, a leader and 3-4 scaffolds):
    # scaffolds are meant to be thick, cuts are kept small, old trees are rejuvenated over years.
    "meadow_high_stem": dict(
        min_diameter=0.01, min_branch_length=0.15, min_slenderness=8.0, min_support=0.4, max_cut_diameter=0.10, collar_offset=0.03, season_cap_share=0.25,
        sprout_min_elevation_deg=78.0, sprout_min_rise_deg=10.0, sprout_max_ratio=0.6, sprout_min_order=2,
        competing_min_ratio=0.5, competing_min_order=2, competing_min_reach_share=0.5, competing_min_reach=1.0, codominant_min_ratio=0.8, codominant_min_order=2,
        inward_min_radial_angle_deg=135.0, inward_min_length=0.1, inward_min_order=2, inward_max_parent_elevation_deg=75.0, inward_min_approach=0.1,
        crossing_gap=0.03, crossing_min_path=0.5, crossing_path_ratio=4.0, crossing_min_order=2, crossing_min_convergence=0.03, crossing_through_gap=0.3,
        crotch_max_angle_deg=30.0, crotch_min_ratio=0.5, crotch_min_order=1,
        crowded_min_spacing=0.15, crowded_max_azimuth_diff_deg=60.0, crowded_min_ratio=0.3, crowded_min_order=2,
        hanger_max_elevation_deg=-30.0, hanger_min_length=0.1, hanger_min_order=2,
    ),
    # A central-leader (spindle / slender-spindle) tree: one dominant leader, every branch on it
    # well under half its diameter, smaller cuts, a lighter season.
    "central_leader": dict(
        min_diameter=0.01, min_branch_length=0.15, min_slenderness=8.0, min_support=0.4, max_cut_diameter=0.06, collar_offset=0.03, season_cap_share=0.20,
        sprout_min_elevation_deg=78.0, sprout_min_rise_deg=10.0, sprout_max_ratio=0.6, sprout_min_order=2,
        competing_min_ratio=0.5, competing_min_order=1, competing_min_reach_share=0.5, competing_min_reach=0.5, codominant_min_ratio=0.75, codominant_min_order=1,
        inward_min_radial_angle_deg=120.0, inward_min_length=0.1, inward_min_order=2, inward_max_parent_elevation_deg=75.0, inward_min_approach=0.1,
        crossing_gap=0.03, crossing_min_path=0.5, crossing_path_ratio=4.0, crossing_min_order=2, crossing_min_convergence=0.03, crossing_through_gap=0.3,
        crotch_max_angle_deg=35.0, crotch_min_ratio=0.5, crotch_min_order=1,
        crowded_min_spacing=0.2, crowded_max_azimuth_diff_deg=60.0, crowded_min_ratio=0.3, crowded_min_order=1,
        hanger_max_elevation_deg=-20.0, hanger_min_length=0.1, hanger_min_order=2,
    ),
}


def _pf(ge: float | None = None, le: float | None = None, doc: str = "") -> object:
    return Field(None, ge=ge, le=le, description=doc)


class PruningParams(BaseModel):
    """Pruning rules: a named profile plus per-job overrides of any of its values.

    Every field left out (or null) takes the profile's value; ``model_dump()`` shows the effective
    set. Sources: "Gilman" is E. F. Gilman, *An Illustrated Guide to Pruning* (3rd ed.) and ANSI
    A300 structural pruning; "Shigo" is A. L. Shigo's natural target pruning (cut outside the
    branch collar); the orchard values follow common extension guidance for apple (e.g. remove
    no more than a quarter of the crown per year, water sprouts on top of scaffolds, hangers).

    Examples
    --------
    >>> PruningParams().crossing_gap
    0.03
    >>> PruningParams(profile="central_leader", hanger_max_elevation_deg=-20).hanger_max_elevation_deg
    -20.0
    """

    model_config = _FROZEN
    profile: Literal["meadow_high_stem", "central_leader"] = Field(
        "meadow_high_stem", description="Named rule set; its values fill every field not given."
    )
    rules: tuple[Literal[PRUNING_RULES], ...] | None = Field(  # type: ignore[valid-type]
        None, description="Rules to run (default: all of them)."
    )
    weights: dict[str, float] | None = Field(
        None, description="Priority weight per rule (default: competing/codominant 3, crossing 2.5, inward/narrow_crotch 2, "
        "water_sprout/crowded 1.5, hanger 1: structural faults first, then light and rubbing, then fruit-wood tidying)."
    )
    min_diameter: float | None = _pf(0, 1, "Branches thinner at the cut are left alone, m (1 cm: below that the skeleton is unreliable and it is hand pruning).")
    min_branch_length: float | None = _pf(0, 10, "Side pieces reaching less far than this are not judged, m (a k-means cluster on the parent's bark or a stub, not a branch a pruner would cut).")
    min_slenderness: float | None = _pf(0, 100, "Laterals whose axis is shorter than this many base diameters are not judged (8: a piece only a few diameters long is a knob, a stub or the parent's own wood split off at a fork in the graph; its direction and crotch angle are not measurable).")
    min_support: float | None = _pf(0, 10, "Laterals whose first metre carries less than this share of the tree's typical points per metre of axis and per metre of diameter are not judged (0.4: a branch the scan saw carries about as many points for its size as the rest of the tree; a few k-means clusters strung across a gap, stray twigs or a bridged hole, carry a tenth to a third; 0 turns the check off; graphs without point counts, e.g. built by hand, are not checked).")
    max_cut_diameter: float | None = _pf(0, 2, "No cut wider than this is proposed, m (large wounds on apple heal badly and decay: about 10 cm on old meadow trees, less on intensive ones).")
    collar_offset: float | None = _pf(0, 0.3, "Cut this far outside the parent's bark, m (Shigo: just outside the branch collar, 1-3 cm).")
    season_cap_share: float | None = _pf(0, 1, "Largest share of the crown's wood volume removed in one season (extension guidance: a quarter; a fifth on intensive trees).")
    sprout_min_elevation_deg: float | None = _pf(-90, 90, "Water sprout: at least this steep over its first metre, deg (within 12 deg of vertical: sprouts shoot straight up, steep laterals are not sprouts; the elevation is measured within about 1 deg. At 75 deg, 11 of the 15 false sprout calls on 408 synthetic pruning trees were natural laterals at 75.1-76.2 deg, and every true one measured 80.9 deg or more).")
    sprout_min_rise_deg: float | None = _pf(0, 180, "Water sprout: at least this much steeper than its parent at the junction, deg (on an upright parent a vertical shoot may be its own fork; 10: sprouts also rise from steep scaffolds, and on the 168 pruning trees looked at 20 deg missed 4 of them and kept out 1 false candidate).")
    sprout_max_ratio: float | None = _pf(0, 2, "Water sprout: thinner than this share of the parent (thicker ones are competitors).")
    sprout_min_order: int | None = _pf(1, 20, "Water sprout: order at least this (2: on a scaffold, not on the stem).")
    competing_min_ratio: float | None = _pf(0, 2, "Competing: diameter over this share of the parent's at the junction (Gilman: under half is a well-attached branch).")
    competing_min_order: int | None = _pf(1, 20, "Competing: applied from this order (meadow trees keep thick scaffolds on the stem: 2; central leader: 1).")
    competing_min_reach_share: float | None = _pf(0, 10, "Competing and co-dominant: the branch reaches at least this share as far as the one carrying its parent on, or, at a fork where no arm carries it on, as the arm reaching furthest (a rival for the lead, not a stub beside it).")
    competing_min_reach: float | None = _pf(0, 20, "Competing and co-dominant: only branches reaching at least this far beyond their fork, m (structural wood that could take over the lead: 1 m on a meadow tree, 0.5 m on a spindle; a fork of two short shoots in the outer crown is fruit wood, and at their thin tips the measured diameter ratio is mostly noise).")
    codominant_min_ratio: float | None = _pf(0, 2, "Co-dominant fork: a side child at least this share of the continuing child's diameter (neither dominates); only side children of at least competing_min_ratio of their parent's diameter qualify.")
    codominant_min_order: int | None = _pf(1, 20, "Co-dominant fork: applied from this order.")
    inward_min_radial_angle_deg: float | None = _pf(90, 180, "Inward: radial angle at least this, deg (180 points straight at the trunk; 135 tolerates branches along the crown surface).")
    inward_min_length: float | None = _pf(0, 10, "Inward: only branches at least this long, m (shorter major pieces are fork artefacts; fruit spurs are not in the skeleton).")
    inward_max_parent_elevation_deg: float | None = _pf(-90, 90, "Inward: only off parents no steeper than this, deg (within 15 deg of vertical a parent is an upright leader, and its branches grow away from it whatever their heading).")
    inward_min_order: int | None = _pf(1, 20, "Inward: applied from this order (scaffolds start at the axis).")
    inward_min_approach: float | None = _pf(0, 5, "Inward: only branches coming at least this much closer to the trunk axis over their first metre, horizontally, m (0.1: near the axis a heading toward it says little, as the axis is extrapolated from the stem up into the crown, and a branch passing beside it comes little closer; on the 96 pruning trees looked at, the 6 false inward candidates off a leader 11-28 cm from the axis came at most 7 cm closer, every true one at least 19 cm; 0 turns the check off).")
    crossing_gap: float | None = _pf(0, 1, "Crossing: centre lines closer than the two radii plus this gap, m (touching within a season or two of growth and wind sway).")
    crossing_min_path: float | None = _pf(0, 20, "Crossing: only pairs at least this far apart along the tree, m (neighbours at a fork are not crossing).")
    crossing_path_ratio: float | None = _pf(1, 100, "Crossing: path distance over this multiple of the spatial distance (near in space, far along the tree).")
    crossing_min_order: int | None = _pf(1, 20, "Crossing: the branch removed is at least of this order (2: two rubbing scaffolds are thinned, not removed).")
    crossing_min_convergence: float | None = _pf(0, 1, "Crossing: halfway back along the tree to their common fork, the two branches were at least this much further apart than at the contact, m (0.03: they came together; the arms of a narrow fork, close from the fork on, are the narrow-crotch rule's business; 0 turns the check off). On the pruning seed sets it took 4 false candidates of 157 and no true one.")
    crossing_through_gap: float | None = _pf(0, 2, "Crossing seen through a contact: a lateral whose tip aims at a piece hanging from another branch at most this far away, the piece going on in the tip's direction, crosses that branch, m (the graph reaches a crossing branch's far part through the contact and splits it there, so the two never look close and far along the tree; 0.3: the split leaves 5-25 cm between the two parts; 0 turns it off).")
    crotch_max_angle_deg: float | None = _pf(0, 90, "Narrow crotch: junction angle under this, deg (included bark, weak unions below ~30-35 deg; Gilman).")
    crotch_min_ratio: float | None = _pf(0, 2, "Narrow crotch: only branches at least this share of the parent (Gilman: under half the parent's diameter a branch forms a collar and is well attached whatever its angle).")
    crotch_min_order: int | None = _pf(1, 20, "Narrow crotch: applied from this order.")
    crowded_min_spacing: float | None = _pf(0, 5, "Crowded: side branches closer than this along the parent, m (scaffold and lateral spacing of 15-20 cm).")
    crowded_max_azimuth_diff_deg: float | None = _pf(0, 180, "Crowded: only neighbours growing to the same side, within this azimuth difference, deg.")
    crowded_min_ratio: float | None = _pf(0, 2, "Crowded: only branches at least this share of the parent.")
    crowded_min_order: int | None = _pf(1, 20, "Crowded: applied from this order (meadow: 2, choosing scaffolds is formative pruning of a young tree; central leader: 1, whorls on the leader).")
    hanger_max_elevation_deg: float | None = _pf(-90, 90, "Hanger: pointing down steeper than this, deg (negative: below the horizontal).")
    hanger_min_length: float | None = _pf(0, 10, "Hanger: only branches at least this long, m (shorter major pieces are fork artefacts).")
    hanger_min_order: int | None = _pf(1, 20, "Hanger: applied from this order.")

    @model_validator(mode="before")
    @classmethod
    def _fill_from_profile(cls, data: object) -> object:
        if not isinstance(data, dict):
            return data
        data = dict(data)
        name = data.get("profile") or "meadow_high_stem"
        if name not in PRUNING_PROFILES:
            raise ValueError(f"unknown pruning profile {name!r}; known: {', '.join(PRUNING_PROFILES)}")
        for key, value in PRUNING_PROFILES[name].items():
            if data.get(key) is None:
                data[key] = value
        if data.get("rules") is None:
            data["rules"] = PRUNING_RULES
        weights = dict(_DEFAULT_WEIGHTS)
        unknown = set(data.get("weights") or {}) - set(PRUNING_RULES)
        if unknown:
            raise ValueError(f"weights for unknown rules: {', '.join(sorted(unknown))}")
        weights.update(data.get("weights") or {})
        if any(w < 0 for w in weights.values()):
            raise ValueError("rule weights must be >= 0")
        data["weights"] = weights
        return data


_DEFAULT_WEIGHTS = {
    "competing": 3.0, "codominant": 3.0, "crossing": 2.5, "inward": 2.0, "narrow_crotch": 2.0,
    "water_sprout": 1.5, "crowded": 1.5, "hanger": 1.0,
}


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
    cylinder: CylinderParams = Field(default_factory=CylinderParams)
    trunk: TrunkParams = Field(default_factory=TrunkParams)
    nodes: NodeParams = Field(default_factory=NodeParams)
    graph: GraphParams = Field(default_factory=GraphParams)
    geometry: GeometryParams = Field(default_factory=GeometryParams)
    pruning: PruningParams = Field(default_factory=PruningParams)

    @classmethod
    def paper(cls) -> PipelineParams:
        """The method paper's behaviour of stages 7-10: k-means nodes, min-distance Dijkstra, none of the
        improvements (crown-base detection, halo exclusion, contraction, cluster splitting, hole bridging,
        node refinement).

        Examples
        --------
        >>> PipelineParams.paper().nodes.method, PipelineParams.paper().graph.bridge_holes
        ('kmeans', False)
        """
        return cls.model_validate(PAPER_BEHAVIOUR)


PAPER_BEHAVIOUR = {
    "trunk": {"crown_ring_width": 0, "refine_nodes": False, "junction_fit": False, "junction_tangent": False, "label_margin": 0,
              "top_label_margin": None},
    "nodes": {"method": "kmeans", "split_disconnected": False, "contract_radius": 0, "chunk_points": 0, "halo_ratio": 0, "minor_halo_ratio": 0,
              "recentre": False},
    "graph": {"edge_weight": "min_distance", "bridge_holes": False, "merge_small_leading": 0, "tip_nodes": False,
              "min_spur_length": 0, "min_spur_support": 0, "min_spur_straightness": 0, "min_spur_clearance": 0, "refold_spurs": False, "fork_fit": False,
              "min_tip_share": 0, "min_side_confidence": 0, "contact_tip_gap": 0, "hole_reach": 0,
              "tip_gap_reach": 0, "bark_tolerance": 0},
}
