"""Geometry, mapping and planning for LG-VLN, compiled from Rust (``rust_tools._core``).

Frames follow Habitat (world y up, camera looking along -z); distances are metres; map cells
are 0.05 m with row from z and column from x (paper eq. gtm_project_app).
"""

from rust_tools._core import (
    DegenerateInputError,
    InvalidValueError,
    RustToolsError,
    ShapeError,
    Sim3,
    SnapshotError,
    __version__,
    umeyama_sim3,
)

__all__ = [
    "DegenerateInputError",
    "InvalidValueError",
    "RustToolsError",
    "ShapeError",
    "Sim3",
    "SnapshotError",
    "__version__",
    "umeyama_sim3",
]
