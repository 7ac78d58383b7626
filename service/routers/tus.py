"""``/v1/uploads``: resumable uploads by the tus 1.0 protocol (core, creation, termination, expiration).

A field tablet creates an upload (``POST`` with ``Upload-Length``), sends the bytes in one or more
``PATCH`` requests and, after a dropped connection, asks for the offset the server has (``HEAD``)
and continues from there. The bytes received before a connection dropped are kept. When the last
byte arrives the file is validated like a one-request upload and becomes a cloud; the final
``PATCH`` answers with ``Treeskel-Cloud-Id`` and ``GET /v1/uploads/{id}`` shows the cloud.

Why not ``tuspyserver``: it keeps upload state in files beside the data (one API process per
directory), exposes more extensions than we want to support (concatenation, deferred length), and
has no hook for per-key ownership of an upload on HEAD/PATCH/DELETE. This router is the small part
of tus we need, with state in Redis so several API processes can serve one upload.
"""

from __future__ import annotations

import base64
import hashlib
import json
import time
import uuid
from email.utils import formatdate
from pathlib import Path
from typing import Annotated

from fastapi import APIRouter, Header, Request, Response
from starlette.concurrency import run_in_threadpool
from starlette.requests import ClientDisconnect

from service.clouds import Staged, declared_format
from service.deps import ApiKeyDep, Services, ServicesDep, base_url
from service.models import CloudOut, UploadOut
from service.problems import Problem, problem_responses

router = APIRouter(prefix="/v1/uploads", tags=["uploads (tus 1.0)"])

TUS_VERSION = "1.0.0"
TUS_EXTENSIONS = "creation,termination,expiration"
LOCK_SECONDS = 30
TusResumable = Annotated[str | None, Header(alias="Tus-Resumable", description="Must be 1.0.0.")]


def _check_version(value: str | None) -> None:
    if value != TUS_VERSION:
        raise Problem(412, "tus-version", "Unsupported tus version", f"send 'Tus-Resumable: {TUS_VERSION}'",
                      headers={"Tus-Version": TUS_VERSION})


def _key(services: Services, upload_id: str) -> str:
    return services.settings.key("upload", upload_id)


def _http_date(ts: float) -> str:
    return formatdate(ts, usegmt=True)


def _owned(services: Services, upload_id: str, owner: str) -> dict[str, str]:
    rec = services.redis.hgetall(_key(services, upload_id))
    if not rec or rec.get("owner") != owner:
        raise Problem(404, "not-found", "Not Found", f"no upload {upload_id}")
    if not rec.get("cloud_id") and float(rec["expires_at"]) < time.time():
        _remove(services, upload_id, rec)
        raise Problem(410, "upload-expired", "Upload expired", "the upload expired before it was completed; start a new one")
    return rec


def _remove(services: Services, upload_id: str, rec: dict[str, str]) -> None:
    if rec.get("path"):
        Path(rec["path"]).unlink(missing_ok=True)
    services.redis.delete(_key(services, upload_id), _key(services, upload_id) + ":lock")


def _metadata(header: str | None) -> dict[str, str]:
    meta: dict[str, str] = {}
    for item in (header or "").split(","):
        parts = item.strip().split(" ")
        if not parts[0]:
            continue
        if len(parts) > 2:
            raise Problem(400, "tus-metadata", "Malformed Upload-Metadata", f"entry {item.strip()!r}")
        try:
            meta[parts[0]] = base64.b64decode(parts[1], validate=True).decode("utf-8") if len(parts) == 2 else ""
        except (ValueError, UnicodeDecodeError):
            raise Problem(400, "tus-metadata", "Malformed Upload-Metadata", f"value of {parts[0]!r} is not base64 UTF-8") from None
    return meta


@router.options("", status_code=204, responses={204: {"description": "The tus capabilities of this server"}})
def tus_options(services: ServicesDep) -> Response:
    return Response(status_code=204, headers={"Tus-Version": TUS_VERSION, "Tus-Extension": TUS_EXTENSIONS,
                                              "Tus-Max-Size": str(services.settings.max_upload_bytes)})


@router.post("", status_code=201, responses={201: {"description": "Created; the upload URL is in Location"},
                                             **problem_responses(400, 401, 412, 413, 415)})
