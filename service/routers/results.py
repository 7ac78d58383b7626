"""``/v1/jobs/{id}/graph|labels|pruning|result|preview|scene``: a succeeded job's files, immutable, with ETags."""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Annotated

import numpy as np
from fastapi import APIRouter, Query, Request, Response
from fastapi.responses import FileResponse, StreamingResponse

from service.deps import ApiKeyDep, Services, ServicesDep
from service.problems import Problem, problem_responses
from treeskel.schema import PruningReport, RunReport, TreeGraph

router = APIRouter(prefix="/v1/jobs/{job_id}", tags=["results"])

CACHE = "private, max-age=31536000, immutable"
LABEL_TYPES = {"json": "application/json", "npy": "application/x-npy", "las": "application/vnd.las",
               "laz": "application/vnd.laszip", "ply": "application/x-ply"}
LABEL_FILES = {"npy": "labels.npy", "las": "labels.las", "laz": "labels.laz", "ply": "labels.ply"}


def _succeeded(job_id: str, services: Services, owner: str) -> dict[str, str]:
    rec = services.jobs.get_owned(job_id, owner)
    if rec is None:
        raise Problem(404, "not-found", "Not Found", f"no job {job_id}")
    if rec["state"] != "succeeded":
        raise Problem(409, "result-not-ready", "The job has no result", f"the job is {rec['state']}",
                      state=rec["state"], **({"headers": {"Retry-After": "2"}} if rec["state"] in ("queued", "running") else {}))
    return rec


def _etag(rec: dict[str, str], name: str) -> str:
    tags = json.loads(rec.get("etags") or "{}")
    return f'"{tags.get(name) or rec["id"] + "-" + name}"'


def _not_modified(request: Request, etag: str) -> bool:
    match = request.headers.get("if-none-match")
    return bool(match) and (match.strip() == "*" or etag in [m.strip() for m in match.split(",")])


def _file(request: Request, services: Services, rec: dict[str, str], name: str, media_type: str,
          download: str | None = None) -> Response:
    etag = _etag(rec, name)
    headers = {"ETag": etag, "Cache-Control": CACHE}
    if _not_modified(request, etag):
        return Response(status_code=304, headers=headers)
    key = f"results/{rec['id']}/{name}"
    if not services.storage.exists(key):
        raise Problem(404, "not-found", "Not Found", f"the job has no {name}")
    if download:
        headers["Content-Disposition"] = f'attachment; filename="{download}"'
    path = services.storage.local_path(key)
    if path is not None:
        return FileResponse(path, media_type=media_type, headers=headers)
    return StreamingResponse(services.storage.open(key), media_type=media_type, headers=headers)


@router.get("/graph", response_model=TreeGraph, responses={304: {"description": "Not Modified"}, **problem_responses(401, 404, 409)})
def get_graph(job_id: str, request: Request, services: ServicesDep, key: ApiKeyDep) -> Response:
    """``graph.json``: the skeleton as a rooted tree in the input's coordinates."""
    return _file(request, services, _succeeded(job_id, services, key.name), "graph.json", "application/json")


@router.get("/result", response_model=RunReport, responses={304: {"description": "Not Modified"}, **problem_responses(401, 404, 409)})
def get_result(job_id: str, request: Request, services: ServicesDep, key: ApiKeyDep) -> Response:
    """``result.json``: parameters, model versions, counts, warnings, timings per stage, peak memory."""
    return _file(request, services, _succeeded(job_id, services, key.name), "result.json", "application/json")


@router.get("/pruning", response_model=PruningReport, responses={304: {"description": "Not Modified"}, **problem_responses(401, 404, 409)})
def get_pruning(job_id: str, request: Request, services: ServicesDep, key: ApiKeyDep) -> Response:
    """``pruning.json``: pruning candidates with the cut, what it removes, the rules that fired and a priority."""
    return _file(request, services, _succeeded(job_id, services, key.name), "pruning.json", "application/json")


