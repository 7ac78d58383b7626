"""``graph.json``: the tree skeleton as a rooted graph in the input's coordinates.

The same model is used for reference graphs in evaluation (see ``docs/reference-graph.md``): a
hand-made reference only needs ``nodes`` (``id``, ``xyz``, ``kind``, ``leading_branch``), ``edges``
and ``root``; the other fields have defaults.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from treeskel.schema.geometry import Segment, TrunkMeasures

Vec3 = tuple[float, float, float]


class Node(BaseModel):
    """One skeleton node: a trunk slice or a branch cluster centre."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    id: int = Field(ge=0, description="Unique node id within the graph.")
    xyz: Vec3 = Field(description="Position in the input cloud's coordinates, metres.")
    kind: Literal["trunk", "branch"] = Field(description="Trunk slice or branch node.")
    leading_branch: int | None = Field(
        default=None, ge=1, description="Id of the leading branch the node belongs to; null on the trunk."
    )
    radius: float | None = Field(default=None, ge=0, description="Branch or trunk radius at the node, metres.")
    n_points: int = Field(default=0, ge=0, description="Input points assigned to this node.")


class Edge(BaseModel):
    """A parent-to-child connection."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    source: int = Field(description="Parent node id (closer to the root).")
    target: int = Field(description="Child node id.")
    length: float = Field(ge=0, description="Euclidean distance between the two node positions, metres.")


class LeadingBranch(BaseModel):
    """A subtree attached to the trunk."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    id: int = Field(ge=1, description="Leading-branch id k; its points carry label 10+k.")
    base_node: int = Field(description="The first branch node of the subtree (its parent is a trunk node).")
    n_points: int = Field(default=0, ge=0, description="Input points labelled 10+k.")


class TreeGraph(BaseModel):
    """The skeleton: a tree rooted at the trunk base, positions in the input's frame."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    units: Literal["m"] = "m"
    frame: Literal["input"] = "input"
    transform: list[list[float]] = Field(
        default_factory=lambda: [[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]],
        description="4x4 levelling matrix: input coordinates to the levelled frame (z up, ground at z=0).",
    )
    root: int = Field(description="Id of the root node (the lowest trunk node).")
    nodes: list[Node]
    edges: list[Edge]
    leading_branches: list[LeadingBranch] = Field(default_factory=list)
    segments: list[Segment] = Field(
        default_factory=list, description="Branch segments fork to fork with lengths, diameters and angles (geometry stage)."
    )
    trunk: TrunkMeasures | None = Field(default=None, description="Trunk diameters at 0.5 m and 1.3 m (geometry stage).")

    @model_validator(mode="after")
    def _check_consistent(self) -> TreeGraph:
        if len(self.transform) != 4 or any(len(row) != 4 for row in self.transform):
            raise ValueError("transform must be a 4x4 matrix")
        ids = {n.id for n in self.nodes}
        if len(ids) != len(self.nodes):
            raise ValueError("node ids must be unique")
        if self.nodes and self.root not in ids:
            raise ValueError(f"root {self.root} is not a node id")
        for e in self.edges:
            if e.source not in ids or e.target not in ids:
                raise ValueError(f"edge {e.source}->{e.target} refers to a missing node")
        return self

    def node_index(self) -> dict[int, Node]:
        """Nodes by id."""
        return {n.id: n for n in self.nodes}
