"""Architecture: the prefork parent stays free of OpenMP users; the service imports only the contract."""

from __future__ import annotations

import json
import subprocess
import sys

from tests.service.stack import REPO


def _modules(code: str) -> list[str]:
    probe = f"{code}\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", probe], cwd=REPO, capture_output=True, text=True, check=True).stdout
    return json.loads(out.splitlines()[-1])


def test_worker_parent_imports_no_openmp_library():
    # The pool is forked from this process; OpenMP started here would deadlock the children.
    loaded = {m.split(".")[0] for m in _modules("import worker.app, worker.tasks")}
    assert not loaded & {"numpy", "scipy", "sklearn", "open3d", "numba", "treeskel"}


def test_service_imports_only_the_result_contract_from_the_library():
    loaded = [m for m in _modules("import service.app, service.cli") if m.startswith("treeskel.")]
    assert loaded and all(m.split(".")[1] in ("schema", "params", "errors") for m in loaded), loaded
