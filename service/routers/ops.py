"""Operations: ``/livez`` (the process answers), ``/readyz`` (it can do work), ``/metrics`` (Prometheus)."""

from __future__ import annotations

import logging

from fastapi import APIRouter, Request, Response
from fastapi.responses import JSONResponse

from service.deps import ServicesDep
from service.models import Health

router = APIRouter(tags=["operations"])
log = logging.getLogger("treeskel.service")


@router.get("/livez", response_model=Health)
def livez() -> Health:
    return Health(status="ok")


@router.get("/readyz", response_model=Health, responses={503: {"description": "Not ready", "model": Health}})
def readyz(services: ServicesDep) -> Response:
    """Ready when Redis answers, the storage is writable and at least one worker has a fresh heartbeat."""
    checks: dict[str, object] = {}
    try:
        services.redis.ping()
        checks["redis"] = "ok"
        workers = sorted(k.rsplit(":", 1)[-1] for k in services.redis.scan_iter(match=services.settings.key("worker", "*"), count=100))
        checks["workers"] = len(workers)
    except Exception as err:  # any failure to reach Redis means not ready
        checks["redis"] = f"error: {err}"
        checks["workers"] = 0
    checks["storage"] = "ok" if services.storage.writable() else "not writable"
    ready = checks["redis"] == "ok" and checks["storage"] == "ok" and checks["workers"] >= 1
    body = Health(status="ok" if ready else "unavailable", checks=checks)
    return JSONResponse(body.model_dump(), status_code=200 if ready else 503)


@router.get("/metrics", response_class=Response, responses={200: {"content": {"text/plain": {}}, "description": "Prometheus text format"}})
def metrics(request: Request) -> Response:
    data, content_type = request.app.state.metrics.render()
    return Response(data, media_type=content_type)