def create_upload(request: Request, services: ServicesDep, key: ApiKeyDep, tus_resumable: TusResumable = None,
                  upload_length: Annotated[str | None, Header(alias="Upload-Length")] = None,
                  upload_metadata: Annotated[str | None, Header(alias="Upload-Metadata")] = None) -> Response:
    """tus creation: announce an upload of ``Upload-Length`` bytes (metadata: ``filename``, ``format``)."""
    _check_version(tus_resumable)
    if upload_length is None or not upload_length.isdigit():
        raise Problem(400, "tus-length", "Upload-Length required", "send the total size as Upload-Length (deferred length is not supported)")
    length = int(upload_length)
    if length > services.settings.max_upload_bytes:
        raise Problem(413, "upload-too-large", "Upload too large", f"uploads are limited to {services.settings.max_upload_bytes} bytes")
    meta = _metadata(upload_metadata)
    declared_format(meta.get("format"), meta.get("filename"))
    now = time.time()
    services.storage.sweep_staging(services.settings.upload_expiry_seconds + 3600, now)
    upload_id = uuid.uuid4().hex
    path = services.storage.staging(f"tus-{upload_id}")
    path.touch()
    expires = now + services.settings.upload_expiry_seconds
    rec = {"id": upload_id, "owner": key.name, "length": str(length), "offset": "0", "path": str(path),
           "metadata": json.dumps(meta), "created_at": repr(now), "expires_at": repr(expires)}
    services.redis.hset(_key(services, upload_id), mapping=rec)
    services.redis.expire(_key(services, upload_id), services.settings.upload_expiry_seconds + 7 * 86400)
    return Response(status_code=201, headers={"Location": f"{base_url(request, services)}/v1/uploads/{upload_id}",
                                              "Upload-Expires": _http_date(expires)})


@router.head("/{upload_id}", status_code=200, responses={200: {"description": "Upload-Offset and Upload-Length"},
                                                         **problem_responses(401, 404, 410, 412)})
def upload_offset(upload_id: str, services: ServicesDep, key: ApiKeyDep, tus_resumable: TusResumable = None) -> Response:
    """tus core: how many bytes the server has."""
    _check_version(tus_resumable)
    rec = _owned(services, upload_id, key.name)
    headers = {"Upload-Offset": rec["offset"], "Upload-Length": rec["length"], "Cache-Control": "no-store"}
    if not rec.get("cloud_id"):
        headers["Upload-Expires"] = _http_date(float(rec["expires_at"]))
    return Response(status_code=200, headers=headers)


@router.patch("/{upload_id}", status_code=204,
              openapi_extra={"requestBody": {"required": True, "content": {"application/offset+octet-stream": {"schema": {"type": "string", "format": "binary"}}}}},
              responses={204: {"description": "Bytes stored; the new Upload-Offset is in the headers"},
                         **problem_responses(400, 401, 404, 409, 410, 412, 413, 415, 422)})
async def upload_bytes(upload_id: str, request: Request, services: ServicesDep, key: ApiKeyDep,
                       tus_resumable: TusResumable = None,
                       upload_offset: Annotated[str | None, Header(alias="Upload-Offset")] = None) -> Response:
    """tus core: append bytes at ``Upload-Offset``."""
    _check_version(tus_resumable)
    if request.headers.get("content-type", "").split(";")[0].strip() != "application/offset+octet-stream":
        raise Problem(415, "tus-content-type", "Unsupported Media Type", "PATCH needs Content-Type: application/offset+octet-stream")
    await run_in_threadpool(_owned, services, upload_id, key.name)
    lock = _key(services, upload_id) + ":lock"
    # A short lock, renewed while bytes arrive: a crashed API process does not block a resume for long.
    if not services.redis.set(lock, "1", nx=True, ex=LOCK_SECONDS):
        raise Problem(409, "tus-locked", "Upload busy", "another PATCH to this upload is in progress")
    try:
        rec = await run_in_threadpool(_owned, services, upload_id, key.name)  # read again, under the lock
        _check_offset(rec, upload_offset)
    except Problem:
        services.redis.delete(lock)
        raise
    offset, length = int(rec["offset"]), int(rec["length"])
    renewed = time.monotonic()
    try:
        with open(rec["path"], "r+b") as f:
            f.seek(offset)
            f.truncate()
            try:
                async for chunk in request.stream():
                    if offset + len(chunk) > length:
                        raise Problem(413, "tus-overflow", "More bytes than Upload-Length", f"the upload is {length} bytes")
                    f.write(chunk)
                    if offset < 4 <= offset + len(chunk):
                        _check_magic(f, rec["path"])
                    offset += len(chunk)
                    if time.monotonic() - renewed > LOCK_SECONDS / 3:
                        services.redis.expire(lock, LOCK_SECONDS)
                        renewed = time.monotonic()
            except ClientDisconnect:
                pass  # keep what arrived: the client resumes from the offset HEAD reports
            finally:
                f.flush()
                services.redis.hset(_key(services, upload_id), "offset", str(offset))
    except Problem as problem:
        if problem.kind == "unsupported-format":
            _remove(services, upload_id, rec)
        raise
    finally:
        services.redis.delete(lock)
    headers = {"Upload-Offset": str(offset), "Upload-Expires": _http_date(float(rec["expires_at"]))}
    if offset == length:
        cloud = await run_in_threadpool(_complete, services, upload_id, rec)
        headers["Treeskel-Cloud-Id"] = cloud["id"]
        headers["Link"] = f'<{base_url(request, services)}/v1/clouds/{cloud["id"]}>; rel="cloud"'
        del headers["Upload-Expires"]
    return Response(status_code=204, headers=headers)


