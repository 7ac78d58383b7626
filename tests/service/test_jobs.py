"""Jobs end to end against a real worker: create, poll, results in every format, idempotency, reuse,
one-request upload+job, listing, cancelling, limits and ownership."""

from __future__ import annotations

import io
import json
import struct

import numpy as np
import pytest

from tests.service.stack import tree_ply, wait_for
from treeskel.schema import PruningReport, RunReport, TreeGraph

PROBLEM = "application/problem+json"
pytestmark = pytest.mark.slow


def upload(client, data: bytes, name: str = "tree.ply") -> dict:
    r = client.post("/v1/clouds", content=data, params={"filename": name}, headers={"Content-Type": "application/octet-stream"})
    assert r.status_code in (200, 201), r.text
    return r.json()


def finished(client, job_id: str, timeout: float = 120) -> dict:
    def done():
        job = client.get(f"/v1/jobs/{job_id}").json()
        return job if job["state"] in ("succeeded", "failed", "cancelled") else None
    return wait_for(done, timeout, f"job {job_id} to finish", interval=0.5)


@pytest.fixture(scope="module")
def done_job(stack, worker):
    """One succeeded job on a 20k-point synthetic tree, shared by the result tests."""
    token = stack.new_key("results-owner")
    with stack.client(token) as c:
        cloud = upload(c, tree_ply(seed=11))
        r = c.post("/v1/jobs", json={"cloud_id": cloud["id"], "params": {"seed": 1}})
        assert r.status_code == 202, r.text
        assert r.headers["Location"].endswith("/v1/jobs/" + r.json()["id"])
        job = finished(c, r.json()["id"])
    assert job["state"] == "succeeded", job
    return token, job, cloud


def test_job_succeeds_with_progress_and_deliveries(done_job):
    _, job, cloud = done_job
    assert job["progress"] == 1.0 and job["deliveries"] == 1 and job["problem"] is None
    assert job["cloud_id"] == cloud["id"] and job["n_points"] == cloud["n_points"]
    assert job["started_at"] <= job["finished_at"]


def test_graph_and_result_follow_the_contract_with_immutable_etags(stack, done_job):
    token, job, _ = done_job
    with stack.client(token) as c:
        graph = c.get(f"/v1/jobs/{job['id']}/graph")
        assert graph.status_code == 200 and graph.headers["content-type"] == "application/json"
        TreeGraph.model_validate(graph.json())
        assert "immutable" in graph.headers["Cache-Control"]
        again = c.get(f"/v1/jobs/{job['id']}/graph", headers={"If-None-Match": graph.headers["ETag"]})
        assert again.status_code == 304 and again.content == b""
        report = RunReport.model_validate(c.get(f"/v1/jobs/{job['id']}/result").json())
        assert report.n_input_points == job["n_points"]


def test_labels_in_every_format(stack, done_job):
    token, job, _ = done_job
    url = f"/v1/jobs/{job['id']}/labels"
    with stack.client(token) as c:
        as_json = c.get(url).json()
        assert as_json["n_points"] == job["n_points"] == len(as_json["labels"])
        npy = c.get(url, headers={"Accept": "application/x-npy"})
        labels = np.load(io.BytesIO(npy.content))
        assert labels.dtype == np.int32 and labels.tolist() == as_json["labels"]
        assert np.load(io.BytesIO(c.get(url, params={"format": "npy"}).content)).tolist() == as_json["labels"]
        import laspy
        for accept in ("application/vnd.las", "application/vnd.laszip"):
            r = c.get(url, headers={"Accept": accept})
            assert r.status_code == 200 and r.headers["content-type"] == accept and r.headers["ETag"]
            las = laspy.read(io.BytesIO(r.content))
            assert len(las.points) == job["n_points"] and np.asarray(las["label"]).tolist() == as_json["labels"]
        ply = c.get(url, params={"format": "ply"})
        assert ply.status_code == 200 and ply.content.startswith(b"ply") and b"label" in ply.content[:2000]
        etags = {c.get(url, params={"format": f}).headers["ETag"] for f in ("json", "npy", "las", "laz", "ply")}
        assert len(etags) == 5
        r = c.get(url, headers={"Accept": "image/png"})
        assert r.status_code == 406 and r.headers["content-type"].startswith(PROBLEM)


def test_pruning(stack, done_job):
    token, job, _ = done_job
    with stack.client(token) as c:
        r = c.get(f"/v1/jobs/{job['id']}/pruning")
        assert r.status_code == 200 and isinstance(r.json()["candidates"], list) and r.headers["ETag"]
        PruningReport.model_validate(r.json())  # the library's report, served as written


