"""`treeskel keys create|list|revoke`, through the real command line, against the running API."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from tests.service.stack import REPO

TREESKEL = Path(sys.executable).parent / "treeskel"  # the installed console script


def _keys(stack, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(TREESKEL), "keys", *args], cwd=REPO, env=stack.env,
                          capture_output=True, text=True, timeout=60)


def test_create_list_revoke(stack):
    created = _keys(stack, "create", "tablet-cli")
    assert created.returncode == 0, created.stderr
    token = created.stdout.strip()
    assert token.startswith("tsk_") and len(token.splitlines()) == 1
    # Only the hash is stored: the token itself appears nowhere in Redis.
    assert not any(token in str(stack.redis.hgetall(k)) for k in stack.redis.scan_iter(match=stack.settings.key_prefix + ":*key*"))
    with stack.client(token) as c:
        assert c.get("/v1/jobs").status_code == 200
        listed = _keys(stack, "list")
        assert listed.returncode == 0 and "tablet-cli" in listed.stdout and token not in listed.stdout
        assert _keys(stack, "create", "tablet-cli").returncode == 2  # names are unique
        assert _keys(stack, "revoke", "tablet-cli").returncode == 0
        assert c.get("/v1/jobs").status_code == 401
    again = _keys(stack, "revoke", "tablet-cli")
    assert again.returncode == 2 and again.stderr.strip().count("\n") == 0 and "no key named" in again.stderr


def test_bad_name_is_one_readable_line(stack):
    r = _keys(stack, "create", "has space")
    assert r.returncode == 2 and r.stderr.startswith("treeskel: error:") and r.stderr.strip().count("\n") == 0
