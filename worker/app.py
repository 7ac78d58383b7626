"""The Celery app: ``celery -A worker.app worker``.

OpenMP (used by open3d and scikit-learn) deadlocks in a child forked from a process whose OpenMP
runtime already started threads. So the prefork parent never imports the algorithms: the task
module imports ``treeskel.pipeline`` in the pool process, after the fork: once when the process
starts (``worker_process_init``, outside any job's time limit, so a soft limit can never strike a
job half-way through importing scikit-learn and leave the process with a broken module), and again,
at no cost, inside the task. Pool processes are recycled after ``worker_max_tasks_per_child`` jobs. Prefork (not ``solo``) is what
makes the soft and hard time limits work, and lets the parent survive a job that kills its process.

The parent process also writes a heartbeat key to Redis (``<prefix>:worker:<hostname>``, expiring
after three periods; ``/readyz`` counts workers by those keys) and re-sends jobs whose worker
vanished (their lease lapsed) instead of waiting for the broker's visibility timeout.
"""

from __future__ import annotations

import os

# One OpenMP thread pool per pool process, sized by the operator; set before anything imports OpenMP.
os.environ.setdefault("OMP_NUM_THREADS", str(os.cpu_count() or 1))
os.environ.setdefault("KMP_INIT_AT_FORK", "FALSE")

import socket  # noqa: E402
import threading  # noqa: E402

import redis  # noqa: E402
from celery import Celery  # noqa: E402
from celery.signals import worker_process_init, worker_ready, worker_shutdown  # noqa: E402

from service.jobs import Jobs  # noqa: E402
from service.queue import TASK_NAME, celery_config  # noqa: E402
from service.settings import get_settings  # noqa: E402

settings = get_settings()
app = Celery("treeskel", include=["worker.tasks"])
app.conf.update(celery_config(settings))

_stop = threading.Event()
_hostname: list[str] = []


def _heartbeat(hostname: str) -> None:
    r = redis.Redis.from_url(settings.redis_url, decode_responses=True)
    jobs = Jobs(r, settings)
    key = settings.key("worker", hostname)
    period = settings.worker_heartbeat_seconds
    while not _stop.is_set():
        try:
            r.set(key, str(os.getpid()), ex=3 * period)
            _requeue_orphans(jobs)
        except redis.RedisError:
            pass  # Redis is away for a moment; the key lapses and /readyz says so
        _stop.wait(period)


def _requeue_orphans(jobs: Jobs) -> None:
    """Send again the jobs whose worker vanished (lease lapsed while running).

    Without this, such a job would wait for the broker's visibility timeout (longer than the
    longest job). The lease and the attempt token keep a job from finishing twice, so a message
    that comes back later as well is harmless.
    """
    for job_id in jobs.orphaned():
        app.send_task(TASK_NAME, args=[job_id], queue=settings.queue)


@worker_process_init.connect
def _import_pipeline(**_) -> None:
    import treeskel.io  # noqa: F401
    import treeskel.pipeline  # noqa: F401


@worker_ready.connect
def _start_heartbeat(sender=None, **_) -> None:
    hostname = getattr(sender, "hostname", None) or f"{socket.gethostname()}-{os.getpid()}"
    _hostname.append(hostname)
    threading.Thread(target=_heartbeat, args=(hostname,), name="treeskel-heartbeat", daemon=True).start()


@worker_shutdown.connect
def _stop_heartbeat(**_) -> None:
    _stop.set()
    for hostname in _hostname:  # say goodbye now: /readyz should not count a stopped worker
        try:
            redis.Redis.from_url(settings.redis_url).delete(settings.key("worker", hostname))
        except redis.RedisError:
            pass
