"""``result.json``: what a pipeline run did, with what, and how long it took."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field


class ModelInfo(BaseModel):
    """A classifier the run used."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(description="Role of the model: ground, colour_noise, branches or branch_context.")
    version: str = Field(description="Model version string, e.g. '1-synth-20'.")
    sha256: str = Field(description="Hash of the model file.")
    source: str = Field(description="Where it came from: 'default' or the path it was loaded from.")


class StageTiming(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    stage: str
    seconds: float = Field(ge=0)
    peak_rss_bytes: int = Field(default=0, ge=0, description="Process peak resident memory after the stage.")


class RunReport(BaseModel):
    """Everything about one run except the graph and the labels."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    treeskel_version: str
    parameters: dict[str, Any] = Field(description="The full parameter set, defaults included.")
    models: list[ModelInfo] = Field(default_factory=list)
    n_input_points: int = Field(ge=0)
    counts: dict[str, int] = Field(default_factory=dict, description="Points per label name and other counts.")
    warnings: list[str] = Field(default_factory=list)
    timings: list[StageTiming] = Field(default_factory=list)
    total_seconds: float = Field(default=0.0, ge=0)
    peak_memory_bytes: int = Field(default=0, ge=0)
