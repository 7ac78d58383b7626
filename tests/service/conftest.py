"""Session fixtures: one real stack (Redis, uvicorn, a Celery worker) shared by the service tests."""

from __future__ import annotations

import pytest

from tests.service.stack import Stack


@pytest.fixture(scope="session")
def stack(tmp_path_factory):
    s = Stack(tmp_path_factory.mktemp("stack"))
    try:
        s.redis.ping()
    except Exception as err:  # the suite needs a real Redis; CI starts one
        pytest.fail(f"no Redis at {s.settings.redis_url}: {err}")
    s.start_api()
    yield s
    s.close()


@pytest.fixture(scope="session")
def worker(stack):
    """The session's worker (prefork, 2 pool processes); tests that kill workers start their own."""
    running = [w for w in stack.workers if w.proc.poll() is None]
    return running[0] if running else stack.start_worker(concurrency=2, name="main")
