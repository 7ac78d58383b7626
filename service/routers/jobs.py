"""``/v1/jobs``: create (from a stored cloud, or with the file in the same request), poll, list, cancel."""

from __future__ import annotations

import json
import logging
import time
from typing import Annotated, Any

from fastapi import APIRouter, Header, Query, Request, Response
from pydantic import ValidationError
from starlette.concurrency import run_in_threadpool

from service.deps import ApiKeyDep, Services, ServicesDep, base_url
from service.models import JobCreate, JobList, JobOut, job_out
from service.problems import Problem, problem_responses
from service.routers.clouds import FilenameQuery, FormatQuery, receive_upload
from treeskel.params import PipelineParams

router = APIRouter(prefix="/v1/jobs", tags=["jobs"])
log = logging.getLogger("treeskel.service")

JOB_BODY = {
    "required": True,
    "content": {
        "application/json": {"schema": {"$ref": "#/components/schemas/JobCreate"}},
        "multipart/form-data": {"schema": {
            "type": "object", "required": ["file"],
            "properties": {"file": {"type": "string", "format": "binary"},
                           "params": {"type": "string", "description": "PipelineParams as JSON text"},
                           "format": {"type": "string", "enum": ["ply", "las", "laz"]}}}},
        "application/octet-stream": {"schema": {"type": "string", "format": "binary"}},
    },
}
IdempotencyHeader = Annotated[str | None, Header(alias="Idempotency-Key", max_length=255,
                                                 description="Retrying with the same key returns the same job.")]


def _validate_params(raw: Any) -> dict[str, Any]:
    try:
        if isinstance(raw, str):
            raw = json.loads(raw) if raw.strip() else {}
        return PipelineParams.model_validate(raw).model_dump(mode="json")
    except json.JSONDecodeError as err:
        raise Problem(422, "validation-error", "The request is not valid", f"params: not JSON ({err})") from None
    except ValidationError as err:
        errors = [{"loc": ["params", *map(str, e["loc"])], "msg": e["msg"], "type": e["type"]} for e in err.errors()]
        first = errors[0]
        raise Problem(422, "validation-error", "The request is not valid", f"{'.'.join(first['loc'])}: {first['msg']}",
                      errors=errors) from None


async def _read_job_request(request: Request, services: Services, owner: str, filename: str | None,
                            fmt: str | None) -> tuple[dict[str, Any], dict[str, Any]]:
    """The cloud and validated parameters of a job request, storing the cloud first if it came along."""
    ctype = request.headers.get("content-type", "").split(";")[0].strip()
    if ctype == "application/json":
        try:
            body = JobCreate.model_validate_json(await request.body())
        except ValidationError as err:
            errors = [{"loc": ["body", *map(str, e["loc"])], "msg": e["msg"], "type": e["type"]} for e in err.errors()]
            raise Problem(422, "validation-error", "The request is not valid",
                          f"{'.'.join(errors[0]['loc'])}: {errors[0]['msg']}", errors=errors) from None
        params = _validate_params(body.params)
        cloud = await run_in_threadpool(services.clouds.get_owned, body.cloud_id, owner)
        if cloud is None:
            raise Problem(404, "not-found", "Not Found", f"no cloud {body.cloud_id}")
        return cloud, params
    # The curl path: the file in this request (multipart with an optional 'params' field, or a raw body
    # with ?params=...). Parameters are checked before the upload is streamed when they came in the URL.
    query_params = request.query_params.get("params")
    params = _validate_params(query_params) if query_params is not None else None
    staged, fields = await receive_upload(request, services, filename)
    if params is None:
        try:
            params = _validate_params(fields.get("params", "{}"))
        except Problem:
            staged.path.unlink(missing_ok=True)
            raise
    cloud, _ = await services.clouds.accept_async(staged, owner, fmt or fields.get("format"))
    return cloud, params


@router.post("", status_code=202, response_model=JobOut, openapi_extra={"requestBody": JOB_BODY},
             responses={200: {"description": "The job exists already (same Idempotency-Key, or same cloud and parameters) and has finished",
                              "model": JobOut},
                        **problem_responses(400, 401, 404, 413, 415, 422, 429, 503)})
