"""The one settings class of the API and the workers: environment variables prefixed ``TREESKEL_``.

Both processes must agree on Redis, the key prefix, the queue and the storage, so they read the same
class. Every field can be set as ``TREESKEL_<FIELD>`` (e.g. ``TREESKEL_REDIS_URL``,
``TREESKEL_STORAGE_DIR``, ``TREESKEL_CORS_ORIGINS='["https://app.example"]'``).

Examples
--------
>>> s = Settings(redis_url="redis://127.0.0.1:6379/3", storage_dir="/tmp/ts")
>>> s.queue
'treeskel'
>>> s.max_upload_bytes
2147483648
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict


class Settings(BaseSettings):
    """Service and worker configuration (``TREESKEL_*`` environment variables)."""

    model_config = SettingsConfigDict(env_prefix="TREESKEL_", frozen=True, extra="ignore")

    redis_url: str = Field("redis://127.0.0.1:6379/0", description="Redis for job records, API keys and the Celery broker.")
    key_prefix: str = Field("treeskel", min_length=1, description="Prefix of every Redis key we and Celery write.")
    queue: str = Field("treeskel", min_length=1, description="Celery queue the jobs go to.")
    storage_dir: Path = Field(Path("var/storage"), description="Root of the local storage (clouds, uploads, results).")
    public_url: str | None = Field(None, description="Base URL used in Location headers; default: the request's own.")

    cors_origins: list[str] = Field(default_factory=list, description="Allowed CORS origins ('*' for any).")
    max_upload_bytes: int = Field(2 * 1024**3, ge=1, description="Largest accepted upload (413 beyond).")
    max_points: int = Field(50_000_000, ge=1, description="Largest accepted point count (413 beyond).")
    max_jobs_in_flight: int = Field(4, ge=1, description="Queued or running jobs per API key (429 beyond); a key may override it.")
    retry_after_seconds: int = Field(30, ge=1, description="Retry-After sent with 429.")
    upload_expiry_seconds: int = Field(24 * 3600, ge=60, description="Unfinished resumable uploads expire after this.")
    idempotency_ttl_seconds: int = Field(24 * 3600, ge=60, description="How long an Idempotency-Key is remembered.")

    soft_time_limit: int = Field(1800, ge=1, description="A job is told to stop after this many seconds (failed: time limit).")
    hard_time_limit: int = Field(1900, ge=1, description="A job's process is killed after this many seconds.")
    visibility_timeout: int = Field(7200, ge=1, description="An unacknowledged job message is redelivered after this.")
    max_attempts: int = Field(3, ge=1, description="Deliveries of one job before it fails instead of killing workers forever.")
    lease_seconds: int = Field(30, ge=3, description="A running job's lease; refreshed while it runs, lapses when its worker dies.")
    worker_heartbeat_seconds: int = Field(10, ge=1, description="Workers announce themselves in Redis this often.")
    worker_max_tasks_per_child: int = Field(20, ge=1, description="Pool processes are replaced after this many jobs.")

    @model_validator(mode="after")
    def _limits_in_order(self) -> Settings:
        if not self.soft_time_limit < self.hard_time_limit < self.visibility_timeout:
            raise ValueError("need soft_time_limit < hard_time_limit < visibility_timeout (a running job must not be redelivered)")
        return self

    def key(self, *parts: str) -> str:
        """A Redis key under our prefix, e.g. ``treeskel:job:ID``."""
        return ":".join((self.key_prefix, *parts))


@lru_cache
def get_settings() -> Settings:
    """The process-wide settings, read once from the environment."""
    return Settings()
