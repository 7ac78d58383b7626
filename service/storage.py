"""Where clouds, unfinished uploads and results live: a small interface and its local-directory backend.

The API and the workers only use :class:`Storage`; messages carry ids, never bytes. The local
backend suits one machine or a shared (NFS) directory. An S3-compatible backend implements the same
methods: ``staging`` is a local temporary file uploaded by ``commit``, ``local_copy`` downloads to a
temporary file, ``put_dir`` uploads the worker's result files, ``open`` streams an object.

Keys are ``/``-separated relative paths such as ``clouds/<id>/cloud.ply`` or ``results/<job>/graph.json``.

Examples
--------
>>> import tempfile
>>> s = LocalStorage(tempfile.mkdtemp())
>>> tmp = s.staging("x")
>>> _ = tmp.write_bytes(b"abc")
>>> s.commit(tmp, "clouds/1/cloud.ply")
>>> s.open("clouds/1/cloud.ply").read()
b'abc'
"""

from __future__ import annotations

import os
import shutil
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import BinaryIO, Protocol


class Storage(Protocol):
    def staging(self, name: str) -> Path: ...
    def commit(self, staged: Path, key: str) -> None: ...
    def exists(self, key: str) -> bool: ...
    def size(self, key: str) -> int: ...
    def open(self, key: str) -> BinaryIO: ...
    def local_path(self, key: str) -> Path | None: ...
    def local_copy(self, key: str) -> Iterator[Path]: ...
    def put_dir(self, directory: Path, prefix: str) -> None: ...
    def delete(self, key: str) -> None: ...
    def delete_prefix(self, prefix: str) -> None: ...
    def writable(self) -> bool: ...


class LocalStorage:
    """Storage in a directory (``TREESKEL_STORAGE_DIR``), shared by the API and the workers."""

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root).resolve()
        (self.root / "staging").mkdir(parents=True, exist_ok=True)

    def _path(self, key: str) -> Path:
        path = (self.root / key).resolve()
        if self.root not in path.parents:
            raise ValueError(f"storage key escapes the storage root: {key!r}")
        return path

    def staging(self, name: str) -> Path:
        """A fresh local file path for data being received (same filesystem as the objects, so commit is a rename)."""
        return self.root / "staging" / f"{name}.{uuid.uuid4().hex}.part"

    def commit(self, staged: Path, key: str) -> None:
        target = self._path(key)
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(staged, target)

    def exists(self, key: str) -> bool:
        return self._path(key).is_file()

    def size(self, key: str) -> int:
        return self._path(key).stat().st_size

    def open(self, key: str) -> BinaryIO:
        return open(self._path(key), "rb")

    def local_path(self, key: str) -> Path | None:
        """The object's own file when the backend has one (lets the API send it with sendfile)."""
        path = self._path(key)
        return path if path.is_file() else None

    @contextmanager
    def local_copy(self, key: str) -> Iterator[Path]:
        """A local file with the object's bytes for as long as the block runs."""
        path = self._path(key)
        if not path.is_file():
            raise FileNotFoundError(key)
        yield path

    def put_dir(self, directory: Path, prefix: str) -> None:
        """Store every file of ``directory`` under ``prefix``; each file appears whole or not at all."""
        for item in sorted(Path(directory).iterdir()):
            if item.is_file():
                staged = self.staging("put")
                shutil.copyfile(item, staged)
                self.commit(staged, f"{prefix.rstrip('/')}/{item.name}")

    def delete(self, key: str) -> None:
        self._path(key).unlink(missing_ok=True)

    def delete_prefix(self, prefix: str) -> None:
        path = self._path(prefix.rstrip("/"))
        if path.is_dir():
            shutil.rmtree(path, ignore_errors=True)
        else:
            path.unlink(missing_ok=True)

    def writable(self) -> bool:
        probe = self.root / "staging" / f"probe.{uuid.uuid4().hex}"
        try:
            probe.write_bytes(b"ok")
            probe.unlink()
            return True
        except OSError:
            return False

    def sweep_staging(self, older_than_seconds: float, now: float) -> int:
        """Delete staging files older than the given age (abandoned uploads); returns how many."""
        removed = 0
        for item in (self.root / "staging").iterdir():
            try:
                if now - item.stat().st_mtime > older_than_seconds:
                    item.unlink()
                    removed += 1
            except OSError:
                continue
        return removed


def make_storage(storage_dir: str | os.PathLike) -> LocalStorage:
    """The storage backend for the settings (local directory; an ``s3://`` URL would select S3 here)."""
    return LocalStorage(storage_dir)
