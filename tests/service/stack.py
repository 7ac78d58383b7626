"""A real service stack for the tests: Redis (the one on 127.0.0.1:6379), uvicorn and Celery workers.

Each test session uses its own key prefix and queue (``tstest-<random>``) and its own storage
directory, so it never sees a developer's running service, and deletes its keys at the end.
"""

from __future__ import annotations

import io
import os
import signal
import socket
import subprocess
import sys
import time
import uuid
from pathlib import Path

import httpx
import numpy as np
import redis

from service import keys
from service.settings import Settings

REPO = Path(__file__).resolve().parents[2]
REDIS_URL = os.environ.get("TREESKEL_TEST_REDIS_URL", "redis://127.0.0.1:6379/0")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(predicate, timeout: float, what: str, interval: float = 0.2):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


class Stack:
    """Settings, environment and processes of one test session."""

    def __init__(self, root: Path, **overrides: str) -> None:
        prefix = f"tstest-{uuid.uuid4().hex[:10]}"
        self.env_settings = {
            "TREESKEL_REDIS_URL": REDIS_URL, "TREESKEL_KEY_PREFIX": prefix, "TREESKEL_QUEUE": prefix,
            "TREESKEL_STORAGE_DIR": str(root / "storage"), "TREESKEL_MAX_UPLOAD_BYTES": str(8 * 1024 * 1024),
            "TREESKEL_MAX_POINTS": "400000", "TREESKEL_MAX_JOBS_IN_FLIGHT": "25",
            "TREESKEL_SOFT_TIME_LIMIT": "50", "TREESKEL_HARD_TIME_LIMIT": "55", "TREESKEL_VISIBILITY_TIMEOUT": "60",
            "TREESKEL_LEASE_SECONDS": "5", "TREESKEL_MAX_ATTEMPTS": "2", "TREESKEL_WORKER_HEARTBEAT_SECONDS": "2",
            "TREESKEL_CORS_ORIGINS": '["https://front.example"]',
        }
        self.env_settings.update({f"TREESKEL_{k.upper()}": str(v) for k, v in overrides.items()})
        self.settings = Settings(**{k.removeprefix("TREESKEL_").lower(): v for k, v in self.env_settings.items()
                                    if k != "TREESKEL_CORS_ORIGINS"}, cors_origins=["https://front.example"])
        self.root = root
        self.redis = redis.Redis.from_url(REDIS_URL, decode_responses=True)
        self.env = {**os.environ, **self.env_settings, "OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
        self.env.pop("PROMETHEUS_MULTIPROC_DIR", None)
        self.api: subprocess.Popen | None = None
        self.port = free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.workers: list[Worker] = []

    # -- processes
    def start_api(self) -> None:
        log = open(self.root / "api.log", "ab")
        self.api = subprocess.Popen([sys.executable, "-m", "uvicorn", "service.app:app", "--host", "127.0.0.1",
                                     "--port", str(self.port), "--log-level", "warning"],
                                    cwd=REPO, env=self.env, stdout=log, stderr=subprocess.STDOUT)
        wait_for(self._api_answers, 30, "the API to answer /livez")

    def _api_answers(self) -> bool:
        try:
            return httpx.get(self.base + "/livez", timeout=1).status_code == 200
        except httpx.HTTPError:
            return False

    def start_worker(self, concurrency: int = 2, name: str | None = None, **env: str) -> Worker:
        worker = Worker(self, concurrency, name or f"w{len(self.workers)}-{uuid.uuid4().hex[:6]}",
                        {f"TREESKEL_{k.upper()}": str(v) for k, v in env.items()})
        self.workers.append(worker)
        return worker

    def close(self) -> None:
        for worker in self.workers:
            worker.stop()
        if self.api is not None:
            self.api.terminate()
            self.api.wait(10)
        keys_ = list(self.redis.scan_iter(match=self.settings.key_prefix + ":*", count=1000))
        for i in range(0, len(keys_), 500):
            self.redis.delete(*keys_[i:i + 500])

    # -- helpers
    def new_key(self, name: str | None = None, max_jobs: int | None = None) -> str:
        return keys.create(self.redis, self.settings, name or f"k-{uuid.uuid4().hex[:8]}", max_jobs_in_flight=max_jobs)

    def client(self, token: str | None) -> httpx.Client:
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        return httpx.Client(base_url=self.base, headers=headers, timeout=60)

    def job(self, job_id: str) -> dict[str, str]:
        return self.redis.hgetall(self.settings.key("job", job_id))

    def attempts(self, job_id: str) -> list[dict]:
        import json
        return [json.loads(a) for a in self.redis.lrange(self.settings.key("job", job_id) + ":attempts", 0, -1)]

    def ended_attempts(self, job_id: str, timeout: float = 15) -> list[dict]:
        """The attempts once the last one has its outcome: the worker records it just after the job's
        final state, so a job can read as finished a moment before its attempt log does."""
        return wait_for(lambda: (a := self.attempts(job_id)) and a[-1].get("outcome") and a, timeout,
                        f"the last attempt of job {job_id} to record its outcome", interval=0.1)

    def stored_clouds(self) -> list[Path]:
        return sorted((self.root / "storage" / "clouds").glob("*/*")) if (self.root / "storage" / "clouds").exists() else []

    def staging_files(self) -> list[Path]:
        return sorted((self.root / "storage" / "staging").glob("*"))

    def cloud_records(self) -> int:
        return sum(1 for _ in self.redis.scan_iter(match=self.settings.key("cloud", "*"), count=1000))


class Worker:
    """One ``celery -A worker.app worker`` process (prefork)."""

    def __init__(self, stack: Stack, concurrency: int, name: str, env: dict[str, str]) -> None:
        self.stack, self.name = stack, name
        self.log = stack.root / f"worker-{name}.log"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "celery", "-A", "worker.app", "worker", "--pool=prefork", f"--concurrency={concurrency}",
             "--without-mingle", "--without-gossip", "--loglevel=INFO", "-n", f"{name}@%h"],
            cwd=REPO, env={**stack.env, **env}, stdout=open(self.log, "ab"), stderr=subprocess.STDOUT, start_new_session=True)
        self.hostname = f"{name}@{socket.gethostname()}"
        wait_for(lambda: stack.redis.exists(stack.settings.key("worker", self.hostname)), 60, f"worker {name} heartbeat")

    def children(self) -> list[int]:
        out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(self.proc.pid)], capture_output=True, text=True).stdout
        return [int(p) for p in out.split()]

    def kill_all(self) -> None:
        """SIGKILL the parent and its pool processes: the whole worker vanishes at once."""
        pids = [self.proc.pid, *self.children()]
        os.killpg(self.proc.pid, signal.SIGKILL)
        for pid in pids:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        self.proc.wait(10)
        self.stack.redis.delete(self.stack.settings.key("worker", self.hostname))

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(30)
            except subprocess.TimeoutExpired:
                self.kill_all()


