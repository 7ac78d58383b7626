"""Parameters of the synthetic tree generator.

Every ``None`` field is drawn from the seed when the tree is made; the drawn values are written to
``truth.json`` (``resolved``), so a tree can be re-made exactly from its truth file.

Examples
--------
>>> p = SynthParams(seed=3, n_points=50_000)
>>> p.hole_rate
0.15
>>> SynthParams(seed=1, n_points=5)
Traceback (most recent call last):
...
pydantic_core._pydantic_core.ValidationError: 1 validation error for SynthParams
...
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, model_validator

UTM_OFFSET = (512345.0, 5401234.0, 310.0)


class SynthParams(BaseModel):
    """What the generator makes: size, structure, acquisition defects and scene placement."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    seed: int = Field(0, ge=0, le=2**63 - 1, description="Seed of the numpy Generator; same seed, same tree.")
    n_points: int = Field(
        200_000, ge=10_000, le=10_000_000, description="Total points of the cloud (hit within a few %)."
    )
    clear_stem: float | None = Field(
        None, ge=1.4, le=2.0, description="Height of the lowest leading branch, m; None: drawn."
    )
    n_leading: int | None = Field(None, ge=3, le=6, description="Leading (scaffold) branches; None: drawn from 3-6.")
    central_leader: bool | None = Field(
        None, description="Pyramid crown: the last leading branch is a near-vertical leader; None: drawn (35 %)."
    )
    trunk_radius: float | None = Field(
        None, ge=0.07, le=0.16, description="Trunk radius at 1 m, m; None: drawn from 8-14 cm."
    )
    pipe_exponent: float = Field(
        2.3, ge=2.0, le=3.0, description="Pipe model r_parent^a = sum r_child^a at every fork."
    )
    tilt_deg: float | None = Field(
        None, ge=0, le=10, description="Tilt of the whole scene, degrees; None: drawn from 1-6."
    )
    rotation_deg: float | None = Field(None, ge=0, lt=360, description="Rotation about z, degrees; None: drawn.")
    offset: tuple[float, float, float] = Field(
        (0.0, 0.0, 0.0), description="Added to every coordinate (e.g. UTM-like)."
    )
    hole_rate: float = Field(
        0.15, ge=0, le=0.5, description="Share of the tree surface lost in contiguous occlusion holes."
    )
    density_variation: float = Field(
        0.3, ge=0, le=1, description="Smooth density changes over the tree and fewer points high up (0: uniform)."
    )
    noise_sigma: float = Field(
        0.0015, ge=0, le=0.01, description="Gaussian noise on surface points, m (photogrammetric mm noise)."
    )
    fringe_rate: float = Field(
        0.03, ge=0, le=0.2, description="Share of points that are sky-coloured fringe near thin branches."
    )
    outlier_rate: float = Field(0.002, ge=0, le=0.05, description="Share of points that are far outliers.")
    colour: bool = Field(True, description="Give the cloud RGB (bark, grass, sky fringe).")
    ground: bool = Field(True, description="Add a meadow ground disc with grass tufts.")
    ground_share: float = Field(0.25, ge=0, le=0.8, description="Share of points on the ground when ground is on.")
    defects: bool = Field(
        True, description="Plant pruning defects (water sprout, competing, inward, crossing, hanger)."
    )
    n_defects: int | None = Field(None, ge=0, le=8, description="Planted defects; None: drawn from 2-5.")

    @model_validator(mode="after")
    def _tree_keeps_points(self) -> SynthParams:
        other = self.fringe_rate + self.outlier_rate + (self.ground_share if self.ground else 0.0)
        if other > 0.85:
            raise ValueError(
                f"ground_share + fringe_rate + outlier_rate is {other:.2f}: at most 0.85, the tree needs points too"
            )
        return self
