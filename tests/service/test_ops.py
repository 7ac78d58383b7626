"""/livez, /readyz, /metrics, CORS and problem+json for the framework's own errors."""

from __future__ import annotations

import httpx
import pytest

PROBLEM = "application/problem+json"


def test_livez(stack):
    assert httpx.get(stack.base + "/livez").json()["status"] == "ok"


def test_readyz_needs_a_live_worker(stack, worker):
    r = httpx.get(stack.base + "/readyz")
    assert r.status_code == 200, r.text
    assert r.json()["checks"] == {"redis": "ok", "storage": "ok", "workers": r.json()["checks"]["workers"]}
    assert r.json()["checks"]["workers"] >= 1


def test_readyz_is_503_without_workers(tmp_path):
    from fastapi.testclient import TestClient

    from service.app import create_app
    from service.settings import Settings
    from tests.service.stack import REDIS_URL

    app = create_app(Settings(redis_url=REDIS_URL, key_prefix="tstest-noworkers", storage_dir=tmp_path))
    with TestClient(app) as c:
        r = c.get("/readyz")
    assert r.status_code == 503 and r.json()["checks"]["workers"] == 0


def test_metrics(stack, worker, client):
    client.get("/v1/jobs")
    text = httpx.get(stack.base + "/metrics").text
    for name in ("treeskel_http_request_duration_seconds_bucket", 'treeskel_jobs{state="queued"}',
                 "treeskel_queue_depth", "treeskel_job_duration_seconds_count", "treeskel_points_processed",
                 "treeskel_workers_alive"):
        assert name in text, name
    assert 'route="/v1/jobs"' in text


@pytest.mark.parametrize("method,path,status", [("GET", "/nope", 404), ("PUT", "/v1/jobs", 405),
                                                ("GET", "/v1/jobs?offset=-1", 422)])
def test_framework_errors_are_problems(client, method, path, status):
    r = client.request(method, path)
    assert r.status_code == status and r.headers["content-type"].startswith(PROBLEM)
    body = r.json()
    assert body["status"] == status and body["type"].startswith("https://") and body["title"]


def test_cors_exposes_location_etag_and_tus_headers(stack):
    origin = "https://front.example"
    pre = httpx.options(stack.base + "/v1/uploads", headers={"Origin": origin, "Access-Control-Request-Method": "PATCH",
                                                            "Access-Control-Request-Headers": "Upload-Offset,Tus-Resumable"})
    assert pre.status_code == 200 and pre.headers["access-control-allow-origin"] == origin
    r = httpx.get(stack.base + "/livez", headers={"Origin": origin})
    exposed = {h.strip().lower() for h in r.headers["access-control-expose-headers"].split(",")}
    assert {"location", "etag", "upload-offset", "tus-resumable", "upload-length", "retry-after"} <= exposed
    other = httpx.get(stack.base + "/livez", headers={"Origin": "https://evil.example"})
    assert "access-control-allow-origin" not in other.headers


def test_redis_down_is_a_retryable_503_problem(tmp_path):
    from fastapi.testclient import TestClient

    from service.app import create_app
    from service.settings import Settings

    app = create_app(Settings(redis_url="redis://127.0.0.1:1/0", storage_dir=tmp_path))
    with TestClient(app) as c:
        r = c.get("/v1/jobs", headers={"Authorization": "Bearer tsk_x"})
        assert r.status_code == 503 and r.headers["Retry-After"] and r.headers["content-type"].startswith(PROBLEM)
        assert c.get("/livez").status_code == 200
        assert c.get("/readyz").status_code == 503
