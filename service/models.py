"""Request and response bodies of the API (the result files themselves are the library's schema models)."""

from __future__ import annotations

import json
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field

JobState = Literal["queued", "running", "succeeded", "failed", "cancelled"]


class Bounds(BaseModel):
    min: tuple[float, float, float]
    max: tuple[float, float, float]


class CloudOut(BaseModel):
    id: str
    sha256: str = Field(description="SHA-256 of the uploaded bytes; the same bytes from the same key are stored once.")
    format: Literal["ply", "las", "laz"]
    size_bytes: int
    n_points: int = Field(description="Point count the file's header declares (checked against the file size).")
    bounds: Bounds = Field(description="Coordinate bounds in the file's units.")
    filename: str | None = None
    created_at: float = Field(description="Unix time.")


class JobCreate(BaseModel):
    model_config = ConfigDict(extra="forbid")

    cloud_id: str = Field(min_length=1, max_length=64)
    params: dict[str, Any] = Field(default_factory=dict, description="treeskel PipelineParams; omitted fields take the paper's defaults.")


class JobLinks(BaseModel):
    self: str
    graph: str
    labels: str
    pruning: str
    result: str


class JobOut(BaseModel):
    id: str
    state: JobState
    stage: str | None = Field(None, description="The pipeline stage running now.")
    progress: float = Field(ge=0, le=1, description="0-1 within the whole run.")
    cloud_id: str
    n_points: int
    params: dict[str, Any]
    created_at: float
    started_at: float | None = None
    finished_at: float | None = None
    deliveries: int = Field(description="How many times a worker took the job (more than 1 after a worker was lost).")
    problem: dict[str, Any] | None = Field(None, description="Why the job failed, as an RFC 9457 problem object.")
    links: JobLinks


class JobList(BaseModel):
    items: list[JobOut]
    total: int
    offset: int
    limit: int
    next: str | None = Field(None, description="URL of the next page, if any.")


class Health(BaseModel):
    status: Literal["ok", "unavailable"]
    checks: dict[str, Any] = Field(default_factory=dict)


class UploadOut(BaseModel):
    id: str
    offset: int
    length: int
    expires_at: float
    cloud: CloudOut | None = Field(None, description="The cloud, once the upload is complete and accepted.")


def job_out(rec: dict[str, str], base: str) -> JobOut:
    def num(key: str) -> float | None:
        value = rec.get(key)
        return float(value) if value else None

    self_url = f"{base}/v1/jobs/{rec['id']}"
    return JobOut(
        id=rec["id"], state=rec["state"], stage=rec.get("stage") or None, progress=float(rec.get("progress") or 0),
        cloud_id=rec["cloud_id"], n_points=int(rec.get("n_points") or 0), params=json.loads(rec["params"]),
        created_at=float(rec["created_at"]), started_at=num("started_at"), finished_at=num("finished_at"),
        deliveries=int(rec.get("deliveries") or 0), problem=json.loads(rec["problem"]) if rec.get("problem") else None,
        links=JobLinks(self=self_url, graph=self_url + "/graph", labels=self_url + "/labels",
                       pruning=self_url + "/pruning", result=self_url + "/result"),
    )