def _check_offset(rec: dict[str, str], upload_offset: str | None) -> None:
    if rec.get("cloud_id"):
        raise Problem(409, "tus-complete", "Upload already complete", f"the upload became cloud {rec['cloud_id']}")
    if upload_offset is None or not upload_offset.isdigit() or upload_offset != rec["offset"]:
        raise Problem(409, "tus-offset", "Offset mismatch", f"the server has {rec['offset']} bytes; send Upload-Offset: {rec['offset']}",
                      headers={"Upload-Offset": rec["offset"]})


def _check_magic(f, path: str) -> None:
    """Reject a file that is no cloud as soon as its first bytes are in, not after gigabytes."""
    f.flush()
    with open(path, "rb") as head:
        magic = head.read(4)
    if magic[:3] != b"ply" and magic != b"LASF":
        raise Problem(415, "unsupported-format", "Unsupported cloud format",
                      "the file is neither PLY (starts with 'ply') nor LAS/LAZ (starts with 'LASF')")


def _complete(services: Services, upload_id: str, rec: dict[str, str]) -> dict:
    """The last byte arrived: hash, validate and store the file as a cloud (or reject and forget it)."""
    digest = hashlib.sha256()
    with open(rec["path"], "rb") as f:
        while block := f.read(1 << 20):
            digest.update(block)
    meta = json.loads(rec["metadata"])
    staged = Staged(Path(rec["path"]), digest.hexdigest(), int(rec["length"]), meta.get("filename"))
    try:
        cloud, _ = services.clouds.accept(staged, rec["owner"], meta.get("format"))
    except Problem:
        _remove(services, upload_id, rec)
        raise
    services.redis.hset(_key(services, upload_id), mapping={"cloud_id": cloud["id"], "path": ""})
    return cloud


@router.delete("/{upload_id}", status_code=204, responses=problem_responses(401, 404, 410, 412))
def terminate_upload(upload_id: str, services: ServicesDep, key: ApiKeyDep, tus_resumable: TusResumable = None) -> Response:
    """tus termination: abandon an upload and delete its bytes."""
    _check_version(tus_resumable)
    rec = _owned(services, upload_id, key.name)
    _remove(services, upload_id, rec)
    return Response(status_code=204)


@router.get("/{upload_id}", response_model=UploadOut, responses=problem_responses(401, 404, 410))
def get_upload(upload_id: str, services: ServicesDep, key: ApiKeyDep) -> UploadOut:
    """The upload's progress, and its cloud once complete (not part of tus; for clients that want JSON)."""
    rec = _owned(services, upload_id, key.name)
    cloud = services.clouds.get_owned(rec["cloud_id"], key.name) if rec.get("cloud_id") else None
    return UploadOut(id=upload_id, offset=int(rec["offset"]), length=int(rec["length"]),
                     expires_at=float(rec["expires_at"]), cloud=CloudOut(**cloud) if cloud else None)
