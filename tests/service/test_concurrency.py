"""Twenty clients at once: every upload stored once, every job created once and finished once."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import pytest

from tests.service.stack import tree_ply, wait_for

pytestmark = pytest.mark.slow
N = 20


def test_twenty_concurrent_uploads_and_jobs_none_lost_or_duplicated(stack, worker):
    token = stack.new_key(max_jobs=N)
    bodies = [tree_ply(seed=11, n_points=10_000, shift=100.0 + i) for i in range(N)]

    def upload_and_submit(i: int) -> tuple[dict, dict]:
        with stack.client(token) as c:
            cloud = c.post("/v1/clouds", content=bodies[i], params={"filename": f"t{i}.ply"},
                           headers={"Content-Type": "application/octet-stream"})
            assert cloud.status_code == 201, cloud.text
            job = c.post("/v1/jobs", json={"cloud_id": cloud.json()["id"]}, headers={"Idempotency-Key": f"req-{i}"})
            assert job.status_code == 202, job.text
            return cloud.json(), job.json()

    with ThreadPoolExecutor(N) as pool:
        results = list(pool.map(upload_and_submit, range(N)))
    clouds = {c["id"] for c, _ in results}
    jobs = {j["id"] for _, j in results}
    assert len(clouds) == N and len(jobs) == N

    with stack.client(token) as c:
        def all_done():
            states = [c.get(f"/v1/jobs/{j}").json()["state"] for j in jobs]
            return states if all(s in ("succeeded", "failed") for s in states) else None
        states = wait_for(all_done, 600, "all 20 jobs to finish", interval=2)
        listed = c.get("/v1/jobs", params={"limit": 100}).json()
    assert states == ["succeeded"] * N
    assert listed["total"] == N and {j["id"] for j in listed["items"]} == jobs
    for job_id in jobs:  # each ran exactly once
        assert [a.get("outcome") for a in stack.ended_attempts(job_id)] == ["succeeded"]
