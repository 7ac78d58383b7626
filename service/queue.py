"""The Celery side both processes share: configuration and sending a job's id to the workers.

The API never imports the worker package (it would pull the algorithms in): it sends the task by
name. Messages carry the job id only; everything else is in the job record and the storage.
"""

from __future__ import annotations

from typing import Any

from celery import Celery

from service.settings import Settings

TASK_NAME = "treeskel.run_job"


def celery_config(s: Settings) -> dict[str, Any]:
    """Celery settings for jobs that survive worker loss without running forever.

    - ``acks_late`` + ``reject_on_worker_lost``: a message is acknowledged only when its job ended, and
      requeued when the pool process dies (the job record counts deliveries and gives up after
      ``max_attempts``).
    - The visibility timeout is longer than the hard time limit, so a running job is never
      redelivered while it can still be running; a message of a worker that vanished comes back
      after it.
    - Prefetch 1: a worker holds only the job it runs.
    """
    return {
        "broker_url": s.redis_url,
        "broker_transport_options": {"visibility_timeout": s.visibility_timeout, "global_keyprefix": s.key_prefix + ":",
                                     # look for messages of vanished workers every 10 s (default: 100 s)
                                     "unacked_restore_interval": 10, "unacked_restore_throttle": 1},
        "broker_connection_retry_on_startup": True,
        "task_default_queue": s.queue,
        "task_acks_late": True,
        "task_reject_on_worker_lost": True,
        "task_acks_on_failure_or_timeout": True,
        "task_ignore_result": True,
        "task_soft_time_limit": s.soft_time_limit,
        "task_time_limit": s.hard_time_limit,
        "worker_prefetch_multiplier": 1,
        "worker_max_tasks_per_child": s.worker_max_tasks_per_child,
        # a pool process imports the pipeline before it says it is up (a few seconds on a busy machine)
        "worker_proc_alive_timeout": 60.0,
        "worker_send_task_events": False,
        "worker_hijack_root_logger": False,
        "task_serializer": "json",
        "accept_content": ["json"],
    }


class JobQueue:
    """Sends job ids to the workers and reports the queue depth."""

    def __init__(self, s: Settings) -> None:
        self.s = s
        self.app = Celery("treeskel-api")
        self.app.conf.update(celery_config(s))

    def send(self, job_id: str) -> None:
        self.app.send_task(TASK_NAME, args=[job_id], queue=self.s.queue)

    def depth_key(self) -> str:
        """The Redis list the broker keeps the queue's waiting messages in."""
        return f"{self.s.key_prefix}:{self.s.queue}"
