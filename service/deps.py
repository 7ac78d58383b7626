"""Dependencies of the routers, as ``Annotated`` aliases: the process's services and the caller's key."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

import redis
from fastapi import Depends, Request, Security
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer

from service import keys
from service.clouds import Clouds
from service.jobs import Jobs
from service.problems import Problem
from service.queue import JobQueue
from service.settings import Settings
from service.storage import LocalStorage, make_storage


@dataclass
class Services:
    """Everything a request may need, built once per process from the settings."""

    settings: Settings
    redis: redis.Redis
    storage: LocalStorage
    jobs: Jobs
    clouds: Clouds
    queue: JobQueue

    @classmethod
    def build(cls, settings: Settings) -> Services:
        r = redis.Redis.from_url(settings.redis_url, decode_responses=True, health_check_interval=30)
        storage = make_storage(settings.storage_dir)
        return cls(settings, r, storage, Jobs(r, settings), Clouds(r, settings, storage), JobQueue(settings))


def get_services(request: Request) -> Services:
    return request.app.state.services


ServicesDep = Annotated[Services, Depends(get_services)]

_bearer = HTTPBearer(auto_error=False, description="An API key from `treeskel keys create NAME`.")
_header = APIKeyHeader(name="X-API-Key", auto_error=False, description="The same API key, for clients that cannot send Authorization.")


def current_key(services: ServicesDep,
                bearer: Annotated[HTTPAuthorizationCredentials | None, Security(_bearer)],
                header: Annotated[str | None, Security(_header)]) -> keys.ApiKey:
    token = bearer.credentials if bearer is not None else header
    if not token:
        raise Problem(401, "unauthorized", "Unauthorized", "send an API key as 'Authorization: Bearer KEY' or 'X-API-Key: KEY'",
                      headers={"WWW-Authenticate": "Bearer"})
    key = keys.lookup(services.redis, services.settings, token)
    if key is None:
        raise Problem(401, "unauthorized", "Unauthorized", "the API key is unknown or revoked", headers={"WWW-Authenticate": "Bearer"})
    return key


ApiKeyDep = Annotated[keys.ApiKey, Depends(current_key)]


def base_url(request: Request, services: Services) -> str:
    """Base of absolute URLs in Location headers."""
    if services.settings.public_url:
        return services.settings.public_url.rstrip("/")
    return str(request.base_url).rstrip("/")
