"""The paper's nodes and routers (:func:`default_library`) and the default topology of the subgraphs."""

from __future__ import annotations

from graph import routing
from graph.nodes import initialization, navigation, recovery, termination, verification
from graph.topology import NodeLibrary, Route, Topology

__all__ = [
    "default_library",
    "default_topology",
    "initialization",
    "navigation",
    "recovery",
    "termination",
    "verification",
]


def default_library() -> NodeLibrary:
    """The nodes of the subgraph modules and the parent routers (``graph.routing``)."""
    return NodeLibrary().with_modules(
        initialization, navigation, recovery, termination, verification, routing
    )


def default_topology() -> Topology:
    """The paper's graph: instruction -> initialization -> navigation (one decision step) <->
    recovery -> termination. The instruction's decomposition is a subgraph of its own (part of the
    paper's initialization) so that its result is checkpointed before anything else runs: a resume
    never asks a language model again."""
    return Topology(
        subgraphs={
            "instruction": ["parse_instruction", "align_entities"],
            "initialization": ["initial_scan", "initial_orientation", "commit_map_init"],
            "navigation": [
                "observe",
                "geometry",
                "perceive",
                "fuse_map",
                "track_constraints",
                "plan",
                "act",
                "monitor",
                "commit_map",
            ],
            "recovery": ["recovery_level", "recovery_execute", "recovery_check", "commit_map_recovery"],
            "termination": ["refine_target", "finalize"],
        },
        routes={
            "instruction": Route(
                "instruction", "after_instruction", {"parsed": "initialization", "invalid": "termination"}
            ),
            "initialization": Route(
                "initialization", "after_initialization", {"ready": "navigation", "failed": "termination"}
            ),
            "navigation": Route(
                "navigation",
                "after_navigation",
                {
                    "continue": "navigation",
                    "failure": "recovery",
                    "stop": "termination",
                    "budget": "termination",
                },
            ),
            "recovery": Route(
                "recovery",
                "after_recovery",
                {
                    "recovered": "navigation",
                    "retry": "recovery",
                    "unrecoverable": "termination",
                    "budget": "termination",
                },
            ),
        },
        entry="instruction",
    )
