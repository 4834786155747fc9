"""Why a perception profile cannot be built (raised by ``graph.perception.profiles`` and the model
adapters of ``graph.perception.models``, which both import them from here)."""

from __future__ import annotations


class MissingWeightsError(FileNotFoundError):
    """A model profile names a weight directory that does not exist (or none at all)."""


class ProfileUnavailableError(ValueError):
    """A profile this machine cannot run: a package of the ``models`` profile is not installed, or the
    configured torch device is not available."""
