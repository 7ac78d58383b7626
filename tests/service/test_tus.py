"""Resumable uploads (tus 1.0) with the real tus client, including a connection dropped mid-PATCH."""

from __future__ import annotations

import hashlib
import socket
import time
from urllib.parse import urlsplit

import numpy as np
import pytest
from tusclient import client as tus

from tests.service.stack import ply_bytes, wait_for

TUS = {"Tus-Resumable": "1.0.0"}


@pytest.fixture
def cloud_file(tmp_path):
    data = ply_bytes(np.random.default_rng(3).normal(size=(30_000, 3)))
    path = tmp_path / "tree.ply"
    path.write_bytes(data)
    return path, data


def _tus_client(stack, token):
    return tus.TusClient(stack.base + "/v1/uploads", headers={"Authorization": f"Bearer {token}"})


def test_options_announces_the_supported_extensions(client):
    r = client.options("/v1/uploads")
    assert r.status_code == 204
    assert r.headers["Tus-Version"] == "1.0.0" and r.headers["Tus-Resumable"] == "1.0.0"
    assert set(r.headers["Tus-Extension"].split(",")) == {"creation", "termination", "expiration"}
    assert int(r.headers["Tus-Max-Size"]) > 0


def test_tus_upload_becomes_a_cloud(stack, client, token, cloud_file):
    path, data = cloud_file
    uploader = _tus_client(stack, token).uploader(str(path), chunk_size=100_000, metadata={"filename": "tree.ply"})
    uploader.upload()
    cloud_id = uploader.request.response_headers["treeskel-cloud-id"]
    upload_id = uploader.url.rsplit("/", 1)[1]
    status = client.get(f"/v1/uploads/{upload_id}").json()
    assert status["offset"] == status["length"] == len(data)
    assert status["cloud"]["id"] == cloud_id and status["cloud"]["sha256"] == hashlib.sha256(data).hexdigest()
    assert client.get(f"/v1/clouds/{cloud_id}").json()["n_points"] == 30_000


def _patch_and_drop(url: str, token: str, offset: int, body: bytes, sent: int) -> None:
    """A PATCH whose connection dies after ``sent`` of ``len(body)`` bytes, as on a flaky mobile link."""
    parts = urlsplit(url)
    with socket.create_connection((parts.hostname, parts.port)) as sock:
        head = (f"PATCH {parts.path} HTTP/1.1\r\nHost: {parts.netloc}\r\nAuthorization: Bearer {token}\r\n"
                f"Tus-Resumable: 1.0.0\r\nUpload-Offset: {offset}\r\nContent-Type: application/offset+octet-stream\r\n"
                f"Content-Length: {len(body)}\r\n\r\n")
        sock.sendall(head.encode() + body[:sent])
        time.sleep(0.5)


def test_interrupted_upload_resumes_from_the_servers_offset(stack, client, token, cloud_file):
    path, data = cloud_file
    tc = _tus_client(stack, token)
    first = tc.uploader(str(path), chunk_size=50_000, metadata={"filename": "tree.ply"})
    first.upload(stop_at=100_000)
    assert first.offset == 100_000
    _patch_and_drop(first.url, token, 100_000, data[100_000:300_000], sent=120_000)
    wait_for(lambda: int(client.head(first.url, headers=TUS).headers["Upload-Offset"]) == 220_000, 10,
             "the bytes of the dropped PATCH to be kept")
    resumed = tc.uploader(str(path), url=first.url, chunk_size=200_000)
    assert resumed.offset == 220_000  # HEAD told it where to continue
    resumed.upload()
    cloud_id = resumed.request.response_headers["treeskel-cloud-id"]
    assert client.get(f"/v1/clouds/{cloud_id}").json()["sha256"] == hashlib.sha256(data).hexdigest()


def _create(client, length: int) -> str:
    r = client.post("/v1/uploads", headers={**TUS, "Upload-Length": str(length),
                                            "Upload-Metadata": "filename dHJlZS5wbHk="})
    assert r.status_code == 201, r.text
    assert "Upload-Expires" in r.headers
    return r.headers["Location"]


