"""The one task: run the pipeline for a job id and store its result files.

Delivery discipline (the message is acknowledged only when the task returns, ``acks_late``):

1. A lease ``lease:<job>`` (Redis, expiring, renewed while the job runs) says a live worker has the
   job. A delivery that finds the lease held (the message came back while its first worker still
   runs) re-queues itself with a delay and ends; it does not run the job twice.
2. Every delivery that takes the lease is counted in the job record. Past ``max_attempts`` (the
   earlier ones died with their process: out of memory, segfault, hard time limit) the job fails
   with a problem saying so instead of killing workers forever.
3. Finishing is a compare-and-set on the attempt token, so only the attempt that took the job last
   can mark it succeeded or failed, and a cancelled or deleted job is never revived.
"""

from __future__ import annotations

import logging
import os
import shutil
import socket
import tempfile
import threading
import time
import uuid
from pathlib import Path
from typing import Any

import redis
from celery.exceptions import SoftTimeLimitExceeded, TimeLimitExceeded

from service.jobs import Jobs
from service.queue import TASK_NAME
from service.storage import make_storage
from worker.app import app, settings

log = logging.getLogger("treeskel.worker")
PROBLEM_BASE = "https://treeskel.dev/problems/"
_services: dict[str, Any] = {}


class JobCancelled(Exception):
    """The job was cancelled or deleted while it ran."""


class JobSuperseded(Exception):
    """Another attempt took the job over (this one lost its lease): stop, and leave its files alone."""


def _jobs() -> Jobs:
    if "jobs" not in _services:
        r = redis.Redis.from_url(settings.redis_url, decode_responses=True, health_check_interval=30)
        _services["jobs"] = Jobs(r, settings)
        _services["storage"] = make_storage(settings.storage_dir)
    return _services["jobs"]


def problem(kind: str, title: str, detail: str, status: int = 422) -> dict[str, Any]:
    return {"type": PROBLEM_BASE + kind, "title": title, "status": status, "detail": detail}


class _Lease(threading.Thread):
    """Renews the job's lease while the pipeline runs."""

    def __init__(self, jobs: Jobs, job_id: str, token: str) -> None:
        super().__init__(daemon=True, name="treeskel-lease")
        self.jobs, self.job_id, self.token = jobs, job_id, token
        self.stopped = threading.Event()

    def run(self) -> None:
        while not self.stopped.wait(self.jobs.s.lease_seconds / 3):
            try:
                self.jobs.renew_lease(self.job_id, self.token)
            except redis.RedisError:
                log.warning("could not renew the lease of job %s", self.job_id)


class _Progress:
    """The pipeline's progress callback: writes stage and fraction to the job record, notices cancellation."""

    def __init__(self, jobs: Jobs, rec: dict[str, str], token: str) -> None:
        self.jobs, self.rec, self.token = jobs, rec, token
        self.last_write = 0.0
        self.last_stage = ""

    def __call__(self, stage: str, fraction: float) -> None:
        now = time.monotonic()
        if stage == self.last_stage and now - self.last_write < 0.5:
            return
        self.last_stage, self.last_write = stage, now
        ok = self.jobs.transition(self.rec, ("running",), token=self.token, stage=stage,
                                  progress=f"{min(max(float(fraction), 0.0), 1.0):.4f}")
        if not ok:
            current = self.jobs.get(self.rec["id"])
            if current is None or current.get("state") == "cancelled":
                raise JobCancelled(self.rec["id"])
            raise JobSuperseded(self.rec["id"])


class JobTask(app.Task):
    def on_failure(self, exc, task_id, args, kwargs, einfo) -> None:
        # Runs in the pool parent when the hard time limit killed the pool process.
        if isinstance(exc, TimeLimitExceeded) and args:
            jobs = _jobs()
            rec = jobs.get(args[0])
            if rec is not None:
                jobs.transition(rec, ("queued", "running"), "failed", finished_at=time.time(),
                                problem=problem("time-limit", "The job took too long",
                                                f"killed after the hard time limit of {settings.hard_time_limit} s", 422))
                jobs.end_attempt(rec["id"], rec.get("attempt_token", ""), "hard-time-limit")


@app.task(name=TASK_NAME, base=JobTask, bind=True)
def run_job(self, job_id: str) -> str:
    jobs = _jobs()
    rec = jobs.get(job_id)
    if rec is None or rec["state"] in ("succeeded", "failed", "cancelled"):
        return "skipped"
    token = uuid.uuid4().hex
    if not jobs.take_lease(job_id, token):
        # Another worker runs this job right now; look again after its lease could have lapsed.
        self.app.send_task(TASK_NAME, args=[job_id], queue=settings.queue, countdown=settings.lease_seconds)
        return "leased-elsewhere"
    lease = _Lease(jobs, job_id, token)
    lease.start()
    try:
        return _attempt(jobs, rec, token)
    except SoftTimeLimitExceeded:  # the limit struck outside the pipeline call (e.g. while importing it)
        _fail(jobs, rec, token, _soft_limit_problem(), "soft-time-limit")
        return "failed"
    except Exception as err:
        if _caused_by(err, SoftTimeLimitExceeded):
            _fail(jobs, rec, token, _soft_limit_problem(), "soft-time-limit")
            return "failed"
        log.exception("job %s failed outside the pipeline", job_id)
        _fail(jobs, rec, token, problem("internal-error", "Internal error", f"{type(err).__name__}: {err}", 500), "error")
        return "failed"
    finally:
        lease.stopped.set()
        jobs.release_lease(job_id, token)


