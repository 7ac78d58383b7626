"""PLY header parsing: elements, properties and their types, and where the vertex records start.

Every size the header claims is checked against the file size; elements with list properties stored
before the vertices are walked record by record (bounded by the file size) to find the vertex offset.
"""

from __future__ import annotations

import mmap
import struct
from dataclasses import dataclass, field

import numpy as np

from treeskel.errors import CloudReadError
from treeskel.io._base import field_roles

MAGIC = b"ply"
MAX_HEADER_BYTES = 1 << 20
TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2", "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
    # Not in the PLY spec but written by some tools (pyntcloud writes numpy bools as one byte).
    "bool": "u1", "int64": "i8", "uint64": "u8",
}  # fmt: skip
STRUCT_CODES = {
    "i1": "b",
    "u1": "B",
    "i2": "h",
    "u2": "H",
    "i4": "i",
    "u4": "I",
    "i8": "q",
    "u8": "Q",
    "f4": "f",
    "f8": "d",
}
ENCODINGS = {"ascii": "", "binary_little_endian": "<", "binary_big_endian": ">"}
COLOUR_NAMES = {
    "red": 0, "green": 1, "blue": 2, "r": 0, "g": 1, "b": 2,
    "diffuse_red": 0, "diffuse_green": 1, "diffuse_blue": 2,
}  # fmt: skip
IGNORED_NAMES = {"alpha", "diffuse_alpha", "a"}
INTENSITY_NAMES = {"intensity", "scalar_intensity"}


@dataclass
class Property:
    name: str
    type: str  # PLY type name as written
    list_count: str | None = None  # PLY type of a list's length, None for a scalar

    @property
    def is_list(self) -> bool:
        return self.list_count is not None


@dataclass
class Element:
    name: str
    count: int
    props: list[Property] = field(default_factory=list)


@dataclass
class PlyHeader:
    encoding: str
    version: str
    elements: list[Element]
    body_start: int
    comments: list[str]


def sniff(head: bytes) -> bool:
    return head[:3] == MAGIC and head[3:4] in (b"\n", b"\r", b" ", b"\t")


def parse_header(path: str, name: str, size: int) -> PlyHeader:
    with open(path, "rb") as f:
        buf = f.read(min(size, MAX_HEADER_BYTES))
    if not sniff(buf[:8]):
        raise CloudReadError(f"{name}: not a PLY file (does not start with 'ply')")
    end = buf.find(b"end_header")
    while end > 0 and buf[end - 1 : end] not in (b"\n", b"\r"):
        end = buf.find(b"end_header", end + 1)
    if end < 0:
        if size > MAX_HEADER_BYTES:
            raise CloudReadError(f"{name}: PLY header longer than {MAX_HEADER_BYTES} bytes")
        raise CloudReadError(f"{name}: PLY header has no end_header line")
    nl = buf.find(b"\n", end)
    body_start = len(buf) if nl < 0 else nl + 1
    text = buf[:end].decode("latin-1").replace("\r", "\n")
    encoding = version = None
    elements: list[Element] = []
    comments: list[str] = []
    for line in text.split("\n")[1:]:
        tokens = line.split()
        if not tokens:
            continue
        kw = tokens[0]
        if kw in ("comment", "obj_info"):
            comments.append(line.strip()[len(kw) :].strip())
        elif kw == "format":
            if len(tokens) < 2 or tokens[1] not in ENCODINGS:
                raise CloudReadError(f"{name}: unknown PLY format line {line.strip()!r}")
            encoding, version = tokens[1], (tokens[2] if len(tokens) > 2 else "1.0")
        elif kw == "element":
            if len(tokens) != 3 or not tokens[2].isdigit():
                raise CloudReadError(f"{name}: bad PLY element line {line.strip()!r}")
            elements.append(Element(tokens[1], int(tokens[2])))
        elif kw == "property":
            if not elements:
                raise CloudReadError(f"{name}: PLY property before any element")
            if len(tokens) == 5 and tokens[1] == "list":
                elements[-1].props.append(Property(tokens[4], tokens[3], tokens[2]))
            elif len(tokens) == 3:
                elements[-1].props.append(Property(tokens[2], tokens[1]))
            else:
                raise CloudReadError(f"{name}: bad PLY property line {line.strip()!r}")
        else:
            raise CloudReadError(f"{name}: unexpected PLY header line {line.strip()[:60]!r}")
    if encoding is None:
        raise CloudReadError(f"{name}: PLY header has no format line")
    return PlyHeader(encoding, version, elements, body_start, comments[:20])


