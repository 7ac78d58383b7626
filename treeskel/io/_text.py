"""Fast parsing of whitespace- or comma-separated numeric rows, block by block.

``np.loadtxt`` and ``np.genfromtxt`` parse one row at a time in Python-visible steps and are slow for
millions of lines; here each block of whole lines goes through one ``np.fromstring`` call, and a
block whose value count does not match its line count is examined line by line only to name the
offending line in the error.
"""

from __future__ import annotations

import warnings
from collections.abc import Iterator
from typing import BinaryIO

import numpy as np

from treeskel.errors import CloudReadError

BLOCK_BYTES = 8 << 20
# No point row is this long; a longer "line" is binary data or a hostile file (and would make the
# block reader re-copy a growing buffer).
MAX_LINE_BYTES = 1 << 20
# Commas, semicolons and tabs all separate values; np.fromstring only needs one separator.
_TO_SPACE = bytes.maketrans(b",;\t\r", b"    ")


def split_tokens(line: bytes) -> list[bytes]:
    return line.translate(_TO_SPACE).split()


def _parse_all(data: bytes) -> np.ndarray | None:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            return np.fromstring(data.translate(_TO_SPACE), dtype=np.float64, sep=" ")
    except (ValueError, DeprecationWarning):
        return None


def _parse_block(lines: list[bytes], ncols: int, name: str, first_line: int) -> np.ndarray:
    values = _parse_all(b" ".join(lines))
    if values is None or values.size != len(lines) * ncols:
        for i, line in enumerate(lines):
            tokens = split_tokens(line)
            if len(tokens) != ncols:
                raise CloudReadError(f"{name}: line {first_line + i} has {len(tokens)} values, expected {ncols}")
            try:
                [float(t) for t in tokens]
            except ValueError:
                raise CloudReadError(f"{name}: line {first_line + i} is not numeric: {line[:60]!r}") from None
        raise CloudReadError(f"{name}: could not parse numeric rows near line {first_line}")
    return values.reshape(len(lines), ncols)


def iter_rows(
    f: BinaryIO,
    ncols: int,
    *,
    name: str,
    skip: int = 0,
    limit: int | None = None,
    first_line: int = 1,
    skip_comments: bool = False,
) -> Iterator[np.ndarray]:
    """Yield float64 blocks of shape (k, ncols) from the current position of ``f``.

    Blank lines are ignored. ``skip`` non-blank lines are passed over first (PLY elements stored before
    the vertices); at most ``limit`` rows are returned. ``first_line`` is the file line number of the
    current position, used in error messages.
    """
    remaining = limit
    line_no = first_line
    tail = b""
    while remaining is None or remaining > 0:
        chunk = f.read(BLOCK_BYTES)
        if chunk:
            buf = tail + chunk
            cut = buf.rfind(b"\n")
            if cut < 0:
                if len(buf) > MAX_LINE_BYTES:
                    raise CloudReadError(f"{name}: line {line_no} is longer than {MAX_LINE_BYTES:,} bytes")
                tail = buf
                continue
            block, tail = buf[: cut + 1], buf[cut + 1 :]
        else:
            block, tail = tail, b""
            if not block:
                return
        n_lines = block.count(b"\n") + (0 if block.endswith(b"\n") else 1)
        if not skip and (remaining is None or remaining >= n_lines):
            # Fast path: one parse of the whole block; blank lines, comments and bad rows make the
            # count disagree and fall through to the line-by-line path below.
            values = _parse_all(block)
            if values is not None and values.size == n_lines * ncols:
                line_no += n_lines
                if remaining is not None:
                    remaining -= n_lines
                yield values.reshape(n_lines, ncols)
                if not chunk:
                    return
                continue
        raw_lines = block.split(b"\n")
        if block.endswith(b"\n"):
            raw_lines.pop()
        start_line = line_no
        line_no += len(raw_lines)
        lines = [ln for ln in raw_lines if ln.strip()]
        if skip_comments and (b"#" in block or b"//" in block):
            lines = [ln for ln in lines if not ln.lstrip().startswith((b"#", b"//"))]
        if skip:
            used = min(skip, len(lines))
            lines = lines[used:]
            skip -= used
        if remaining is not None and len(lines) > remaining:
            lines = lines[:remaining]
        if lines:
            if remaining is not None:
                remaining -= len(lines)
            yield _parse_block(lines, ncols, name, start_line)
        if not chunk:
            return


def count_lines(f: BinaryIO) -> int:
    """Non-blank lines from the current position (cheap: counts newlines block by block)."""
    total = 0
    last = b""
    while True:
        chunk = f.read(BLOCK_BYTES)
        if not chunk:
            break
        total += chunk.count(b"\n")
        last = chunk
    if last and not last.endswith(b"\n"):
        total += 1
    return total