async def create_job(request: Request, response: Response, services: ServicesDep, key: ApiKeyDep,
                     idempotency_key: IdempotencyHeader = None, filename: FilenameQuery = None,
                     format: FormatQuery = None,
                     params: Annotated[str | None, Query(description="PipelineParams as JSON (when the file is the raw body).")] = None,
                     ) -> JobOut:
    """Queue a skeleton job. Answers 202 with ``Location``; poll that URL until the state is final."""
    cloud, job_params = await _read_job_request(request, services, key.name, filename, format)
    limit = key.max_jobs_in_flight or services.settings.max_jobs_in_flight
    outcome, job_id = await run_in_threadpool(services.jobs.create, key.name, cloud, job_params,
                                              limit=limit, idempotency_key=idempotency_key)
    if outcome == "busy":
        wait = str(services.settings.retry_after_seconds)
        raise Problem(429, "too-many-jobs", "Too many jobs in flight",
                      f"this key has {limit} jobs queued or running; retry when one has finished",
                      headers={"Retry-After": wait})
    if outcome == "conflict":
        raise Problem(422, "idempotency-key-reused", "Idempotency-Key reused",
                      "this Idempotency-Key was used for a request with another cloud or other parameters")
    if outcome == "created":
        try:
            await run_in_threadpool(services.queue.send, job_id)
        except Exception as err:
            log.exception("could not queue job %s", job_id)
            problem = {"type": "https://treeskel.dev/problems/queue-unavailable", "title": "The job could not be queued",
                       "status": 503, "detail": str(err)}
            await run_in_threadpool(services.jobs.transition, job_id, ("queued",), "failed", problem=problem,
                                    finished_at=time.time())
            raise Problem(503, "queue-unavailable", "The job could not be queued", "the broker is unreachable; retry later",
                          headers={"Retry-After": "10"}) from None
    rec = await run_in_threadpool(services.jobs.get, job_id)
    base = base_url(request, services)
    response.headers["Location"] = f"{base}/v1/jobs/{job_id}"
    response.headers["Treeskel-Job-Outcome"] = outcome
    response.status_code = 202 if rec["state"] in ("queued", "running") else 200
    return job_out(rec, base)


@router.get("", response_model=JobList, responses=problem_responses(401, 422))
def list_jobs(request: Request, services: ServicesDep, key: ApiKeyDep,
              offset: Annotated[int, Query(ge=0, le=10**9)] = 0,
              limit: Annotated[int, Query(ge=1, le=100)] = 20) -> JobList:
    """The caller's jobs, newest first."""
    recs, total = services.jobs.list(key.name, offset=offset, limit=limit)
    base = base_url(request, services)
    nxt = f"{base}/v1/jobs?offset={offset + limit}&limit={limit}" if offset + limit < total else None
    return JobList(items=[job_out(r, base) for r in recs], total=total, offset=offset, limit=limit, next=nxt)


@router.get("/{job_id}", response_model=JobOut, responses=problem_responses(401, 404))
def get_job(job_id: str, request: Request, services: ServicesDep, key: ApiKeyDep) -> JobOut:
    rec = services.jobs.get_owned(job_id, key.name)
    if rec is None:
        raise Problem(404, "not-found", "Not Found", f"no job {job_id}")
    return job_out(rec, base_url(request, services))


@router.delete("/{job_id}", status_code=204, responses=problem_responses(401, 404))
def delete_job(job_id: str, services: ServicesDep, key: ApiKeyDep) -> Response:
    """Cancel a queued or running job and delete its data; a finished job is deleted.

    A job that was in flight stays visible as ``cancelled`` (so pollers learn what happened); deleting it
    again removes the record.
    """
    rec = services.jobs.get_owned(job_id, key.name)
    if rec is None:
        raise Problem(404, "not-found", "Not Found", f"no job {job_id}")
    if not services.jobs.cancel(rec):
        services.jobs.delete(rec)
    services.storage.delete_prefix(f"results/{job_id}")
    return Response(status_code=204)
