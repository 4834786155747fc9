"""Geometry, mapping and planning for LG-VLN, compiled from Rust (``rust_tools._core``).

Frames follow Habitat (world y up, camera looking along -z); distances are metres; map cells
are 0.05 m with row from z and column from x (paper eq. gtm_project_app). Everything public in
``rust_tools._core`` (its ``__all__``, mirrored in ``_core.pyi``) is re-exported here.
"""

from rust_tools import _core
from rust_tools._core import *  # noqa: F403

__all__ = list(_core.__all__)
