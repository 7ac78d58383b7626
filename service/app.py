"""The ASGI app: ``service.app:app`` (``uvicorn service.app:app``).

:func:`create_app` wires the routers, the problem+json handlers, CORS, request metrics and the tus
response header; the OpenAPI document declares problem+json for every error.
"""

from __future__ import annotations

import time
from typing import Any

import redis
from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware
from fastapi.openapi.utils import get_openapi
from pydantic import BaseModel

from service.deps import Services
from service.metrics import Metrics
from service.problems import MEDIA_TYPE, Problem, ProblemDetail, install_handlers, problem_response
from service.routers import clouds, jobs, ops, results, tus
from service.settings import Settings, get_settings
from treeskel import __version__

EXPOSED_HEADERS = ["Location", "ETag", "Retry-After", "Link", "Treeskel-Cloud-Id", "Treeskel-Job-Outcome",
                   "Tus-Resumable", "Tus-Version", "Tus-Extension", "Tus-Max-Size", "Upload-Offset",
                   "Upload-Length", "Upload-Expires", "Upload-Metadata"]
ALLOWED_HEADERS = ["Authorization", "X-API-Key", "Content-Type", "Idempotency-Key", "If-None-Match", "Accept",
                   "Tus-Resumable", "Upload-Length", "Upload-Offset", "Upload-Metadata", "X-HTTP-Method-Override"]


class LabelsJson(BaseModel):
    n_points: int
    labels: list[int]


class _Observe:
    """Pure ASGI middleware: request latency by route template; the tus method override and response header."""

    def __init__(self, app, metrics: Metrics) -> None:
        self.app, self.metrics = app, metrics

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        started, status = time.perf_counter(), [500]
        tus_path = scope["path"].startswith("/v1/uploads")
        if tus_path and scope["method"] == "POST":
            # tus: clients behind proxies that only pass GET/POST send the real method in this header.
            override = dict(scope["headers"]).get(b"x-http-method-override", b"").decode("latin-1").strip().upper()
            if override in ("PATCH", "DELETE", "HEAD"):
                scope = {**scope, "method": override}

        async def send_wrapper(message) -> None:
            if message["type"] == "http.response.start":
                status[0] = message["status"]
                if tus_path:
                    message.setdefault("headers", [])
                    message["headers"] = [*message["headers"], (b"tus-resumable", b"1.0.0")]
            await send(message)

        try:
            await self.app(scope, receive, send_wrapper)
        finally:
            route = scope.get("route")
            self.metrics.observe(scope["method"], getattr(route, "path", "unmatched"), status[0], started)


def create_app(settings: Settings | None = None) -> FastAPI:
    settings = settings or get_settings()
    services = Services.build(settings)
    app = FastAPI(title="treeskel", version=__version__,
                  description="Upload a point cloud of a fruit tree; get its skeleton graph, per-point labels and pruning candidates.")
    app.state.services = services
    app.state.metrics = Metrics(services)
    install_handlers(app)

    @app.exception_handler(redis.RedisError)
    async def _redis_down(request, exc):  # the record store is away: a retryable 503, not a 500
        return problem_response(Problem(503, "unavailable", "Service Unavailable", "the job store (Redis) is not reachable",
                                        headers={"Retry-After": "10"}), request)

    for module in (clouds, tus, jobs, results, ops):
        app.include_router(module.router)
    app.add_middleware(_Observe, metrics=app.state.metrics)
    if settings.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=settings.cors_origins, allow_methods=["*"],
                           allow_headers=ALLOWED_HEADERS, expose_headers=EXPOSED_HEADERS, max_age=600)
    app.openapi = lambda: _openapi(app)
    return app


def _openapi(app: FastAPI) -> dict[str, Any]:
    """The generated document, with problem+json for every error and FastAPI's own 422 replaced."""
    if app.openapi_schema:
        return app.openapi_schema
    doc = get_openapi(title=app.title, version=app.version, description=app.description, routes=app.routes)
    schemas = doc.setdefault("components", {}).setdefault("schemas", {})
    for model in (ProblemDetail, LabelsJson):
        schemas[model.__name__] = model.model_json_schema(ref_template="#/components/schemas/{model}")
    from service.models import JobCreate
    schemas.setdefault("JobCreate", JobCreate.model_json_schema(ref_template="#/components/schemas/{model}"))
    problem = {MEDIA_TYPE: {"schema": {"$ref": "#/components/schemas/ProblemDetail"}}}
    for path in doc.get("paths", {}).values():
        for op in path.values():
            for status, response in op.get("responses", {}).items():
                if status.isdigit() and int(status) >= 400:
                    response["content"] = problem
            if "422" in op.get("responses", {}):
                op["responses"]["422"]["description"] = "Unprocessable Content"
    for unused in ("HTTPValidationError", "ValidationError"):
        schemas.pop(unused, None)
    app.openapi_schema = doc
    return doc


def __getattr__(name: str):
    # ``service.app:app`` is built on first access, so importing this module (tests, the OpenAPI
    # export) does not connect anywhere or read the environment before it is set.
    if name == "app":
        globals()["app"] = application = create_app()
        return application
    raise AttributeError(name)
