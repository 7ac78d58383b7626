"""GLB (binary glTF 2.0) export of a result: skeleton lines, labelled points, cut markers.

Written with numpy, json and struct only. The scene is what three.js' stock ``GLTFLoader`` loads:

- ``points``: a POINTS primitive with ``COLOR_0`` (label colours, as in the PNG preview) and a
  custom ``_BRANCH_ID`` attribute (float; the leading-branch id, 0 off the leading branches; three.js
  exposes it as ``geometry.attributes._branch_id``);
- ``skeleton``: a LINES primitive over the graph nodes (one line per edge);
- ``cuts``: small octahedra at the pruning cuts, red for this season, orange for deferred ones.

glTF is y-up in metres; the scene is the levelled frame (z up in treeskel) turned y-up, with the
trunk base moved to the origin so float32 keeps millimetres at UTM offsets. The way back to the
input frame is in ``scenes[0].extras``: ``offset`` (levelled coordinates of the origin) and
``transform`` (the 4x4 input-to-levelled matrix).
"""

from __future__ import annotations

import json
import struct
from pathlib import Path

import numpy as np

from treeskel import labels as L
from treeskel.errors import TreeskelError
from treeskel.render.colours import label_colours
from treeskel.render.png import _cut_arrays
from treeskel.schema import TreeGraph

GLB_MAGIC = 0x46546C67  # b"glTF"
CHUNK_JSON = 0x4E4F534A
CHUNK_BIN = 0x004E4942
FLOAT, UINT32 = 5126, 5125
ARRAY_BUFFER, ELEMENT_ARRAY_BUFFER = 34962, 34963
POINTS, LINES, TRIANGLES = 0, 1, 4
_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}
_SIZES = {FLOAT: 4, UINT32: 4, 5123: 2, 5121: 1, 5122: 2, 5120: 1}

# z-up (treeskel levelled) -> y-up (glTF): x stays, y' = z, z' = -y
_Y_UP = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])