@router.get("/preview", response_class=Response,
            responses={200: {"description": "Three views (front, side, top): points coloured by label, the skeleton, pruning cuts",
                             "content": {"image/png": {"schema": {"type": "string", "format": "binary"}}}},
                       304: {"description": "Not Modified"}, **problem_responses(401, 404, 409)})
def get_preview(job_id: str, request: Request, services: ServicesDep, key: ApiKeyDep) -> Response:
    """``preview.png``: a picture of the result for a quick look."""
    return _file(request, services, _succeeded(job_id, services, key.name), "preview.png", "image/png")


@router.get("/scene", response_class=Response,
            responses={200: {"description": "glTF 2.0 binary: skeleton lines, points coloured by label with a _BRANCH_ID attribute, cut markers",
                             "content": {"model/gltf-binary": {"schema": {"type": "string", "format": "binary"}}}},
                       304: {"description": "Not Modified"}, **problem_responses(401, 404, 409)})
def get_scene(job_id: str, request: Request, services: ServicesDep, key: ApiKeyDep) -> Response:
    """``scene.glb``: the result as a 3D scene a three.js front end loads with its stock GLTFLoader."""
    return _file(request, services, _succeeded(job_id, services, key.name), "scene.glb", "model/gltf-binary",
                 download=f"{job_id}-scene.glb")


def _negotiate(request: Request, fmt: str | None) -> str:
    if fmt:
        return fmt
    accept = request.headers.get("accept", "*/*")
    for part in accept.split(","):
        media = part.split(";")[0].strip().lower()
        if media in ("*/*", "application/*", "application/json", ""):
            return "json"
        for name, media_type in LABEL_TYPES.items():
            if media == media_type:
                return name
        if media == "application/octet-stream":
            return "npy"
    raise Problem(406, "not-acceptable", "Not Acceptable",
                  f"labels are available as {', '.join(LABEL_TYPES.values())} (or ?format={'|'.join(LABEL_TYPES)})")


def _labels_json(path) -> Iterator[bytes]:
    labels = np.load(path, mmap_mode="r")
    yield b'{"n_points": %d, "labels": [' % len(labels)
    for start in range(0, len(labels), 1 << 18):
        chunk = ",".join(map(str, np.asarray(labels[start:start + (1 << 18)]).tolist()))
        yield (b"," if start else b"") + chunk.encode()
    yield b"]}"


@router.get("/labels", responses={200: {"description": "One label code per input point, in input order",
                                        "content": {"application/json": {"schema": {"$ref": "#/components/schemas/LabelsJson"}},
                                                    **{t: {"schema": {"type": "string", "format": "binary"}} for n, t in LABEL_TYPES.items() if n != "json"}}},
                                  304: {"description": "Not Modified"}, **problem_responses(401, 404, 406, 409)})
def get_labels(job_id: str, request: Request, services: ServicesDep, key: ApiKeyDep,
               format: Annotated[str | None, Query(pattern="^(json|npy|las|laz|ply)$", description="Overrides Accept.")] = None,
               ) -> Response:
    """Point labels: JSON, ``.npy``, or the input cloud as LAS/LAZ/PLY with a ``label`` field."""
    fmt = _negotiate(request, format)
    rec = _succeeded(job_id, services, key.name)
    if fmt != "json":
        return _file(request, services, rec, LABEL_FILES[fmt], LABEL_TYPES[fmt], download=f"{job_id}-{LABEL_FILES[fmt]}")
    etag = _etag(rec, "labels.npy").rstrip('"') + '-json"'
    headers = {"ETag": etag, "Cache-Control": CACHE}
    if _not_modified(request, etag):
        return Response(status_code=304, headers=headers)
    with services.storage.local_copy(f"results/{job_id}/labels.npy") as path:
        return StreamingResponse(_labels_json(path), media_type="application/json", headers=headers)
