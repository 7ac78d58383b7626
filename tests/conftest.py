"""Fixtures shared by every test package."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """``../shared/data`` beside the checkout; skips the test when a clone has none."""
    if not SHARED_DATA.is_dir():
        pytest.skip("../shared/data is not present in this checkout")
    return SHARED_DATA


# The service and worker test packages each define their own ``stack`` (Redis, uvicorn, workers);
# these two build on whichever one is in scope.
@pytest.fixture
def token(stack) -> str:
    """A fresh API key of the stack."""
    return stack.new_key()


@pytest.fixture
def client(stack, token):
    """An HTTP client of the stack's API that sends ``token``."""
    with stack.client(token) as c:
        yield c
