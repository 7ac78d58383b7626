"""API keys, one per device or front end, stored hashed in Redis.

A key is ``tsk_`` + 43 url-safe characters (32 random bytes). Redis keeps only its SHA-256, so a
leaked database does not leak usable keys. Every cloud and job records the owner's key name.

Examples
--------
>>> token = new_token()
>>> token.startswith("tsk_"), len(token)
(True, 47)
>>> len(hash_token(token))
64
"""

from __future__ import annotations

import hashlib
import re
import secrets
import time
from dataclasses import dataclass

import redis

from service.settings import Settings

NAME_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")


@dataclass(frozen=True)
class ApiKey:
    name: str
    created_at: float
    max_jobs_in_flight: int | None = None


def new_token() -> str:
    return "tsk_" + secrets.token_urlsafe(32)


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def create(r: redis.Redis, s: Settings, name: str, *, max_jobs_in_flight: int | None = None) -> str:
    """Create key ``name`` and return its token (shown once). Fails if the name is taken."""
    if not NAME_RE.match(name):
        raise ValueError(f"key name {name!r} must be 1-64 letters, digits, '.', '_' or '-'")
    token = new_token()
    record = {"name": name, "hash": hash_token(token), "created_at": repr(time.time())}
    if max_jobs_in_flight is not None:
        record["max_jobs_in_flight"] = str(int(max_jobs_in_flight))
    if not r.hsetnx(s.key("keyname", name), "hash", record["hash"]):
        raise ValueError(f"a key named {name!r} exists; revoke it first")
    r.hset(s.key("keyname", name), mapping=record)
    r.hset(s.key("apikey", record["hash"]), mapping=record)
    return token


def revoke(r: redis.Redis, s: Settings, name: str) -> bool:
    """Revoke key ``name``; returns False when there is no such key. Its clouds and jobs stay."""
    digest = r.hget(s.key("keyname", name), "hash")
    if digest is None:
        return False
    r.delete(s.key("apikey", digest), s.key("keyname", name))
    return True


def list_keys(r: redis.Redis, s: Settings) -> list[ApiKey]:
    keys = []
    for redis_key in r.scan_iter(match=s.key("keyname", "*"), count=500):
        rec = r.hgetall(redis_key)
        if rec:
            keys.append(_record(rec))
    return sorted(keys, key=lambda k: k.name)


def lookup(r: redis.Redis, s: Settings, token: str) -> ApiKey | None:
    """The key a presented token belongs to, or None."""
    rec = r.hgetall(s.key("apikey", hash_token(token)))
    return _record(rec) if rec else None


def _record(rec: dict) -> ApiKey:
    limit = rec.get("max_jobs_in_flight")
    return ApiKey(rec["name"], float(rec.get("created_at", 0)), int(limit) if limit else None)
