"""Pydantic models of everything treeskel returns: the result contract.

These are the only library objects the service imports. They depend on pydantic alone.

- :class:`TreeGraph` is ``graph.json``: the skeleton in the input's coordinates.
- :class:`RunReport` is ``result.json``: parameters, model versions, counts, warnings, timings.
"""

from treeskel.schema.geometry import Segment, TrunkMeasures
from treeskel.schema.graph import Edge, LeadingBranch, Node, TreeGraph
from treeskel.schema.pruning import PruningCandidate, PruningReport, RuleHit
from treeskel.schema.report import ModelInfo, RunReport, StageTiming

__all__ = [
    "Edge",
    "LeadingBranch",
    "ModelInfo",
    "Node",
    "PruningCandidate",
    "PruningReport",
    "RuleHit",
    "RunReport",
    "Segment",
    "StageTiming",
    "TreeGraph",
    "TrunkMeasures",
]
