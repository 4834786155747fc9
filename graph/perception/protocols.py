"""One small protocol per perception capability (graph/README.md §3, §5).

Backends receive the :class:`graph.env.Observation` the environment produced (only ``rgb`` is
always present; simulator depth, pose and instance labels only in the profiles allowed to see
them) and return the dataclasses of :mod:`graph.perception.types`. Every call of a backend goes
through :mod:`graph.tracing` (see :class:`graph.perception.profiles.PerceptionStack`).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from graph.env import Observation
from graph.perception.types import DescriptorMap, GeometryResult, Instance, RelevanceMap


@runtime_checkable
class GeometryBackend(Protocol):
    """rgb -> depth, points, confidence [, pose]."""

    name: str

    def reconstruct(self, obs: Observation, frame_index: int) -> GeometryResult: ...


@runtime_checkable
class DescriptorBackend(Protocol):
    """rgb -> L2-normalised dense features, shared by registration filtering and visual references."""

    name: str

    def describe(self, rgb: NDArray[np.uint8]) -> DescriptorMap: ...


@runtime_checkable
class DetectorBackend(Protocol):
    """rgb, phrases -> instances with masks, scores and the phrase each answers."""

    name: str

    def detect(self, obs: Observation, phrases: Sequence[str]) -> list[Instance]: ...


@runtime_checkable
class RelevanceBackend(Protocol):
    """rgb, text -> dense relevance in [0, 1] over valid pixels, zeroed when not discriminative."""

    name: str

    def relevance(
        self, obs: Observation, text: str, valid: NDArray[np.bool_] | None = None
    ) -> RelevanceMap: ...


@runtime_checkable
class RegionBackend(Protocol):
    """rgb, region phrase -> probability that the agent is inside the region."""

    name: str

    def region_probability(self, obs: Observation, region: str) -> float: ...
