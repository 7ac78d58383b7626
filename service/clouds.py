"""Receiving clouds: request bodies streamed to storage while hashing, validation, dedupe, cloud records.

An upload is written chunk by chunk to a staging file (never held whole in memory) while its
SHA-256 and size are computed; beyond the size limit it stops with 413. The staged file is then
checked by :mod:`service.sniff`; a rejected file is deleted, so nothing of it is stored. Identical
bytes uploaded again by the same key return the existing cloud.

Redis: ``cloud:<id>`` (hash), ``cloudsha:<owner>:<sha256>`` (id), ``clouds:<owner>`` (sorted set).
Storage: ``clouds/<id>/cloud.<format>``.
"""

from __future__ import annotations

import hashlib
import json
import time
import uuid
from collections.abc import AsyncIterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import redis
from python_multipart.exceptions import MultipartParseError
from python_multipart.multipart import MultipartParser, parse_options_header
from starlette.concurrency import run_in_threadpool

from service.problems import Problem
from service.settings import Settings
from service.sniff import sniff
from service.storage import LocalStorage

FORMATS = ("ply", "las", "laz")
MAX_FIELD_BYTES = 1 << 20


@dataclass
class Staged:
    path: Path
    sha256: str
    size: int
    filename: str | None = None


def too_large(limit: int) -> Problem:
    return Problem(413, "upload-too-large", "Upload too large", f"uploads are limited to {limit} bytes")


class _Sink:
    """A staging file being written while hashed and counted."""

    def __init__(self, storage: LocalStorage, limit: int) -> None:
        self.path = storage.staging("upload")
        self.file = open(self.path, "wb")
        self.hash = hashlib.sha256()
        self.size, self.limit = 0, limit

    def write(self, data: bytes) -> None:
        self.size += len(data)
        if self.size > self.limit:
            raise too_large(self.limit)
        self.hash.update(data)
        self.file.write(data)

    def close(self) -> Staged:
        self.file.close()
        return Staged(self.path, self.hash.hexdigest(), self.size)

    def discard(self) -> None:
        self.file.close()
        self.path.unlink(missing_ok=True)


async def receive_raw(chunks: AsyncIterator[bytes], storage: LocalStorage, limit: int) -> Staged:
    """Stream a raw request body into a staging file."""
    sink = _Sink(storage, limit)
    try:
        async for chunk in chunks:
            sink.write(chunk)
    except BaseException:
        sink.discard()
        raise
    return sink.close()


async def receive_multipart(chunks: AsyncIterator[bytes], content_type: str, storage: LocalStorage,
                            limit: int) -> tuple[Staged, dict[str, str]]:
    """Stream a multipart/form-data body: the ``file`` part to staging, small text fields to a dict."""
    _, options = parse_options_header(content_type)
    boundary = options.get(b"boundary")
    if not boundary:
        raise Problem(400, "bad-multipart", "Malformed multipart body", "multipart/form-data without a boundary")
    sink = _Sink(storage, limit)
    fields: dict[str, str] = {}
    state: dict[str, Any] = {"headers": {}, "field": b"", "value": b"", "name": None, "target": None, "file_seen": False}

    def on_header_field(data: bytes, start: int, end: int) -> None:
        state["field"] += data[start:end]

    def on_header_value(data: bytes, start: int, end: int) -> None:
        state["value"] += data[start:end]

    def on_header_end() -> None:
        state["headers"][state["field"].decode("latin-1").lower()] = state["value"]
        state["field"], state["value"] = b"", b""

    def on_headers_finished() -> None:
        _, disp = parse_options_header(state["headers"].get("content-disposition", b""))
        name = disp.get(b"name", b"").decode("utf-8", "replace")
        state["name"] = name
        if name == "file" and not state["file_seen"]:
            state["file_seen"] = True
            state["target"] = "file"
            filename = disp.get(b"filename")
            state["filename"] = filename.decode("utf-8", "replace") if filename else None
        else:
            state["target"] = "field"
            fields[name] = ""

    def on_part_data(data: bytes, start: int, end: int) -> None:
        if state["target"] == "file":
            sink.write(data[start:end])
        else:
            value = fields[state["name"]] + data[start:end].decode("utf-8", "replace")
            if len(value) > MAX_FIELD_BYTES:
                raise Problem(413, "field-too-large", "Form field too large", f"field {state['name']!r} exceeds 1 MiB")
            fields[state["name"]] = value

    def on_part_begin() -> None:
        state["headers"] = {}

    parser = MultipartParser(boundary, {"on_part_begin": on_part_begin, "on_header_field": on_header_field,
                                        "on_header_value": on_header_value, "on_header_end": on_header_end,
                                        "on_headers_finished": on_headers_finished, "on_part_data": on_part_data})
    try:
        async for chunk in chunks:
            parser.write(chunk)
        parser.finalize()
    except MultipartParseError as err:
        sink.discard()
        raise Problem(400, "bad-multipart", "Malformed multipart body", str(err)) from None
    except BaseException:
        sink.discard()
        raise
    if not state["file_seen"]:
        sink.discard()
        raise Problem(422, "validation-error", "The request is not valid", "the multipart body has no 'file' part")
    staged = sink.close()
    staged.filename = state.get("filename")
    return staged, fields


