"""Type stubs of the compiled module ``rust_tools._core`` (checked by stubtest)."""

from typing import final

import numpy as np
from numpy.typing import NDArray

__version__: str
__all__ = [
    "DegenerateInputError",
    "InvalidValueError",
    "RustToolsError",
    "ShapeError",
    "Sim3",
    "SnapshotError",
    "__version__",
    "fmm_distance",
    "umeyama_sim3",
]

# ---- errors -------------------------------------------------------------------------------

class RustToolsError(Exception):
    """Base class of every rust_tools error."""

class ShapeError(RustToolsError, ValueError):
    """An array has the wrong number of dimensions, length or dtype layout."""

class InvalidValueError(RustToolsError, ValueError):
    """A value is outside its domain (NaN, infinite, negative weight, bad parameter)."""

class DegenerateInputError(RustToolsError, ValueError):
    """Well-formed input carrying too little information (too few or collinear points)."""

class SnapshotError(RustToolsError):
    """A map snapshot or tile that cannot be restored."""

# ---- geometry -----------------------------------------------------------------------------

@final
class Sim3:
    """A similarity transform ``x' = s R x + t`` (paper eq. sim3_action_app)."""

    def __new__(
        cls,
        scale: float = 1.0,
        quat_xyzw: tuple[float, float, float, float] | list[float] = ...,
        translation: tuple[float, float, float] | list[float] = ...,
    ) -> Sim3: ...
    @staticmethod
    def identity() -> Sim3: ...
    @staticmethod
    def from_matrix(matrix: NDArray[np.float64], tol: float = 1e-6) -> Sim3:
        """Parses a 4x4 homogeneous matrix ``[[sR, t], [0, 0, 0, 1]]``."""
    @property
    def scale(self) -> float:
        """Scale factor ``s > 0``."""
    @property
    def rotation(self) -> NDArray[np.float64]:
        """Rotation ``R``, float64 (3, 3)."""
    @property
    def translation(self) -> NDArray[np.float64]:
        """Translation ``t``, float64 (3,), in the target frame."""
    @property
    def quat_xyzw(self) -> list[float]:
        """Quaternion ``[x, y, z, w]`` of ``R`` with ``w >= 0``."""
    def matrix(self) -> NDArray[np.float64]:
        """The 4x4 homogeneous matrix (float64)."""
    def to_params(self) -> tuple[float, list[float], list[float]]:
        """``(scale, quat_xyzw, translation)``: 8 numbers, the checkpointed form."""
    def apply(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Applies ``s R x + t`` to float64 points (N, 3); returns (N, 3)."""
    def inverse(self) -> Sim3: ...
    def __matmul__(self, other: Sim3, /) -> Sim3:
        """Composition ``self ∘ other`` (``other`` applied first)."""
    def __rmatmul__(self, other: Sim3, /) -> Sim3: ...

def umeyama_sim3(
    src: NDArray[np.float64],
    dst: NDArray[np.float64],
    weights: NDArray[np.float64] | None = None,
) -> Sim3:
    """Weighted Umeyama fit of ``dst ≈ s R src + t``; src, dst (N, 3) float64; weights (N,) >= 0."""

# ---- mapping ------------------------------------------------------------------------------

# ---- planning -----------------------------------------------------------------------------

def fmm_distance(
    traversible: NDArray[np.bool_],
    sources: NDArray[np.bool_],
    resolution_m: float = 0.05,
    *,
    order: int = 2,
    stop_at: tuple[int, int] | None = None,
    max_distance_m: float | None = None,
) -> NDArray[np.float32]:
    """Geodesic distance in metres from ``sources`` through ``traversible`` (Fast Marching).

    ``traversible``, ``sources``: bool (H, W) map grids (row from z, column from x). Returns
    float32 (H, W) metres, ``+inf`` where unreachable or not settled before an early exit.
    Source cells are at 0 even when not traversable. ``order``: upwind difference order, 1 or 2
    (as scikit-fmm). ``stop_at=(row, col)``: stop once that cell is settled.
    ``max_distance_m``: stop once the front passes that distance.
    """
