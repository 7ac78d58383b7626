"""RFC 9457 problem details: every error the API answers is ``application/problem+json``.

Raise :class:`Problem` anywhere in a route or dependency; the handlers installed by
:func:`install_handlers` turn it, FastAPI's own 404/405/422 and any unexpected exception into a
problem object. ``type`` is a URI under ``TYPE_BASE`` naming the kind of error, documented in
``docs/api.md``.

Examples
--------
>>> p = Problem(404, "not-found", "No such job")
>>> p.body()["type"]
'https://treeskel.dev/problems/not-found'
"""

from __future__ import annotations

import logging
from http import HTTPStatus
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict, Field
from starlette.exceptions import HTTPException as StarletteHTTPException

TYPE_BASE = "https://treeskel.dev/problems/"
MEDIA_TYPE = "application/problem+json"
log = logging.getLogger("treeskel.service")


class ProblemDetail(BaseModel):
    """An RFC 9457 problem object."""

    model_config = ConfigDict(extra="allow")

    type: str = Field(description="URI naming the kind of problem.")
    title: str = Field(description="Short summary of the kind of problem.")
    status: int = Field(description="The HTTP status code.")
    detail: str | None = Field(None, description="What went wrong in this occurrence.")
    instance: str | None = Field(None, description="The request path.")


class Problem(Exception):
    """An error to answer as problem+json."""

    def __init__(self, status: int, kind: str, title: str, detail: str | None = None,
                 headers: dict[str, str] | None = None, **extra: Any) -> None:
        super().__init__(detail or title)
        self.status, self.kind, self.title, self.detail = status, kind, title, detail
        self.headers = headers or {}
        self.extra = extra

    def body(self, instance: str | None = None) -> dict[str, Any]:
        body: dict[str, Any] = {"type": TYPE_BASE + self.kind, "title": self.title, "status": self.status}
        if self.detail:
            body["detail"] = self.detail
        if instance:
            body["instance"] = instance
        body.update(self.extra)
        return body


def problem_response(problem: Problem, request: Request | None = None) -> JSONResponse:
    instance = request.url.path if request is not None else None
    return JSONResponse(problem.body(instance), status_code=problem.status, headers=problem.headers, media_type=MEDIA_TYPE)


_KINDS = {401: "unauthorized", 404: "not-found", 405: "method-not-allowed", 406: "not-acceptable",
          413: "too-large", 415: "unsupported-media-type", 429: "too-many-requests"}


def install_handlers(app: FastAPI) -> None:
    """Answer every error, ours or the framework's, as problem+json."""

    @app.exception_handler(Problem)
    async def _problem(request: Request, exc: Problem) -> JSONResponse:
        return problem_response(exc, request)

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        status = exc.status_code
        title = HTTPStatus(status).phrase if status in HTTPStatus._value2member_map_ else "Error"
        detail = exc.detail if isinstance(exc.detail, str) and exc.detail != title else None
        return problem_response(Problem(status, _KINDS.get(status, "http-error"), title, detail, dict(exc.headers or {})), request)

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = [{"loc": [str(p) for p in e.get("loc", ())], "msg": str(e.get("msg", "")), "type": str(e.get("type", ""))}
                  for e in exc.errors()]
        first = errors[0] if errors else {"loc": [], "msg": "invalid request"}
        detail = f"{'.'.join(first['loc'])}: {first['msg']}" if first["loc"] else first["msg"]
        return problem_response(Problem(422, "validation-error", "The request is not valid", detail, errors=errors), request)

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
        log.exception("unexpected error on %s %s", request.method, request.url.path)
        return problem_response(Problem(500, "internal-error", "Internal Server Error", "an unexpected error; it has been logged"), request)


def problem_responses(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` entries declaring problem+json for the given statuses."""
    return {s: {"description": HTTPStatus(s).phrase, "model": ProblemDetail, "content": {MEDIA_TYPE: {}}} for s in statuses}