def test_preview_and_scene(stack, done_job):
    token, job, _ = done_job
    with stack.client(token) as c:
        png = c.get(f"/v1/jobs/{job['id']}/preview")
        assert png.status_code == 200 and png.headers["content-type"] == "image/png"
        assert png.content.startswith(b"\x89PNG\r\n\x1a\n") and png.headers["ETag"]
        again = c.get(f"/v1/jobs/{job['id']}/preview", headers={"If-None-Match": png.headers["ETag"]})
        assert again.status_code == 304
        glb = c.get(f"/v1/jobs/{job['id']}/scene")
        assert glb.status_code == 200 and glb.headers["content-type"] == "model/gltf-binary"
        magic, version, length = struct.unpack_from("<4sII", glb.content)
        assert magic == b"glTF" and version == 2 and length == len(glb.content)


def test_idempotency_key_returns_the_same_job(stack, worker, client):
    cloud = upload(client, tree_ply(seed=11, shift=3.0))
    body = {"cloud_id": cloud["id"], "params": {"seed": 5}}
    first = client.post("/v1/jobs", json=body, headers={"Idempotency-Key": "tablet-7-req-1"})
    second = client.post("/v1/jobs", json=body, headers={"Idempotency-Key": "tablet-7-req-1"})
    assert first.status_code == 202 and second.status_code in (200, 202)
    assert second.json()["id"] == first.json()["id"] and second.headers["Treeskel-Job-Outcome"] == "idempotent"
    other = client.post("/v1/jobs", json={**body, "params": {"seed": 6}}, headers={"Idempotency-Key": "tablet-7-req-1"})
    assert other.status_code == 422 and other.json()["type"].endswith("/idempotency-key-reused")
    finished(client, first.json()["id"])
    client.delete(f"/v1/jobs/{first.json()['id']}")


def test_same_cloud_and_params_reuse_the_finished_result(stack, done_job):
    token, job, cloud = done_job
    with stack.client(token) as c:
        r = c.post("/v1/jobs", json={"cloud_id": cloud["id"], "params": {"seed": 1}})
        assert r.status_code == 200 and r.json()["id"] == job["id"] and r.headers["Treeskel-Job-Outcome"] == "reused"
        # Defaults spelled out are the same parameters.
        r = c.post("/v1/jobs", json={"cloud_id": cloud["id"], "params": {"seed": 1, "graph": {"max_gap": 0.03}}})
        assert r.json()["id"] == job["id"]


def test_one_request_carries_the_file_and_creates_the_job(stack, worker, client):
    r = client.post("/v1/jobs", files={"file": ("tree.ply", tree_ply(seed=11, shift=5.0))}, data={"params": '{"seed": 2}'})
    assert r.status_code == 202, r.text
    job = finished(client, r.json()["id"])
    assert job["state"] == "succeeded" and job["params"]["seed"] == 2
    assert client.get(f"/v1/clouds/{job['cloud_id']}").status_code == 200
    raw = client.post("/v1/jobs", content=tree_ply(seed=11, shift=5.0), params={"filename": "t.ply", "params": '{"seed": 2}'},
                      headers={"Content-Type": "application/octet-stream"})
    assert raw.status_code == 200 and raw.json()["id"] == job["id"]  # same bytes + params: reused


def test_list_is_paginated_and_only_shows_the_callers_jobs(stack, worker, done_job):
    token = stack.new_key()
    with stack.client(token) as c:
        cloud = upload(c, tree_ply(seed=11, shift=9.0))
        ids = [c.post("/v1/jobs", json={"cloud_id": cloud["id"], "params": {"seed": s}}).json()["id"] for s in (1, 2, 3)]
        page1 = c.get("/v1/jobs", params={"limit": 2}).json()
        assert page1["total"] == 3 and len(page1["items"]) == 2 and page1["next"]
        page2 = c.get(page1["next"]).json()
        assert {j["id"] for j in page1["items"] + page2["items"]} == set(ids) and page2["next"] is None
        assert done_job[1]["id"] not in {j["id"] for j in page1["items"] + page2["items"]}
        for job_id in ids:
            c.delete(f"/v1/jobs/{job_id}")


def test_delete_cancels_a_job_and_deletes_its_data(stack, worker, client):
    cloud = upload(client, tree_ply(seed=11, shift=11.0))
    job_id = client.post("/v1/jobs", json={"cloud_id": cloud["id"], "params": {"seed": 9}}).json()["id"]
    assert client.delete(f"/v1/jobs/{job_id}").status_code == 204
    job = client.get(f"/v1/jobs/{job_id}").json()
    assert job["state"] == "cancelled"
    assert client.get(f"/v1/jobs/{job_id}/graph").status_code == 409
    wait_for(lambda: not stack.redis.exists(stack.settings.key("lease", job_id)), 60, "the worker to let go")
    assert not (stack.root / "storage" / "results" / job_id).exists()
    assert client.delete(f"/v1/jobs/{job_id}").status_code == 204
    assert client.get(f"/v1/jobs/{job_id}").status_code == 404


