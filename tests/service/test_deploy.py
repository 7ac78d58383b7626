"""Docker cannot run here: check the compose file's and the Dockerfile's structure instead."""

from __future__ import annotations

import yaml

from tests.service.stack import REPO


def _compose() -> dict:
    return yaml.safe_load((REPO / "docker-compose.yml").read_text())


def test_compose_has_api_worker_and_persistent_redis():
    services = _compose()["services"]
    assert set(services) == {"api", "worker", "redis"}
    redis_cmd = " ".join(services["redis"]["command"])
    assert "--appendonly yes" in redis_cmd
    assert any(v.endswith(":/data") for v in services["redis"]["volumes"])


def test_compose_entry_points_match_the_code():
    services = _compose()["services"]
    assert "service.app:app" in services["api"]["command"]
    worker = services["worker"]["command"]
    assert worker[:4] == ["celery", "-A", "worker.app", "worker"]
    from service.app import create_app  # noqa: F401  (the names the commands use exist)
    from worker.app import app
    assert app.main == "treeskel"


def test_compose_shares_storage_and_settings_and_has_healthchecks():
    compose = _compose()
    services = compose["services"]
    for name in ("api", "worker", "redis"):
        assert services[name]["healthcheck"]["test"], name
    api_vols, worker_vols = set(services["api"]["volumes"]), set(services["worker"]["volumes"])
    shared = api_vols & worker_vols
    assert shared and all(v.split(":")[0] in compose["volumes"] for v in shared)
    for name in ("api", "worker"):
        env = services[name]["environment"]
        assert env["TREESKEL_REDIS_URL"].startswith("redis://redis:")
        assert env["TREESKEL_STORAGE_DIR"].startswith("/data")
        assert services[name]["depends_on"]["redis"]["condition"] == "service_healthy"


def test_dockerfile_is_one_non_root_image_with_open3d_libraries_and_models():
    text = (REPO / "Dockerfile").read_text()
    # What open3d's pybind module links against outside its wheel (checked with ldd on open3d 0.20).
    for package in ("libgomp1", "libusb-1.0-0", "libgl1", "libegl1", "libx11-6"):
        assert package in text, package
    users = [line.split()[1] for line in text.splitlines() if line.startswith("USER ")]
    assert users and users[-1] not in ("root", "0")
    train = text.index("treeskel train")
    assert text.rindex("USER ") < train, "models are built as the run-time user, into TREESKEL_MODEL_DIR"
    assert "TREESKEL_MODEL_DIR" in text and "service.app:app" in text