def test_termination_deletes_the_bytes(stack, client):
    url = _create(client, 1000)
    r = client.patch(url, content=b"ply\n" + bytes(100), headers={**TUS, "Upload-Offset": "0",
                                                               "Content-Type": "application/offset+octet-stream"})
    assert r.status_code == 204 and r.headers["Upload-Offset"] == "104"
    staged = set(stack.staging_files())
    assert client.delete(url, headers=TUS).status_code == 204
    assert client.head(url, headers=TUS).status_code == 404
    assert len(staged - set(stack.staging_files())) == 1


def test_expired_upload_is_gone(stack, client):
    url = _create(client, 1000)
    upload_key = stack.settings.key("upload", url.rsplit("/", 1)[1])
    stack.redis.hset(upload_key, "expires_at", repr(time.time() - 1))
    assert client.head(url, headers=TUS).status_code == 410
    assert client.head(url, headers=TUS).status_code == 404


def test_protocol_errors(stack, client):
    url = _create(client, 1000)
    octet = {"Content-Type": "application/offset+octet-stream"}
    assert client.head(url).status_code == 412  # no Tus-Resumable
    r = client.patch(url, content=b"ply\n", headers={**TUS, **octet, "Upload-Offset": "5"})
    assert r.status_code == 409 and r.headers["Upload-Offset"] == "0"
    assert client.patch(url, content=b"ply\n", headers={**TUS, "Upload-Offset": "0"}).status_code == 415
    r = client.patch(url, content=bytes(2000), headers={**TUS, **octet, "Upload-Offset": "0"})
    assert r.status_code in (413, 415)
    r = client.post("/v1/uploads", headers={**TUS, "Upload-Length": str(stack.settings.max_upload_bytes + 1)})
    assert r.status_code == 413
    assert client.post("/v1/uploads", headers=TUS).status_code == 400


def test_a_file_that_is_no_cloud_is_refused_at_its_first_bytes(client):
    url = _create(client, 10_000)
    r = client.patch(url, content=b"GIF89a" + bytes(1000), headers={**TUS, "Upload-Offset": "0",
                                                                   "Content-Type": "application/offset+octet-stream"})
    assert r.status_code == 415 and r.headers["content-type"].startswith("application/problem+json")
    assert client.head(url, headers=TUS).status_code == 404


def test_uploads_belong_to_their_key(stack, client):
    url = _create(client, 1000)
    with stack.client(stack.new_key()) as other:
        assert other.head(url, headers=TUS).status_code == 404
    with stack.client(None) as anonymous:
        assert anonymous.head(url, headers=TUS).status_code == 401


def test_method_override_for_clients_behind_restrictive_proxies(client):
    url = _create(client, 1000)
    r = client.post(url, content=b"ply\n", headers={**TUS, "X-HTTP-Method-Override": "PATCH", "Upload-Offset": "0",
                                                   "Content-Type": "application/offset+octet-stream"})
    assert r.status_code == 204 and r.headers["Upload-Offset"] == "4"
    assert client.post(url, headers={**TUS, "X-HTTP-Method-Override": "DELETE"}).status_code == 204
    assert client.head(url, headers=TUS).status_code == 404


def test_a_broken_cloud_is_rejected_at_the_last_byte_and_nothing_is_kept(stack, client):
    data = ply_bytes(np.random.default_rng(4).normal(size=(1000, 3)), declared=5000)  # header claims more
    clouds, staged = len(stack.stored_clouds()), set(stack.staging_files())
    url = _create(client, len(data))
    r = client.patch(url, content=data, headers={**TUS, "Upload-Offset": "0", "Content-Type": "application/offset+octet-stream"})
    assert r.status_code == 422 and r.json()["type"].endswith("/invalid-cloud")
    assert client.head(url, headers=TUS).status_code == 404
    assert len(stack.stored_clouds()) == clouds and set(stack.staging_files()) <= staged
