"""Read speed and peak memory of treeskel.io.read on large generated files.

Writes a 10M-point binary PLY (x y z double + rgb) and LAS (1.4 point format 7), and a 1M-line XYZ
text file, into a temporary directory (deleted afterwards), then reads each one several times, every
read in a fresh child process whose peak RSS (VmHWM, reset after the imports) belongs to that read alone. Prints the
median read time, the child's peak RSS minus its RSS after imports, and the size of the returned
arrays: a good reader's extra memory is close to the arrays' own size.

Usage::

    .venv/bin/python bench/bench_read.py [--points 10000000] [--runs 3] [--laz]
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

CHILD = r"""
import json, resource, sys, time
from treeskel import io

def status_kb(key):
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith(key + ":"))

# Forget the import-time peak: from here VmHWM is the peak of the read alone.
with open("/proc/self/clear_refs", "w") as f:
    f.write("5")
base = status_kb("VmRSS")
t = time.perf_counter()
cloud = io.read(sys.argv[1])
dt = time.perf_counter() - t
peak = status_kb("VmHWM")
arrays = cloud.xyz.nbytes + sum(a.nbytes for a in (cloud.rgb, cloud.intensity) if a is not None)
arrays += sum(a.nbytes for a in cloud.extra.values())
print(json.dumps({"seconds": dt, "base_kb": base, "peak_kb": peak, "array_bytes": arrays, "n": len(cloud)}))
"""


def make_cloud(n: int, seed: int = 0):
    from treeskel.cloud import Cloud

    rng = np.random.default_rng(seed)
    xyz = rng.uniform(0, 20, size=(n, 3)) + [512345.0, 5412345.0, 300.0]
    rgb = rng.integers(0, 256, size=(n, 3), dtype=np.uint8)
    return Cloud(xyz, rgb=rgb)


def run_child(path: Path) -> dict:
    out = subprocess.run([sys.executable, "-c", CHILD, str(path)], capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def bench(path: Path, runs: int) -> None:
    results = [run_child(path) for _ in range(runs)]
    seconds = statistics.median(r["seconds"] for r in results)
    extra_mb = statistics.median((r["peak_kb"] - r["base_kb"]) / 1024 for r in results)
    arrays_mb = results[0]["array_bytes"] / 2**20
    size_mb = path.stat().st_size / 2**20
    print(
        f"{path.name:<14} {results[0]['n']:>11,} pts  file {size_mb:8.1f} MB  read {seconds:6.2f} s (median of {runs})  "
        f"peak RSS above post-import RSS {extra_mb:8.1f} MB  arrays {arrays_mb:8.1f} MB  ratio {extra_mb / arrays_mb:4.2f}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--points", type=int, default=10_000_000)
    parser.add_argument("--xyz-lines", type=int, default=1_000_000)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--laz", action="store_true", help="also write and read a LAZ file (slow to write)")
    args = parser.parse_args()

    from treeskel import io

    with tempfile.TemporaryDirectory(prefix="treeskel-bench-") as tmp:
        tmp = Path(tmp)
        cloud = make_cloud(args.points)
        targets = [tmp / "cloud.ply", tmp / "cloud.las"] + ([tmp / "cloud.laz"] if args.laz else [])
        for path in targets:
            t = time.perf_counter()
            io.write(cloud, path)
            print(f"wrote {path.name} in {time.perf_counter() - t:.1f} s", flush=True)
        small = make_cloud(args.xyz_lines, seed=1)
        text = tmp / "cloud.xyz"
        np.savetxt(text, np.column_stack([small.xyz, small.rgb]), fmt="%.4f %.4f %.4f %d %d %d")
        del cloud, small
        for path in [*targets, text]:
            bench(path, args.runs)


if __name__ == "__main__":
    main()