def _octahedron(size: float) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (24, 3) and flat normals (24, 3) of an octahedron, one triangle per face."""
    v = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float) * size
    faces = [(0, 2, 4), (2, 1, 4), (1, 3, 4), (3, 0, 4), (2, 0, 5), (1, 2, 5), (3, 1, 5), (0, 3, 5)]
    tri = np.array([[v[a], v[b], v[c]] for a, b, c in faces])
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return tri.reshape(-1, 3), np.repeat(n, 3, axis=0)


class _Writer:
    def __init__(self):
        self.blob = bytearray()
        self.views: list[dict] = []
        self.accessors: list[dict] = []

    def add(self, data: np.ndarray, kind: str, target: int | None = None, minmax: bool = False) -> int:
        comp = UINT32 if data.dtype.kind in "ui" else FLOAT
        arr = np.ascontiguousarray(data, dtype="<u4" if comp == UINT32 else "<f4")
        while len(self.blob) % 4:
            self.blob.append(0)
        view = {"buffer": 0, "byteOffset": len(self.blob), "byteLength": arr.nbytes}
        if target is not None:
            view["target"] = target
        self.blob.extend(arr.tobytes())
        self.views.append(view)
        acc = {"bufferView": len(self.views) - 1, "componentType": comp, "count": int(len(arr)), "type": kind}
        if minmax and len(arr):
            flat = arr.reshape(len(arr), -1)
            acc["min"] = [float(x) for x in flat.min(axis=0)]
            acc["max"] = [float(x) for x in flat.max(axis=0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1


def export(
    xyz: np.ndarray | None,
    labels: np.ndarray | None,
    graph: TreeGraph,
    path: str | Path,
    cuts=None,
    *,
    branch_id: np.ndarray | None = None,
    max_points: int = 1_000_000,
    marker_size: float = 0.03,
) -> Path:
    """Write a GLB scene of a result.

    Parameters
    ----------
    xyz : ndarray of shape (n, 3) or None
        Points in the input frame; None for a skeleton-only scene.
    labels : ndarray of shape (n,) or None
        Label codes, for ``COLOR_0`` (grey without).
    graph : TreeGraph
        The skeleton, input frame; its ``transform`` levels the scene.
    path : str or Path
        Output ``.glb`` path.
    cuts : PruningReport, list of PruningCandidate or ndarray (k, 3), optional
        Cuts to mark.
    branch_id : ndarray of shape (n,), optional
        Per-point ``_BRANCH_ID``; defaults to the leading-branch id from ``labels``.
    max_points : int
        Larger clouds are thinned by a fixed-seed random subset.
    marker_size : float
        Half-size of the cut markers, m.

    Returns
    -------
    Path
        The written file.

    Examples
    --------
    >>> import tempfile, os
    >>> from treeskel.pruning.examples import sprout_tree
    >>> out = export(None, None, sprout_tree(), os.path.join(tempfile.mkdtemp(), "t.glb"))
    >>> out.read_bytes()[:4]
    b'glTF'
    """
    transform = np.asarray(graph.transform, dtype=float)
    nodes = graph.node_index()
    ids = [n.id for n in graph.nodes]
    where = {i: k for k, i in enumerate(ids)}
    lev_nodes = np.array([nodes[i].xyz for i in ids], dtype=float).reshape(-1, 3) @ transform[:3, :3].T + transform[:3, 3]
    root = lev_nodes[where[graph.root]] if graph.nodes else np.zeros(3)
    offset = np.array([root[0], root[1], 0.0])

    def scene(p: np.ndarray) -> np.ndarray:
        lev = p @ transform[:3, :3].T + transform[:3, 3]
        return (lev - offset) @ _Y_UP.T

    w = _Writer()
    meshes, children = [], []
    materials = [
        {"name": "points", "pbrMetallicRoughness": {"baseColorFactor": [1, 1, 1, 1], "metallicFactor": 0.0},
         "extensions": {"KHR_materials_unlit": {}}},
        {"name": "skeleton", "pbrMetallicRoughness": {"baseColorFactor": [0.05, 0.05, 0.05, 1], "metallicFactor": 0.0},
         "extensions": {"KHR_materials_unlit": {}}},
    ]
    cut_materials = {
        True: {"name": "cut_selected", "emissiveFactor": [0.6, 0.0, 0.0],
               "pbrMetallicRoughness": {"baseColorFactor": [0.9, 0.05, 0.05, 1], "metallicFactor": 0.0}},
        False: {"name": "cut_deferred", "emissiveFactor": [0.5, 0.25, 0.0],
                "pbrMetallicRoughness": {"baseColorFactor": [1.0, 0.55, 0.0, 1], "metallicFactor": 0.0}},
    }
    if xyz is not None:
        xyz = np.asarray(xyz, dtype=float)
        if xyz.ndim != 2 or xyz.shape[1] != 3:
            raise TreeskelError(f"export needs points of shape (n, 3), got {xyz.shape}")
        if labels is not None and len(labels) != len(xyz):
            raise TreeskelError(f"export got {len(labels)} labels for {len(xyz)} points")
        idx = np.arange(len(xyz))
        if len(xyz) > max_points:
            idx = np.sort(np.random.default_rng(0).choice(len(xyz), max_points, replace=False))
        codes = np.asarray(labels)[idx] if labels is not None else np.full(len(idx), -1)
        bid = (np.asarray(branch_id)[idx] if branch_id is not None else L.leading_id(codes)).astype(np.float32)
        if len(idx):
            attrs = {
                "POSITION": w.add(scene(xyz[idx]), "VEC3", ARRAY_BUFFER, minmax=True),
                "COLOR_0": w.add(label_colours(codes), "VEC3", ARRAY_BUFFER),
                "_BRANCH_ID": w.add(bid, "SCALAR", ARRAY_BUFFER),
            }
            meshes.append({"name": "points", "primitives": [{"attributes": attrs, "mode": POINTS, "material": 0}]})
            children.append({"name": "points", "mesh": len(meshes) - 1})
    if graph.edges:
        pos = w.add(scene(np.array([nodes[i].xyz for i in ids], dtype=float)), "VEC3", ARRAY_BUFFER, minmax=True)
        pairs = np.array([[where[e.source], where[e.target]] for e in graph.edges], dtype=np.uint32).reshape(-1)
        ind = w.add(pairs, "SCALAR", ELEMENT_ARRAY_BUFFER, minmax=True)
        meshes.append({"name": "skeleton", "primitives": [{"attributes": {"POSITION": pos}, "indices": ind,
                                                            "mode": LINES, "material": 1}]})
        children.append({"name": "skeleton", "mesh": len(meshes) - 1,
                         "extras": {"node_ids": [int(i) for i in ids]}})
    cut_xyz, cut_sel, cut_text = _cut_arrays(cuts)
    if len(cut_xyz):
        tri, nrm = _octahedron(marker_size)
        prims = []
        centres = scene(cut_xyz)
        for sel in (True, False):
            m = cut_sel == sel
            if not m.any():
                continue
            materials.append(cut_materials[sel])
            material = len(materials) - 1
            verts = (centres[m][:, None, :] + tri[None]).reshape(-1, 3)
            prims.append({"attributes": {"POSITION": w.add(verts, "VEC3", ARRAY_BUFFER, minmax=True),
                                         "NORMAL": w.add(np.tile(nrm, (int(m.sum()), 1)), "VEC3", ARRAY_BUFFER)},
                          "mode": TRIANGLES, "material": material})
        meshes.append({"name": "cuts", "primitives": prims})
        children.append({"name": "cuts", "mesh": len(meshes) - 1, "extras": {
            "cuts": [{"id": t, "selected": bool(s), "position": [float(v) for v in c]}
                     for t, s, c in zip(cut_text, cut_sel, centres, strict=True)]}})
    gltf = {
        "asset": {"version": "2.0", "generator": "treeskel"},
        "extensionsUsed": ["KHR_materials_unlit"],
        "scene": 0,
        "scenes": [{"name": "tree", "nodes": [0], "extras": {
            "frame": "levelled, y-up, origin at the trunk base", "offset": [float(v) for v in offset],
            "transform": transform.tolist(), "units": "m"}}],
        "nodes": [{"name": "tree", "children": list(range(1, len(children) + 1))}] + children,
        "meshes": meshes,
        "materials": materials,
        "accessors": w.accessors,
        "bufferViews": w.views,
        "buffers": [{"byteLength": len(w.blob)}],
    }
    if not meshes:
        del gltf["meshes"]
        gltf["nodes"][0].pop("children")
    if not w.accessors:
        for key in ("accessors", "bufferViews", "buffers"):
            del gltf[key]
    body = json.dumps(gltf, separators=(",", ":")).encode()
    body += b" " * (-len(body) % 4)
    blob = bytes(w.blob) + b"\x00" * (-len(w.blob) % 4)
    total = 12 + 8 + len(body) + (8 + len(blob) if blob else 0)
    out = struct.pack("<III", GLB_MAGIC, 2, total) + struct.pack("<II", len(body), CHUNK_JSON) + body
    if blob:
        out += struct.pack("<II", len(blob), CHUNK_BIN) + blob
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(out)
    return path


def read(path: str | Path) -> tuple[dict, bytes]:
    """Parse a GLB into its JSON document and binary chunk, checking the container structure.

    Raises
    ------
    TreeskelError
        On a bad magic, version, length or chunk layout.
    """
    data = Path(path).read_bytes()
    if len(data) < 20:
        raise TreeskelError("GLB too short")
    magic, version, length = struct.unpack_from("<III", data, 0)
    if magic != GLB_MAGIC or version != 2 or length != len(data):
        raise TreeskelError(f"bad GLB header: magic {magic:#x}, version {version}, length {length} of {len(data)}")
    jlen, jtype = struct.unpack_from("<II", data, 12)
    if jtype != CHUNK_JSON or jlen % 4 or 20 + jlen > len(data):
        raise TreeskelError("bad GLB JSON chunk")
    doc = json.loads(data[20 : 20 + jlen].decode())
    blob = b""
    off = 20 + jlen
    if off < len(data):
        blen, btype = struct.unpack_from("<II", data, off)
        if btype != CHUNK_BIN or blen % 4 or off + 8 + blen != len(data):
            raise TreeskelError("bad GLB BIN chunk")
        blob = data[off + 8 : off + 8 + blen]
    return doc, blob


def accessor_array(doc: dict, blob: bytes, index: int) -> np.ndarray:
    """The data of one accessor as an array (count, components), after bounds checks."""
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    n = _COMPONENTS[acc["type"]]
    size = _SIZES[acc["componentType"]]
    start = view.get("byteOffset", 0) + acc.get("byteOffset", 0)
    need = acc["count"] * n * size
    if start % size or acc.get("byteOffset", 0) + need > view["byteLength"] or view.get("byteOffset", 0) + view["byteLength"] > len(blob):
        raise TreeskelError(f"accessor {index} runs past its buffer view")
    dtype = {FLOAT: "<f4", UINT32: "<u4", 5123: "<u2", 5121: "u1", 5122: "<i2", 5120: "i1"}[acc["componentType"]]
    return np.frombuffer(blob, dtype=dtype, count=acc["count"] * n, offset=start).reshape(acc["count"], n)
