"""Jobs that survive: fork safety, a killed pool process, a vanished worker, a poison input, time limits."""

from __future__ import annotations

import os
import signal

import pytest

from tests.service.stack import tree_ply, wait_for

pytestmark = pytest.mark.slow


def _job(client, shift: float, seed: int = 0, n_points: int = 20_000) -> str:
    r = client.post("/v1/jobs", content=tree_ply(seed=11, n_points=n_points, shift=shift), params={"filename": "t.ply", "params": f'{{"seed": {seed}}}'},
                    headers={"Content-Type": "application/octet-stream"})
    assert r.status_code == 202, r.text
    return r.json()["id"]


def _finished(client, job_id: str, timeout: float = 180) -> dict:
    def done():
        job = client.get(f"/v1/jobs/{job_id}").json()
        return job if job["state"] in ("succeeded", "failed", "cancelled") else None
    return wait_for(done, timeout, f"job {job_id}", interval=0.5)


def _running_attempt(stack, job_id: str, n: int) -> dict:
    """The n-th attempt (1-based) once it is inside the pipeline."""
    def inside():
        attempts = stack.attempts(job_id)
        rec = stack.job(job_id)
        if len(attempts) >= n and rec.get("state") == "running" and rec.get("stage") not in ("", "reading"):
            return attempts[n - 1]
        return None
    return wait_for(inside, 120, f"attempt {n} of job {job_id} to run", interval=0.1)


def test_two_sequential_jobs_in_one_pool_process_both_finish(stack, client):
    # OpenMP (open3d, scikit-learn) is initialised in the pool process by the first job; the second
    # job in the same process must not deadlock (it would if the pool had been forked after OpenMP started).
    worker = stack.start_worker(concurrency=1)
    try:
        first = _finished(client, _job(client, 1.0))
        second = _finished(client, _job(client, 2.0))
        assert first["state"] == second["state"] == "succeeded"
        pids = {stack.attempts(j["id"])[0]["pid"] for j in (first, second)}
        assert len(pids) == 1
    finally:
        worker.stop()


def test_pool_process_killed_mid_job_the_job_still_finishes_once(stack, client):
    worker = stack.start_worker(concurrency=1)
    try:
        job_id = _job(client, 3.0)
        attempt = _running_attempt(stack, job_id, 1)
        running = client.get(f"/v1/jobs/{job_id}").json()
        assert running["state"] == "running" and running["stage"] and 0 < running["progress"] < 1
        os.kill(attempt["pid"], signal.SIGKILL)
        job = _finished(client, job_id)
        assert job["state"] == "succeeded" and job["deliveries"] == 2
        outcomes = [a.get("outcome") for a in stack.ended_attempts(job_id)]
        assert outcomes == [None, "succeeded"]
    finally:
        worker.stop()


def test_whole_worker_killed_mid_job_finishes_once_after_a_restart(stack, client):
    worker = stack.start_worker(concurrency=1)
    job_id = _job(client, 4.0)
    _running_attempt(stack, job_id, 1)
    worker.kill_all()
    assert stack.job(job_id)["state"] == "running"
    replacement = stack.start_worker(concurrency=1)
    try:
        # The new worker sees the lapsed lease and sends the job again (well before the broker's
        # visibility timeout would bring the old message back); it finishes once.
        job = _finished(client, job_id, timeout=stack.settings.visibility_timeout)
        assert job["state"] == "succeeded" and job["deliveries"] == 2
        assert [a.get("outcome") for a in stack.ended_attempts(job_id)] == [None, "succeeded"]
    finally:
        replacement.stop()


def test_an_input_that_keeps_killing_its_worker_fails_after_max_attempts(stack, client):
    worker = stack.start_worker(concurrency=1)
    try:
        job_id = _job(client, 5.0)
        for n in range(1, stack.settings.max_attempts + 1):  # each attempt dies, as if out of memory
            os.kill(_running_attempt(stack, job_id, n)["pid"], signal.SIGKILL)
        job = _finished(client, job_id)
        assert job["state"] == "failed" and job["deliveries"] == stack.settings.max_attempts + 1
        assert job["problem"]["type"].endswith("/worker-lost")
        assert str(stack.settings.max_attempts) in job["problem"]["detail"]
    finally:
        worker.stop()


def test_soft_time_limit_fails_the_job_with_a_problem(stack, client):
    worker = stack.start_worker(concurrency=1, soft_time_limit=1, hard_time_limit=20, visibility_timeout=50)
    try:
        # A warm worker finishes a 20k-point tree in about a second; 300k points take several.
        job = _finished(client, _job(client, 6.0, n_points=300_000))
        assert job["state"] == "failed" and job["problem"]["type"].endswith("/time-limit"), job
    finally:
        worker.stop()


def test_a_stopped_worker_no_longer_counts_for_readiness(stack):
    worker = stack.start_worker(concurrency=1)
    key = stack.settings.key("worker", worker.hostname)
    assert stack.redis.exists(key)
    worker.stop()
    assert worker.proc.returncode == 0 and not stack.redis.exists(key)


def test_hard_time_limit_fails_the_job(stack, client):
    # Celery calls the task's on_failure in the pool parent after it killed a pool process at the
    # hard limit; run that very code path (in a process with the stack's settings) on a running job.
    import subprocess
    import sys

    from service.jobs import Jobs
    from tests.service.stack import REPO

    cloud = client.post("/v1/clouds", content=tree_ply(seed=11, shift=7.0), params={"filename": "t.ply"},
                        headers={"Content-Type": "application/octet-stream"}).json()
    jobs = Jobs(stack.redis, stack.settings)
    outcome, job_id = jobs.create(_owner(stack, client), {**cloud, "storage_key": f"clouds/{cloud['id']}/cloud.ply"},
                                  {"seed": 1}, limit=10)
    assert outcome == "created"
    assert jobs.transition(job_id, ("queued",), "running", attempt_token="t1")
    code = ("from celery.exceptions import TimeLimitExceeded; from worker.tasks import run_job; "
            f"run_job.on_failure(TimeLimitExceeded(55), 'task-id', ['{job_id}'], {{}}, None)")
    subprocess.run([sys.executable, "-c", code], cwd=REPO, env=stack.env, check=True, timeout=60)
    job = client.get(f"/v1/jobs/{job_id}").json()
    assert job["state"] == "failed" and job["problem"]["type"].endswith("/time-limit")
    assert "hard time limit" in job["problem"]["detail"]


def _owner(stack, client) -> str:
    from service import keys
    token = client.headers["Authorization"].split()[1]
    return keys.lookup(stack.redis, stack.settings, token).name
