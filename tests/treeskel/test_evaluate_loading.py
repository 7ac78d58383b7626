"""Reading graph files (JSON and hand-made CSV tables) and label files for evaluation."""

from __future__ import annotations

import numpy as np
import pytest

from tests.treeskel.test_evaluate_graphs import orchard_tree
from treeskel.errors import ReferenceFormatError
from treeskel.evaluate import evaluate, load_graph, load_labels, reduce_to_forks


def as_csv(graph, sep=",") -> str:
    parent = {e.target: e.source for e in graph.edges}
    rows = [sep.join(["id", "x", "y", "z", "parent", "leading_branch"])]
    for n in graph.nodes:
        rows.append(sep.join([str(n.id), *(f"{v:.6f}" for v in n.xyz), str(parent.get(n.id, "")), str(n.leading_branch or "")]))
    return "\n".join(rows) + "\n"


@pytest.mark.parametrize("sep", [",", ";", "\t"])
def test_a_csv_table_of_picked_forks_is_a_reference(tmp_path, sep):
    sk = orchard_tree()
    ref = reduce_to_forks(sk)
    path = tmp_path / "reference.csv"
    path.write_text(as_csv(ref, sep))
    table = load_graph(path)
    assert table.root == ref.root and len(table.nodes) == len(ref.nodes)
    assert {n.id: n.leading_branch for n in table.nodes} == {n.id: n.leading_branch for n in ref.nodes}
    report = evaluate(sk, table)
    assert report.graph.overall.nodes_true_pct == 100 and report.graph.overall.edges_true_pct == 100
    assert [g.group for g in report.graph.groups] == ["trunk", "LB 1", "LB 2", "LB 3"]


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("id,x,y\n0,0,0\n", "missing: z, parent"),
        ("id,x,y,z,parent\n0,0,0,0,\n1,0,0,a,0\n", "line 3: z 'a' is not a number"),
        ("id,x,y,z,parent\n0,0,0,0,\n1,0,0,nan,0\n", "not finite"),
        ("id,x,y,z,parent\n0,0,0,0,\n1,0,0,1,\n", "exactly one row needs an empty parent"),
        ("id,x,y,z,parent\n0,0,0,0,\n1,0,0,1,7\n", "parent 7, which is not a node id"),
        ("id,x,y,z,parent\n0,0,0,0,\n0,0,0,1,0\n", "unique"),
        ("id,x,y,z,parent,kind\n0,0,0,0,,stem\n", "line 2: kind"),
        ("", "missing: id"),
    ],
)
def test_bad_tables_name_their_problem(tmp_path, text, message):
    path = tmp_path / "ref.csv"
    path.write_text(text)
    with pytest.raises(ReferenceFormatError, match=message):
        load_graph(path)


def test_label_files_npy_npz_and_cloud(tmp_path):
    from treeskel.cloud import Cloud
    from treeskel.io import write

    codes = np.array([0, 1, 2, 3, 4, 11, 12], dtype=np.int32)
    np.save(tmp_path / "a.npy", codes)
    np.savez_compressed(tmp_path / "b.npz", labels=codes, other=np.zeros(2))
    write(Cloud(np.arange(21, dtype=float).reshape(7, 3)), str(tmp_path / "c.laz"), fields={"label": codes})
    for name in ("a.npy", "b.npz", "c.laz"):
        assert load_labels(tmp_path / name).tolist() == codes.tolist()


def test_bad_label_files(tmp_path):
    from treeskel.cloud import Cloud
    from treeskel.io import write

    (tmp_path / "broken.npy").write_bytes(b"\x93NUMPY garbage")
    np.save(tmp_path / "obj.npy", np.array([{"a": 1}], dtype=object))
    write(Cloud(np.zeros((3, 3))), str(tmp_path / "nolabel.ply"))
    for name, message in [("broken.npy", "could not be read"), ("obj.npy", "could not be read"),
                          ("nolabel.ply", "no per-point 'label' field"), ("absent.npy", "not found")]:
        with pytest.raises(ReferenceFormatError, match=message):
            load_labels(tmp_path / name)


def test_the_documented_examples_load_and_agree(tmp_path):
    import re
    from pathlib import Path

    doc = Path(__file__).resolve().parents[2] / "docs" / "reference-graph.md"
    text = doc.read_text()
    blocks = re.findall(r"^```(\w*)\n(.*?)^```", text, re.S | re.M)
    json_block = next(body for lang, body in blocks if lang == "json")
    csv_block = next(body for lang, body in blocks if body.startswith("id,x,y,z,parent"))
    (tmp_path / "ref.json").write_text(json_block)
    (tmp_path / "ref.csv").write_text(csv_block)
    a, b = load_graph(tmp_path / "ref.json"), load_graph(tmp_path / "ref.csv")
    assert [(n.id, n.xyz, n.kind, n.leading_branch) for n in a.nodes] == [(n.id, n.xyz, n.kind, n.leading_branch) for n in b.nodes]
    assert sorted((e.source, e.target) for e in a.edges) == sorted((e.source, e.target) for e in b.edges)
    assert evaluate(a, b).graph.overall.nodes_true_pct == 100
