"""The reader against every real parser-test file in ../shared/data/formats and every tree cloud.

Hostile files can hang or eat memory when read naively, so each format file is read in a child
process with an address-space limit, one file at a time, under a time limit; a child that hangs is
killed and the file fails. The child also reads each file it loaded with an independent reader
(laspy directly for LAS/LAZ, open3d for PLY) so the point count and coordinates are checked, not
just "did not crash".
"""

from __future__ import annotations

import json
import os
import re
import select
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import REPO, SHARED_DATA
from treeskel import io
from treeskel.errors import CloudReadError

pytestmark = pytest.mark.shared_data
FORMATS_DIR = SHARED_DATA / "formats"
TIME_LIMIT_S = 30
MEMORY_LIMIT = 3 << 30

# Files that must be refused with CloudReadError, with a fragment of the expected message.
MUST_FAIL = {
    "las/pdal/las__garbage_nVariableLength.las": "bytes of point data",  # VLR count repaired; body is short
    "las/pdal/las__permutations__1.2-no-points.las": "claims 1,065 points",
    "las/pdal/las__1.2-with-color-clipped.las": "claims 1,065 points",
    "las/pdal/las__no-points.las": "no points",
    "las/laz-perf/no-points-1.3.las": "no points",
    "las/laz-perf/no-points-1.3.laz": "no points",
    # Point-wise (unchunked) LAZ: lazrs panics on it, the header check refuses it first.
    "las/pdal/apps__simple-laszip-compressor-version-1.2r0.laz": "not supported",
    "las/pdal/laz__simple-laszip-compressor-version-1.2r0.laz": "not supported",
    **{f"las/laszip/broken_{k}.laz": "compressed bytes" for k in ("coder", "compressor", "size", "type", "version")},
    "ply/pdal/no_vertex.ply": "no points",
    "ply/pdal/sized_dims.ply": "no 'z'",  # x and y only
    "ply/pdal/unsized_dims.ply": "no 'z'",
    "ply/trimesh/empty.ply": "no points",
    "ply/trimesh/emptyIO__ply_empty_ascii.ply": "no points",
    "ply/trimesh/emptyIO__ply_empty_bin.ply": "no points",
    "ply/trimesh/emptyIO__ply_empty_header.ply": "no points",
}

CHILD = r"""
import json, resource, sys
resource.setrlimit(resource.RLIMIT_AS, (int(sys.argv[1]), int(sys.argv[1])))
import numpy as np
from treeskel import io
from treeskel.errors import CloudReadError
from treeskel.errors import CloudReadError

def independent(path, fmt):
    if fmt in ("las", "laz"):
        import laspy
        las = laspy.read(path)
        return np.column_stack([las.x, las.y, las.z])
    if fmt == "ply":
        import open3d as o3d
        pts = np.asarray(o3d.io.read_point_cloud(path).points)
        return pts if len(pts) else None
    return None

for line in sys.stdin:
    path = line.strip()
    out = {}
    try:
        head = io.read_header(path)
        out["header_count"] = head.point_count
        cloud = io.read(path)
        out.update(ok=True, n=len(cloud), format=cloud.source.format)
        ref = independent(path, cloud.source.format)
        if ref is not None:
            out["ref_n"] = len(ref)
            out["ref_equal"] = bool(len(ref) == len(cloud) and np.allclose(ref, cloud.xyz, rtol=0, atol=1e-6))
    except CloudReadError as err:
        out.update(ok=False, error="CloudReadError", message=str(err))
    except BaseException as err:
        out.update(ok=False, error=type(err).__name__, message=str(err)[:300])
    print("@@result " + json.dumps(out), flush=True)
"""


def _format_files() -> list[str]:
    if not FORMATS_DIR.is_dir():
        return []
    return sorted(
        str(p.relative_to(FORMATS_DIR))
        for p in FORMATS_DIR.rglob("*")
        if p.is_file() and p.suffix.lower() in (".las", ".laz", ".ply")
    )


class Child:
    """One long-lived reader process (imports once); restarted after a file kills or hangs it."""

    def __init__(self) -> None:
        self.proc: subprocess.Popen | None = None
        self.buffer = b""

    def _start(self) -> None:
        env = dict(os.environ, RUST_BACKTRACE="0")
        self.proc = subprocess.Popen(
            [sys.executable, "-c", CHILD, str(MEMORY_LIMIT)],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, env=env, cwd=REPO,
        )  # fmt: skip

    def read(self, path: Path) -> dict:
        if self.proc is None or self.proc.poll() is not None:
            self._start()
        self.proc.stdin.write(f"{path}\n".encode())
        self.proc.stdin.flush()
        fd = self.proc.stdout.fileno()
        # open3d prints warnings on stdout: skip output until the marked result line. The first file
        # also pays for the imports.
        deadline = time.monotonic() + TIME_LIMIT_S + 15
        while time.monotonic() < deadline:
            start = self.buffer.find(b"@@result ")
            end = self.buffer.find(b"\n", start) if start >= 0 else -1
            if end >= 0:
                line, self.buffer = self.buffer[start + 9 : end], self.buffer[end + 1 :]
                return json.loads(line)
            ready, _, _ = select.select([fd], [], [], max(deadline - time.monotonic(), 0.01))
            if ready:
                chunk = os.read(fd, 65536)
                if not chunk:
                    break
                self.buffer += chunk
        self.proc.kill()
        self.proc.wait()
        self.proc, self.buffer = None, b""
        return {"ok": False, "error": "timeout or killed"}

    def close(self) -> None:
        if self.proc is not None:
            self.proc.stdin.close()
            self.proc.wait(timeout=10)


