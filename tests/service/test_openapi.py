"""The committed OpenAPI document is the app's, and the app answers fuzzed requests without a 5xx."""

from __future__ import annotations

import json
import os

import pytest

from service.openapi_export import render
from tests.service.stack import REPO

SPEC = REPO / "openapi" / "openapi.json"


def test_openapi_json_matches_the_app():
    assert SPEC.exists(), "run `make openapi` to generate openapi/openapi.json"
    assert json.loads(SPEC.read_text()) == json.loads(render()), "openapi/openapi.json is stale: run `make openapi`"


def test_every_error_response_is_problem_json():
    doc = json.loads(render())
    for path, ops in doc["paths"].items():
        for method, op in ops.items():
            for status, response in op["responses"].items():
                if status.isdigit() and int(status) >= 400:
                    assert list(response["content"]) == ["application/problem+json"], (method, path, status)
            if method not in ("options",) and path.startswith("/v1/"):
                assert "401" in op["responses"], (method, path)


@pytest.mark.slow
def test_schemathesis_finds_no_server_error(stack, worker, token, tmp_path):
    """Fuzz every operation through real HTTP (uvicorn) with a valid key; any 5xx fails the test."""
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "schemathesis.cli", "run", stack.base + "/openapi.json", "--checks", "not_a_server_error",
           "--max-examples", os.environ.get("TREESKEL_FUZZ_EXAMPLES", "12"), "--seed", "1", "--request-timeout", "30", "--phases", "examples,coverage,fuzzing",
           "-H", f"Authorization: Bearer {token}", "--suppress-health-check", "all"]
    env = {**os.environ, "SCHEMATHESIS_HOOKS": "tests.service.schemathesis_hooks", "PYTHONPATH": str(REPO)}
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=300, cwd=tmp_path, env=env)
    assert run.returncode == 0, run.stdout[-6000:] + run.stderr[-3000:]