def _fail(jobs: Jobs, rec: dict[str, str], token: str, body: dict[str, Any], outcome: str) -> None:
    if jobs.transition(rec, ("queued", "running"), "failed", finished_at=time.time(), problem=body):
        jobs.end_attempt(rec["id"], token, outcome)


def _attempt(jobs: Jobs, rec: dict[str, str], token: str) -> str:
    job_id = rec["id"]
    deliveries = jobs.count_delivery(job_id, {"token": token, "host": socket.gethostname(), "pid": os.getpid(),
                                              "started_at": time.time()})
    if deliveries > settings.max_attempts:
        jobs.transition(rec, ("queued", "running"), "failed", finished_at=time.time(),
                        problem=problem("worker-lost", "The job keeps killing its worker",
                                        f"{deliveries - 1} attempts ended with their worker process dying (out of memory, "
                                        f"a crash or a kill); giving up after {settings.max_attempts}", 422))
        jobs.end_attempt(job_id, token, "gave-up")
        return "gave-up"
    started = time.time()
    if not jobs.transition(rec, ("queued", "running"), "running", attempt_token=token, **{"stage": "reading",
                                                                              "progress": "0", "started_at": started,
                                                                              "worker": f"{socket.gethostname()}:{os.getpid()}"}):
        jobs.end_attempt(job_id, token, "not-runnable")
        return "not-runnable"
    workdir = Path(tempfile.mkdtemp(prefix=f"treeskel-{job_id}-"))
    storage = _services["storage"]
    try:
        outcome, fields = _run_pipeline(jobs, rec, token, workdir, storage)
    finally:
        shutil.rmtree(workdir, ignore_errors=True)
    if outcome in ("cancelled", "superseded"):
        if outcome == "cancelled":
            storage.delete_prefix(f"results/{job_id}")
        jobs.end_attempt(job_id, token, outcome)
        return outcome
    finished = time.time()
    if not jobs.transition(rec, ("running",), outcome, token=token, finished_at=finished, stage="",
                           **({"progress": "1"} if outcome == "succeeded" else {}), **fields):
        # Cancelled or deleted at the last moment, or another attempt took over: our files are not wanted.
        if jobs.get(job_id) is None or jobs.get(job_id).get("state") == "cancelled":
            storage.delete_prefix(f"results/{job_id}")
        jobs.end_attempt(job_id, token, "superseded")
        return "superseded"
    if outcome == "succeeded":
        jobs.record_success_stats(finished - started, int(rec.get("n_points") or 0))
    jobs.end_attempt(job_id, token, outcome)
    return outcome


def _run_pipeline(jobs: Jobs, rec: dict[str, str], token: str, workdir: Path, storage) -> tuple[str, dict[str, Any]]:
    """Read the cloud, run the pipeline, store the files. Returns the final state and record fields."""
    from treeskel.errors import TreeskelError

    progress = _Progress(jobs, rec, token)
    try:
        # Imported here, in the pool process after the fork, never in the prefork parent (OpenMP).
        from treeskel import io
        from treeskel.params import PipelineParams
        from treeskel.pipeline import run
        from worker.results import save_result

        params = PipelineParams.model_validate_json(rec["params"])
        with storage.local_copy(rec["cloud_key"]) as path:
            cloud = io.read(path, format=rec["cloud_format"], max_points=settings.max_points)
        progress("reading", 0.0)
        result = run(cloud, params, progress=progress)
        progress("saving", 1.0)
        etags = save_result(result, cloud, workdir, storage, f"results/{rec['id']}")
        return "succeeded", {"etags": etags}
    except JobCancelled:
        return "cancelled", {}
    except JobSuperseded:
        return "superseded", {}
    except SoftTimeLimitExceeded:
        return "failed", {"problem": _soft_limit_problem()}
    except FileNotFoundError:
        return "failed", {"problem": problem("cloud-missing", "The cloud is gone", "the job's cloud was deleted before it ran", 410)}
    except TreeskelError as err:
        if _caused_by(err, SoftTimeLimitExceeded):  # the limit struck inside a reader, which wraps what it meets
            return "failed", {"problem": _soft_limit_problem()}
        kind = {"CloudReadError": "cloud-read-error", "PipelineError": "pipeline-error", "ModelError": "model-error",
                "ParameterError": "validation-error"}.get(type(err).__name__, "treeskel-error")
        status = 500 if kind == "model-error" else 422
        return "failed", {"problem": problem(kind, type(err).__name__, str(err), status)}
    except MemoryError:
        return "failed", {"problem": problem("out-of-memory", "Out of memory", "the cloud needs more memory than this worker has", 507)}
    except Exception as err:  # a bug: fail the job with the error rather than retrying a deterministic crash
        if _caused_by(err, SoftTimeLimitExceeded):  # a library turned the limit into its own error
            return "failed", {"problem": _soft_limit_problem()}
        log.exception("job %s failed unexpectedly", rec["id"])
        return "failed", {"problem": problem("internal-error", "Internal error", f"{type(err).__name__}: {err}", 500)}


def _caused_by(err: BaseException, kind: type[BaseException]) -> bool:
    seen = set()
    while err is not None and id(err) not in seen:
        if isinstance(err, kind):
            return True
        seen.add(id(err))
        err = err.__cause__ or err.__context__
    return False


def _soft_limit_problem() -> dict:
    return problem("time-limit", "The job took too long", f"stopped after the soft time limit of {settings.soft_time_limit} s")