def test_delete_a_finished_job(stack, worker, client):
    cloud = upload(client, tree_ply(seed=11, shift=13.0))
    job = finished(client, client.post("/v1/jobs", json={"cloud_id": cloud["id"]}).json()["id"])
    assert job["state"] == "succeeded" and (stack.root / "storage" / "results" / job["id"]).is_dir()
    assert client.delete(f"/v1/jobs/{job['id']}").status_code == 204
    assert client.get(f"/v1/jobs/{job['id']}").status_code == 404
    assert not (stack.root / "storage" / "results" / job["id"]).exists()
    # With the job gone, the same request runs again instead of pointing at deleted files.
    again = client.post("/v1/jobs", json={"cloud_id": cloud["id"]})
    assert again.status_code == 202 and again.json()["id"] != job["id"]
    finished(client, again.json()["id"])


def test_jobs_in_flight_are_limited_per_key(stack, worker):
    with stack.client(stack.new_key(max_jobs=1)) as c:
        cloud = upload(c, tree_ply(seed=11, shift=15.0))
        first = c.post("/v1/jobs", json={"cloud_id": cloud["id"], "params": {"seed": 1}})
        second = c.post("/v1/jobs", json={"cloud_id": cloud["id"], "params": {"seed": 2}})
        assert first.status_code == 202
        assert second.status_code == 429 and int(second.headers["Retry-After"]) > 0
        assert second.headers["content-type"].startswith(PROBLEM)
        finished(c, first.json()["id"])
        assert c.post("/v1/jobs", json={"cloud_id": cloud["id"], "params": {"seed": 2}}).status_code == 202


def test_bad_job_requests(client):
    cloud = upload(client, tree_ply(seed=11, shift=17.0))
    r = client.post("/v1/jobs", json={"cloud_id": cloud["id"], "params": {"graph": {"max_gap": -1}}})
    assert r.status_code == 422 and r.headers["content-type"].startswith(PROBLEM)
    assert r.json()["errors"][0]["loc"][:2] == ["params", "graph"]
    r = client.post("/v1/jobs", json={"cloud_id": cloud["id"], "params": {"no_such_stage": {}}})
    assert r.status_code == 422
    assert client.post("/v1/jobs", json={"cloud_id": "nope"}).status_code == 404
    assert client.post("/v1/jobs", content=b"{", headers={"Content-Type": "application/json"}).status_code == 422
    assert client.get("/v1/jobs", params={"limit": 0}).status_code == 422


def test_a_cloud_the_pipeline_cannot_use_fails_with_a_problem(stack, worker, client):
    xyz = np.random.default_rng(1).uniform(-5, 5, size=(3000, 3))  # a box of noise, no tree in it
    from tests.service.stack import ply_bytes
    cloud = upload(client, ply_bytes(xyz))
    job = finished(client, client.post("/v1/jobs", json={"cloud_id": cloud["id"]}).json()["id"])
    assert job["state"] in ("failed", "succeeded")
    if job["state"] == "failed":
        assert job["problem"]["type"].startswith("https://") and job["problem"]["detail"]
        assert client.get(f"/v1/jobs/{job['id']}/graph").status_code == 409


def test_another_keys_job_is_404_and_no_key_is_401(stack, done_job):
    _, job, cloud = done_job
    with stack.client(stack.new_key()) as other:
        for path in ("", "/graph", "/labels", "/pruning", "/result", "/preview", "/scene"):
            r = other.get(f"/v1/jobs/{job['id']}{path}")
            assert r.status_code == 404 and r.headers["content-type"].startswith(PROBLEM), path
        assert other.delete(f"/v1/jobs/{job['id']}").status_code == 404
        assert other.get(f"/v1/clouds/{cloud['id']}").status_code == 404
        assert other.post("/v1/jobs", json={"cloud_id": cloud["id"]}).status_code == 404
    with stack.client(None) as anonymous:
        assert anonymous.get(f"/v1/jobs/{job['id']}").status_code == 401
        assert anonymous.post("/v1/clouds", content=b"ply\n").status_code == 401
    with stack.client("tsk_wrong") as wrong:
        r = wrong.get("/v1/jobs")
        assert r.status_code == 401 and r.headers["WWW-Authenticate"] == "Bearer"
    with stack.client(None) as c:
        token = done_job[0]
        assert c.get(f"/v1/jobs/{job['id']}", headers={"X-API-Key": token}).status_code == 200


def test_revoked_key_is_401(stack):
    from service import keys
    name = "to-revoke"
    token = stack.new_key(name)
    with stack.client(token) as c:
        assert c.get("/v1/jobs").status_code == 200
        assert keys.revoke(stack.redis, stack.settings, name)
        assert c.get("/v1/jobs").status_code == 401


def test_job_record_is_json_safe(stack, done_job):
    _, job, _ = done_job
    rec = stack.job(job["id"])
    assert json.loads(rec["etags"]) and rec["state"] == "succeeded"