@pytest.fixture(scope="module")
def child(shared_data):
    c = Child()
    yield c
    c.close()


def _independent_count(path: Path) -> int:
    """The declared count, parsed here with a regex/struct (not with treeskel's parser)."""
    head = path.read_bytes()[:4096]
    if head[:4] == b"LASF":
        import struct

        legacy = struct.unpack_from("<I", head, 107)[0]
        if head[25] >= 4:
            return struct.unpack_from("<Q", head, 247)[0] or legacy
        return legacy
    m = re.search(rb"element vertex (\d+)", head)
    return int(m.group(1)) if m else 0


@pytest.mark.parametrize("rel", _format_files() or ["(no shared data)"])
def test_format_file_loads_with_right_count_or_fails_cleanly(rel, child, shared_data):
    path = shared_data / "formats" / rel
    out = child.read(path)
    if rel in MUST_FAIL:
        assert out.get("error") == "CloudReadError", out
        assert MUST_FAIL[rel] in out["message"], out
        assert "\n" not in out["message"]
        return
    assert out.get("ok"), out
    assert out["n"] == out["header_count"] == _independent_count(path)
    if "ref_n" in out:
        assert out["ref_equal"], out
    elif out["format"] in ("las", "laz"):
        pytest.fail(f"laspy could not read {rel}")


def test_known_hostile_list_matches_files(shared_data):
    present = set(_format_files())
    assert set(MUST_FAIL) <= present


# --- tree clouds: every cloud and its ply/ copy give the same points --------------------------


def _tree_pairs() -> list[tuple[str, str]]:
    root = SHARED_DATA / "trees"
    if not root.is_dir():
        return []
    pairs = []
    for copy in sorted(root.glob("*/ply/*.ply")):
        originals = [p for p in copy.parent.parent.iterdir() if p.is_file() and p.stem == copy.stem]
        for original in originals:
            pairs.append((str(original.relative_to(root)), str(copy.relative_to(root))))
        if not originals:
            pairs.append((str(copy.relative_to(root)), str(copy.relative_to(root))))
    return pairs


@pytest.mark.parametrize(("original", "copy"), _tree_pairs() or [("(none)", "(none)")])
def test_tree_cloud_matches_its_ply_copy(original, copy, shared_data):
    a = io.read(shared_data / "trees" / original)
    b = io.read(shared_data / "trees" / copy)
    assert len(a) == len(b) == io.read_header(shared_data / "trees" / copy).point_count
    assert np.allclose(a.xyz, b.xyz, rtol=0, atol=1e-6)
    assert (a.rgb is None) == (b.rgb is None)


def test_every_tree_cloud_is_covered(shared_data):
    clouds = {o for o, _ in _tree_pairs()}
    originals = {c for c in clouds if "/ply/" not in c}
    # Every non-PLY tree cloud has a ply/ copy (README); QSM and validation tables are not clouds.
    assert len(originals) >= 15
    assert {p.split("/")[0] for p in clouds} == {p.name for p in (shared_data / "trees").iterdir() if p.is_dir()}


def test_large_offsets_keep_millimetres(shared_data):
    cloud = io.read(shared_data / "trees" / "pytlidar" / "tree_1.las")
    assert cloud.xyz.dtype == np.float64
    assert np.abs(cloud.xyz[:, 0]).max() > 1e6
    # Recomputed from the raw integers, coordinates agree far below a millimetre.
    import laspy

    las = laspy.read(shared_data / "trees" / "pytlidar" / "tree_1.las")
    assert np.abs(cloud.xyz[:, 0] - (las.X * las.header.scales[0] + las.header.offsets[0])).max() < 1e-6


def _tree_files() -> list[str]:
    root = SHARED_DATA / "trees"
    return sorted(str(p.relative_to(root)) for p in root.rglob("*") if p.is_file()) if root.is_dir() else []


@pytest.mark.parametrize("rel", _tree_files() or ["(none)"])
def test_every_file_in_trees_loads_or_fails_cleanly(rel, shared_data):
    # Besides the clouds, trees/ holds QSM cylinder tables (.csv, .txt, .mat) and validation tables:
    # numeric tables are read like XYZ text, the others must be refused with one clear line.
    path = shared_data / "trees" / rel
    try:
        cloud = io.read(path)
    except CloudReadError as err:
        assert "\n" not in str(err)
        assert not rel.endswith((".ply", ".las", ".laz", ".xyz", ".asc")), err
        return
    assert len(cloud) == io.read_header(path).point_count


def test_lazrs_panic_becomes_a_read_error(shared_data, monkeypatch):
    # Without the header check, lazrs panics on point-wise LAZ; pyo3 raises that as PanicException, a
    # BaseException (not an Exception). The reader must still turn it into one CloudReadError line.
    from treeskel.io import las_header

    monkeypatch.setattr(las_header, "check_laszip", lambda *args: {})
    monkeypatch.setenv("RUST_BACKTRACE", "0")
    path = shared_data / "formats" / "las" / "pdal" / "laz__simple-laszip-compressor-version-1.2r0.laz"
    with pytest.raises(CloudReadError, match="corrupt or unreadable file") as info:
        io.read(path)
    assert not isinstance(info.value.__cause__, Exception)  # it really was a BaseException