def declared_format(fmt: str | None, filename: str | None) -> str | None:
    """The format a client declared (``format`` value or the filename's extension), if any."""
    if fmt:
        fmt = fmt.lower().lstrip(".")
        if fmt not in FORMATS:
            raise Problem(415, "unsupported-format", "Unsupported cloud format", f"format {fmt!r} is not one of {', '.join(FORMATS)}")
        return fmt
    if filename and "." in filename:
        ext = filename.rsplit(".", 1)[1].lower()
        return ext if ext in FORMATS else None
    return None


class Clouds:
    """Cloud records and the acceptance of staged uploads."""

    def __init__(self, r: redis.Redis, s: Settings, storage: LocalStorage) -> None:
        self.r, self.s, self.storage = r, s, storage

    def get_owned(self, cloud_id: str, owner: str) -> dict[str, Any] | None:
        rec = self.r.hgetall(self.s.key("cloud", cloud_id))
        if not rec or rec.get("owner") != owner:
            return None
        return public(rec)

    def accept(self, staged: Staged, owner: str, fmt: str | None = None) -> tuple[dict[str, Any], bool]:
        """Validate and store a staged upload; returns ``(cloud, created)``. Deletes the staged file on rejection."""
        try:
            declared = declared_format(fmt, staged.filename)
            info = sniff(staged.path, max_points=self.s.max_points, filename=staged.filename)
            actual = info.format
            if declared and declared != actual and {declared, actual} != {"las", "laz"}:
                raise Problem(415, "format-mismatch", "Declared format does not match the file",
                              f"declared {declared!r} but the file is {actual!r}")
            sha_key = self.s.key("cloudsha", owner, staged.sha256)
            existing = self._existing(sha_key, owner)
            if existing is not None:
                staged.path.unlink(missing_ok=True)
                return existing, False
            cloud_id = uuid.uuid4().hex
            storage_key = f"clouds/{cloud_id}/cloud.{actual}"
            self.storage.commit(staged.path, storage_key)
        except BaseException:
            staged.path.unlink(missing_ok=True)
            raise
        now = time.time()
        rec = {"id": cloud_id, "owner": owner, "sha256": staged.sha256, "format": actual, "size": str(staged.size),
               "n_points": str(info.n_points), "bounds": json.dumps(info.bounds), "storage_key": storage_key,
               "filename": staged.filename or "", "created_at": repr(now)}
        self.r.hset(self.s.key("cloud", cloud_id), mapping=rec)
        # The record exists before the dedupe entry points at it, so a concurrent upload of the same
        # bytes either wins the entry or finds a complete cloud behind it.
        if not self.r.set(sha_key, cloud_id, nx=True):
            existing = self._existing(sha_key, owner)
            if existing is not None:
                self.r.delete(self.s.key("cloud", cloud_id))
                self.storage.delete_prefix(f"clouds/{cloud_id}")
                return existing, False
            self.r.set(sha_key, cloud_id)  # the entry pointed at a deleted cloud
        self.r.zadd(self.s.key("clouds", owner), {cloud_id: now})
        return public(rec), True

    def _existing(self, sha_key: str, owner: str) -> dict[str, Any] | None:
        cloud_id = self.r.get(sha_key)
        return self.get_owned(cloud_id, owner) if cloud_id else None

    def delete(self, cloud: dict[str, Any], owner: str) -> None:
        self.storage.delete_prefix(f"clouds/{cloud['id']}")
        pipe = self.r.pipeline()
        pipe.delete(self.s.key("cloud", cloud["id"]))
        pipe.zrem(self.s.key("clouds", owner), cloud["id"])
        pipe.execute()
        if self.r.get(self.s.key("cloudsha", owner, cloud["sha256"])) == cloud["id"]:
            self.r.delete(self.s.key("cloudsha", owner, cloud["sha256"]))

    async def accept_async(self, staged: Staged, owner: str, fmt: str | None = None) -> tuple[dict[str, Any], bool]:
        return await run_in_threadpool(self.accept, staged, owner, fmt)


def public(rec: dict[str, str]) -> dict[str, Any]:
    """A cloud record as the API shows it."""
    lo, hi = json.loads(rec["bounds"])
    return {"id": rec["id"], "sha256": rec["sha256"], "format": rec["format"], "size_bytes": int(rec["size"]),
            "n_points": int(rec["n_points"]), "bounds": {"min": lo, "max": hi}, "filename": rec.get("filename") or None,
            "created_at": float(rec["created_at"]), "storage_key": rec["storage_key"]}
