"""``/v1/clouds``: upload a cloud in one request (raw body or multipart), read or delete it."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Request, Response

from service.clouds import Staged, receive_multipart, receive_raw, too_large
from service.deps import ApiKeyDep, Services, ServicesDep, base_url
from service.models import CloudOut
from service.problems import Problem, problem_responses

router = APIRouter(prefix="/v1/clouds", tags=["clouds"])

UPLOAD_BODY = {
    "required": True,
    "content": {
        "application/octet-stream": {"schema": {"type": "string", "format": "binary"}},
        "multipart/form-data": {"schema": {
            "type": "object", "required": ["file"],
            "properties": {"file": {"type": "string", "format": "binary"},
                           "format": {"type": "string", "enum": ["ply", "las", "laz"]}}}},
    },
}
FilenameQuery = Annotated[str | None, Query(max_length=255, description="Original file name (its extension names the format).")]
FormatQuery = Annotated[str | None, Query(pattern="^(ply|las|laz)$", description="Cloud format, when the name does not tell.")]


async def receive_upload(request: Request, services: Services, filename: str | None) -> tuple[Staged, dict[str, str]]:
    """Stream the request's cloud to staging: a raw body or the ``file`` part of a multipart body."""
    limit = services.settings.max_upload_bytes
    length = request.headers.get("content-length")
    if length and length.isdigit() and int(length) > limit + (1 << 20):
        raise too_large(limit)
    ctype = request.headers.get("content-type", "application/octet-stream")
    if ctype.startswith("multipart/form-data"):
        staged, fields = await receive_multipart(request.stream(), ctype, services.storage, limit)
        staged.filename = filename or staged.filename or fields.get("filename")
        return staged, fields
    if ctype.split(";")[0].strip() not in ("application/octet-stream", "application/vnd.las", "application/vnd.laszip",
                                           "application/ply", "text/plain"):
        raise Problem(415, "unsupported-media-type", "Unsupported Media Type",
                      "send the cloud as application/octet-stream or multipart/form-data")
    staged = await receive_raw(request.stream(), services.storage, limit)
    staged.filename = filename or _disposition_filename(request.headers.get("content-disposition"))
    return staged, {}


def _disposition_filename(value: str | None) -> str | None:
    if not value or "filename=" not in value:
        return None
    return value.split("filename=", 1)[1].split(";")[0].strip().strip('"') or None


@router.post("", status_code=201, response_model=CloudOut, openapi_extra={"requestBody": UPLOAD_BODY},
             responses={200: {"description": "The same bytes were uploaded before by this key", "model": CloudOut},
                        **problem_responses(400, 401, 413, 415, 422)})
async def upload_cloud(request: Request, response: Response, services: ServicesDep, key: ApiKeyDep,
                       filename: FilenameQuery = None, format: FormatQuery = None) -> CloudOut:
    """Upload a PLY, LAS or LAZ cloud; it is streamed to storage while hashed and its header is validated."""
    staged, fields = await receive_upload(request, services, filename)
    cloud, created = await services.clouds.accept_async(staged, key.name, format or fields.get("format"))
    response.status_code = 201 if created else 200
    response.headers["Location"] = f"{base_url(request, services)}/v1/clouds/{cloud['id']}"
    return CloudOut(**cloud)


@router.get("/{cloud_id}", response_model=CloudOut, responses=problem_responses(401, 404))
def get_cloud(cloud_id: str, services: ServicesDep, key: ApiKeyDep) -> CloudOut:
    cloud = services.clouds.get_owned(cloud_id, key.name)
    if cloud is None:
        raise Problem(404, "not-found", "Not Found", f"no cloud {cloud_id}")
    return CloudOut(**cloud)


@router.delete("/{cloud_id}", status_code=204, responses=problem_responses(401, 404))
def delete_cloud(cloud_id: str, services: ServicesDep, key: ApiKeyDep) -> Response:
    """Delete an uploaded cloud (jobs that ran on it keep their results)."""
    cloud = services.clouds.get_owned(cloud_id, key.name)
    if cloud is None:
        raise Problem(404, "not-found", "Not Found", f"no cloud {cloud_id}")
    services.clouds.delete(cloud, key.name)
    return Response(status_code=204)
