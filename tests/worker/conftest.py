"""The worker tests' own stack (Redis, uvicorn); each test starts and kills its own workers."""

from __future__ import annotations

import pytest

from tests.service.stack import Stack


@pytest.fixture(scope="module")
def stack(tmp_path_factory):
    # A short visibility timeout so a message of a vanished worker comes back within the test.
    s = Stack(tmp_path_factory.mktemp("wstack"), soft_time_limit=40, hard_time_limit=45, visibility_timeout=50)
    s.redis.ping()
    s.start_api()
    yield s
    s.close()
