"""One-request uploads: raw and multipart, dedupe, and every bad upload answered before anything is stored."""

from __future__ import annotations

import numpy as np
import pytest

from tests.service.stack import las_bytes, ply_bytes

PROBLEM = "application/problem+json"
RNG = np.random.default_rng(5)
XYZ = RNG.normal(size=(2000, 3)) + (10.0, 20.0, 1.0)


def _upload_raw(client, data: bytes, filename: str = "tree.ply", **params):
    return client.post("/v1/clouds", content=data, params={"filename": filename, **params},
                       headers={"Content-Type": "application/octet-stream"})


def test_raw_upload_answers_201_with_sha256_count_and_bounds(client):
    data = ply_bytes(XYZ)
    r = _upload_raw(client, data)
    assert r.status_code == 201, r.text
    body = r.json()
    import hashlib
    assert body["sha256"] == hashlib.sha256(data).hexdigest()
    assert body["format"] == "ply" and body["n_points"] == len(XYZ) and body["size_bytes"] == len(data)
    np.testing.assert_allclose(body["bounds"]["min"], XYZ.min(axis=0).astype(np.float32), rtol=1e-6)
    np.testing.assert_allclose(body["bounds"]["max"], XYZ.max(axis=0).astype(np.float32), rtol=1e-6)
    assert r.headers["Location"].endswith(f"/v1/clouds/{body['id']}")
    got = client.get(f"/v1/clouds/{body['id']}")
    assert got.status_code == 200 and got.json()["sha256"] == body["sha256"]


def test_same_bytes_are_stored_once_per_key(stack, client):
    data = ply_bytes(XYZ + 1)
    first = _upload_raw(client, data)
    before = len(stack.stored_clouds())
    second = client.post("/v1/clouds", files={"file": ("again.ply", data, "application/octet-stream")})
    assert (first.status_code, second.status_code) == (201, 200)
    assert second.json()["id"] == first.json()["id"]
    assert len(stack.stored_clouds()) == before
    with stack.client(stack.new_key()) as other:  # another key's identical bytes are its own cloud
        third = _upload_raw(other, data)
    assert third.status_code == 201 and third.json()["id"] != first.json()["id"]


def test_multipart_upload(client):
    r = client.post("/v1/clouds", files={"file": ("scan.las", las_bytes(XYZ), "application/octet-stream")})
    assert r.status_code == 201, r.text
    assert r.json()["format"] == "las" and r.json()["n_points"] == len(XYZ)
    np.testing.assert_allclose(r.json()["bounds"]["min"], XYZ.min(axis=0), atol=2e-3)


def test_laz_upload(client):
    r = _upload_raw(client, las_bytes(XYZ, compressed=True), filename="scan.laz")
    assert r.status_code == 201, r.text
    assert r.json()["format"] == "laz" and r.json()["n_points"] == len(XYZ)


def test_delete_cloud(stack, client):
    cloud = _upload_raw(client, ply_bytes(XYZ + 7)).json()
    assert client.delete(f"/v1/clouds/{cloud['id']}").status_code == 204
    assert client.get(f"/v1/clouds/{cloud['id']}").status_code == 404
    assert not any(p.parent.name == cloud["id"] for p in stack.stored_clouds())


def _nan_ply() -> bytes:
    xyz = XYZ.copy()
    xyz[100, 1] = np.nan
    return ply_bytes(xyz)


def _truncated_las() -> bytes:
    return las_bytes(XYZ)[:-500]


BAD = {
    "truncated PLY": (lambda: ply_bytes(XYZ)[:-1000], 422, "invalid-cloud"),
    "header count beyond the file": (lambda: ply_bytes(XYZ, declared=10**6), 422, "invalid-cloud"),
    "truncated LAS": (_truncated_las, 422, "invalid-cloud"),
    "zero points": (lambda: ply_bytes(np.zeros((0, 3))), 422, "invalid-cloud"),
    "NaN coordinates": (_nan_ply, 422, "invalid-cloud"),
    "not a cloud": (lambda: b"\x89PNG\r\n\x1a\n" + bytes(5000), 415, "unsupported-format"),
    "empty body": (lambda: b"", 415, "unsupported-format"),
    "header only": (lambda: b"ply\nformat binary_little_endian 1.0\n", 422, "invalid-cloud"),
    "too many points": (lambda: ply_bytes(np.zeros((400_001, 3))), 413, "too-many-points"),
}


@pytest.mark.parametrize("case", list(BAD))
def test_bad_upload_is_rejected_and_nothing_is_stored(stack, client, case):
    make, status, kind = BAD[case]
    clouds, records, staged = len(stack.stored_clouds()), stack.cloud_records(), set(stack.staging_files())
    r = _upload_raw(client, make(), filename="bad.las" if "LAS" in case else "bad.ply")
    assert r.status_code == status, r.text
    assert r.headers["content-type"].startswith(PROBLEM)
    assert r.json()["type"].endswith("/" + kind) and r.json()["status"] == status and r.json()["detail"]
    assert (len(stack.stored_clouds()), stack.cloud_records()) == (clouds, records)
    assert set(stack.staging_files()) <= staged


def test_oversize_upload_is_413_and_nothing_is_stored(stack, client):
    big = bytes(stack.settings.max_upload_bytes + 4096)

    def chunks():  # no Content-Length: the limit must hold while streaming
        for i in range(0, len(big), 1 << 20):
            yield big[i:i + (1 << 20)]

    clouds, staged = len(stack.stored_clouds()), set(stack.staging_files())
    r = client.post("/v1/clouds", content=chunks(), headers={"Content-Type": "application/octet-stream"})
    assert r.status_code == 413 and r.json()["type"].endswith("/upload-too-large")
    r = client.post("/v1/clouds", content=big, headers={"Content-Type": "application/octet-stream"})
    assert r.status_code == 413
    assert len(stack.stored_clouds()) == clouds and set(stack.staging_files()) <= staged


def test_declared_format_must_match(client):
    r = _upload_raw(client, ply_bytes(XYZ), filename="x.ply", format="las")
    assert r.status_code == 415 and r.json()["type"].endswith("/format-mismatch")


def test_multipart_without_file_part(client):
    r = client.post("/v1/clouds", files={"other": ("a.ply", b"ply\n")})
    assert r.status_code == 422 and r.headers["content-type"].startswith(PROBLEM)


def test_wrong_content_type(client):
    r = client.post("/v1/clouds", json={"x": 1})
    assert r.status_code == 415 and r.headers["content-type"].startswith(PROBLEM)


def test_concurrent_identical_uploads_make_one_cloud(stack, token):
    from concurrent.futures import ThreadPoolExecutor
    data = ply_bytes(XYZ + 21)
    clouds = len(stack.stored_clouds())

    def send(_):
        with stack.client(token) as c:
            return _upload_raw(c, data)

    with ThreadPoolExecutor(10) as pool:
        answers = list(pool.map(send, range(10)))
    assert sorted(r.status_code for r in answers) == [200] * 9 + [201]
    assert len({r.json()["id"] for r in answers}) == 1
    assert len(stack.stored_clouds()) == clouds + 1