def record_dtype(el: Element, endian: str, name: str) -> np.dtype:
    fields = []
    for i, p in enumerate(el.props):
        if p.is_list:
            raise CloudReadError(f"{name}: list property {p.name!r} in element {el.name!r} is not supported")
        if p.type not in TYPES:
            raise CloudReadError(f"{name}: unknown PLY type {p.type!r} of property {p.name!r}")
        fields.append((f"p{i}", endian + TYPES[p.type]))
    return np.dtype(fields)


# Elements of varying-length lists are walked in Python; beyond this many records that would take minutes.
MAX_WALKED_RECORDS = 5_000_000


def _skip_uniform_lists(mm, el: Element, offset: int, endian: str, size: int, sizes: list[int]) -> int | None:
    """End offset when the element has one list property whose length is the same in every record
    (triangle faces, the usual case), checked with one vectorised pass; None when it does not apply."""
    lists = [i for i, p in enumerate(el.props) if p.is_list]
    if len(lists) != 1 or el.count == 0:
        return None
    i = lists[0]
    count_type = np.dtype(endian + TYPES[el.props[i].list_count])
    before = sum(sizes[:i])
    if offset + before + count_type.itemsize > size:
        return None
    k = int(np.frombuffer(mm, dtype=count_type, count=1, offset=offset + before)[0])
    if k < 0:
        return None
    record = before + count_type.itemsize + k * sizes[i] + sum(sizes[i + 1 :])
    if offset + el.count * record > size:
        return None
    layout = np.dtype({"names": ["k"], "formats": [count_type], "offsets": [before], "itemsize": record})
    lengths = np.frombuffer(mm, dtype=layout, count=el.count, offset=offset)["k"]
    if not np.all(lengths == k):
        return None
    return offset + el.count * record


def skip_binary_element(path: str, el: Element, offset: int, endian: str, size: int, name: str) -> int:
    """Offset just past an element with list properties, walking its records (bounded by the file size)."""
    for p in el.props:
        for t in (p.type, p.list_count):
            if t is not None and t not in TYPES:
                raise CloudReadError(f"{name}: unknown PLY type {t!r} in element {el.name!r}")
    if el.count > size - offset:
        raise CloudReadError(f"{name}: element {el.name!r} claims {el.count:,} records in {size - offset:,} bytes")
    sizes = [np.dtype(TYPES[p.type]).itemsize for p in el.props]
    counts = [None if p.list_count is None else endian + STRUCT_CODES[TYPES[p.list_count]] for p in el.props]
    with open(path, "rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        end = _skip_uniform_lists(mm, el, offset, endian, size, sizes)
        if end is not None:
            return end
        if el.count > MAX_WALKED_RECORDS:
            raise CloudReadError(
                f"{name}: {el.count:,} variable-length {el.name!r} records before the vertices (limit {MAX_WALKED_RECORDS:,})"
            )
        for _ in range(el.count):
            for item, ct in zip(sizes, counts, strict=True):
                if ct is None:
                    offset += item
                    continue
                width = struct.calcsize(ct)
                if offset + width > size:
                    raise CloudReadError(f"{name}: truncated in element {el.name!r}")
                (k,) = struct.unpack_from(ct, mm, offset)
                if k < 0:
                    raise CloudReadError(f"{name}: negative list length in element {el.name!r}")
                offset += width + k * item
            if offset > size:
                raise CloudReadError(f"{name}: truncated in element {el.name!r}")
    return offset


def vertex_element(h: PlyHeader, name: str) -> tuple[Element, int]:
    """The vertex element and its index, or the "no points" error."""
    for i, el in enumerate(h.elements):
        if el.name == "vertex":
            if el.count == 0:
                raise CloudReadError(f"{name}: no points")
            return el, i
    raise CloudReadError(f"{name}: no points (the PLY file has no vertex element)")


def roles(el: Element, name: str) -> tuple[list[int], list[int] | None, int | None, dict[str, int]]:
    """Which property index holds x/y/z, r/g/b, intensity and each extra field."""
    return field_roles(
        [p.name for p in el.props], colour_names=COLOUR_NAMES, intensity_names=INTENSITY_NAMES,
        ignored=IGNORED_NAMES, missing=lambda axis: f"{name}: PLY vertex element has no {axis!r} property",
    )


def vertex_offset(path: str, h: PlyHeader, index: int, size: int, name: str) -> int:
    endian = ENCODINGS[h.encoding]
    offset = h.body_start
    for el in h.elements[:index]:
        if el.count == 0:
            continue
        if any(p.is_list for p in el.props):
            offset = skip_binary_element(path, el, offset, endian, size, name)
        else:
            offset += el.count * record_dtype(el, endian, name).itemsize
        if offset > size:
            raise CloudReadError(f"{name}: element {el.name!r} extends past the end of the file")
    return offset