# -- clouds
def ply_bytes(xyz: np.ndarray, rgb: np.ndarray | None = None, declared: int | None = None) -> bytes:
    n = len(xyz)
    props = "property float x\nproperty float y\nproperty float z\n"
    cols = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")]
    if rgb is not None:
        props += "property uchar red\nproperty uchar green\nproperty uchar blue\n"
        cols += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    rec = np.zeros(n, dtype=cols)
    rec["x"], rec["y"], rec["z"] = xyz.T
    if rgb is not None:
        rec["red"], rec["green"], rec["blue"] = rgb.T
    head = f"ply\nformat binary_little_endian 1.0\nelement vertex {declared if declared is not None else n}\n{props}end_header\n"
    return head.encode() + rec.tobytes()


def las_bytes(xyz: np.ndarray, compressed: bool = False) -> bytes:
    import laspy
    header = laspy.LasHeader(point_format=3, version="1.2")
    header.scales = (0.001, 0.001, 0.001)
    header.offsets = xyz.min(axis=0)
    las = laspy.LasData(header)
    las.x, las.y, las.z = xyz.T
    buf = io.BytesIO()
    las.write(buf, do_compress=compressed)
    return buf.getvalue()


_TREES: dict[tuple[int, int], bytes] = {}


def tree_ply(seed: int = 11, n_points: int = 20_000, shift: float = 0.0) -> bytes:
    """A synthetic tree as PLY bytes (xyz float64 + colour, written by treeskel.io)."""
    if (seed, n_points) not in _TREES:
        import tempfile

        from treeskel import io as tio
        from treeskel.synth import SynthParams, make_tree

        tree = make_tree(SynthParams(seed=seed, n_points=n_points))
        with tempfile.TemporaryDirectory() as tmp:
            path = Path(tmp) / "tree.ply"
            tio.write(tree.cloud, path)
            _TREES[(seed, n_points)] = path.read_bytes()
    data = _TREES[(seed, n_points)]
    if shift:
        return _shifted(data, shift)
    return data


def _shifted(data: bytes, shift: float) -> bytes:
    """The same tree moved by ``shift`` metres in x: other bytes, same shape (for distinct uploads)."""
    end = data.index(b"end_header\n") + len(b"end_header\n")
    header = data[:end].decode()
    props = [line.split() for line in header.splitlines() if line.startswith("property")]
    n = int(next(line.split()[2] for line in header.splitlines() if line.startswith("element vertex")))
    kinds = {"float": "<f4", "double": "<f8", "uchar": "u1", "ushort": "<u2", "int": "<i4", "uint": "<u4",
             "float32": "<f4", "float64": "<f8", "uint8": "u1", "int32": "<i4", "uint16": "<u2", "uint32": "<u4"}
    dtype = np.dtype([(p[2], kinds[p[1]]) for p in props])
    rec = np.frombuffer(data[end:end + n * dtype.itemsize], dtype=dtype).copy()
    rec["x"] += shift
    return data[:end] + rec.tobytes() + data[end + n * dtype.itemsize:]
