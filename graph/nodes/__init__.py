"""The registered nodes and the default topology of the four subgraphs.

Importing this package registers every node in :data:`graph.topology.REGISTRY`.
"""

from __future__ import annotations

from graph.nodes import initialization, navigation, recovery, termination
from graph.topology import ParentRoute, Topology

__all__ = ["default_topology", "initialization", "navigation", "recovery", "termination"]


def default_topology() -> Topology:
    """The paper's graph: initialization -> navigation (one decision step) <-> recovery -> termination."""
    return Topology(
        subgraphs={
            "initialization": [
                "parse_instruction",
                "align_entities",
                "initial_scan",
                "initial_orientation",
                "commit_map_init",
            ],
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
            "initialization": ParentRoute(
                "initialization", "after_initialization", ("navigation", "termination")
            ),
            "navigation": ParentRoute(
                "navigation", "after_navigation", ("navigation", "recovery", "termination")
            ),
            "recovery": ParentRoute("recovery", "after_recovery", ("navigation", "recovery", "termination")),
        },
    )
