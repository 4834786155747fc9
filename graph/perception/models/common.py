"""What every model adapter shares: weight directories, devices, lazy imports, frame batches.

Nothing here downloads anything: every ``from_pretrained`` gets a local directory and
``local_files_only=True``. The heavy libraries (transformers, diffusers, vggt) are imported only
when an adapter is built, so :mod:`graph` imports without them.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from numpy.typing import NDArray

from graph.perception.errors import MissingWeightsError, ProfileUnavailableError


def weight_dir(path: str | Path | None, key: str) -> Path:
    """The local weight directory configured as ``backends.<key>``; a clear error if it is not one."""
    if path is None or str(path) == "":
        raise MissingWeightsError(
            f"backends.{key} is not set (a local weight directory; nothing is downloaded)"
        )
    p = Path(path).expanduser()
    if not p.is_dir():
        raise MissingWeightsError(f"backends.{key} = {str(path)!r} does not exist or is not a directory")
    return p


def optional_module(name: str, extra_hint: str) -> Any:
    """Imports ``name`` or raises :class:`ProfileUnavailableError` telling how to install it."""
    try:
        return importlib.import_module(name)
    except ImportError as exc:
        raise ProfileUnavailableError(
            f"the 'models' profile needs the package {name!r}: {extra_hint}"
        ) from exc


def transformers_module() -> Any:
    return optional_module("transformers", "pip install -c .ci/constraints.txt -e '.[models]'")


def diffusers_module() -> Any:
    return optional_module("diffusers", "pip install -c .ci/constraints.txt -e '.[models]'")


def resolve_device(spec: str) -> torch.device:
    """``"cpu"``, ``"cuda"``/``"cuda:N"`` (an error when CUDA is not available) or ``"auto"``."""
    s = spec.strip().lower()
    if s == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if s == "cpu":
        return torch.device("cpu")
    if s == "cuda" or s.startswith("cuda:"):
        if not torch.cuda.is_available():
            raise ProfileUnavailableError(f"backends.device = {spec!r} but CUDA is not available here")
        return torch.device(s)
    raise ProfileUnavailableError(f"backends.device must be 'cpu', 'cuda', 'cuda:N' or 'auto', got {spec!r}")


def check_frames(rgbs: Sequence[NDArray[np.uint8]]) -> list[NDArray[np.uint8]]:
    """Validates a non-empty list of uint8 (H, W, 3) frames of one size; returns contiguous copies."""
    if len(rgbs) == 0:
        raise ValueError("expected at least one frame")
    out = []
    for i, rgb in enumerate(rgbs):
        a = np.asarray(rgb)
        if a.ndim != 3 or a.shape[2] != 3 or a.shape[0] < 1 or a.shape[1] < 1:
            raise ValueError(f"frame {i}: rgb must have shape (H, W, 3), got {a.shape}")
        if a.dtype != np.uint8:
            raise ValueError(f"frame {i}: rgb must be uint8, got {a.dtype}")
        out.append(np.ascontiguousarray(a))
    shapes = {a.shape for a in out}
    if len(shapes) > 1:
        raise ValueError(f"all frames of a batch must have one size, got {sorted(shapes)}")
    return out


def chunks(n: int, size: int) -> Iterator[slice]:
    """Slices of at most ``size`` covering ``range(n)``."""
    if size < 1:
        raise ValueError(f"batch size must be >= 1, got {size}")
    for start in range(0, n, size):
        yield slice(start, min(n, start + size))


def to_numpy(t: torch.Tensor) -> NDArray[np.float32]:
    """A float32 numpy copy of a tensor on any device."""
    out: NDArray[np.float32] = t.detach().to("cpu", torch.float32).numpy()
    return out
