"""The parent routers (paper eq. graph_transition) and their declared outcomes.

A router does not decide anything by itself: the nodes of a subgraph run say what happened by
setting ``signal`` (declared with ``@node(emits=...)``); the router turns it into one of its
declared outcomes (its ``default`` when no node set one) and the topology's route table maps the
outcome to the subgraph that runs next (``graph.nodes.default_topology``). A plugin declares its own
router with :func:`graph.topology.router` as a module-level name (the node library finds it there).
"""

from __future__ import annotations

from typing import Literal

from graph.topology import RouterSpec, router

AfterInstruction = Literal["parsed", "invalid"]
AfterInitialization = Literal["ready", "failed"]
AfterNavigation = Literal["continue", "failure", "stop", "budget"]
AfterRecovery = Literal["recovered", "retry", "unrecoverable", "budget"]
AfterVerification = Literal["confirmed", "rejected"]

AFTER_INSTRUCTION = router(
    "after_instruction",
    AfterInstruction,
    "parsed",
    "parsed: the instruction decomposed into sub-instructions; invalid: nothing to follow",
)
AFTER_INITIALIZATION = router(
    "after_initialization",
    AfterInitialization,
    "ready",
    "ready: metric scale and the initial map are valid; failed: no valid scale",
)
AFTER_NAVIGATION = router(
    "after_navigation",
    AfterNavigation,
    "continue",
    "continue: another decision step; failure: the failure monitor fired; stop: STOP at the final "
    "target; budget: the action budget is spent",
)
AFTER_RECOVERY = router(
    "after_recovery",
    AfterRecovery,
    "recovered",
    "recovered: a reachable waypoint again; retry: the next level; unrecoverable: R_max attempts "
    "spent; budget: the action budget is spent",
)
AFTER_VERIFICATION = router(
    "after_verification",
    AfterVerification,
    "confirmed",
    "confirmed: the STOP stands; rejected: keep navigating",
)

__all__ = [
    "AFTER_INITIALIZATION",
    "AFTER_INSTRUCTION",
    "AFTER_NAVIGATION",
    "AFTER_RECOVERY",
    "AFTER_VERIFICATION",
    "AfterInitialization",
    "AfterInstruction",
    "AfterNavigation",
    "AfterRecovery",
    "RouterSpec",
]
