"""Session set-up shared by the test modules.

torch / transformers must be imported before any OpenGL (EGL) context exists in the process: in
the reverse order triton's import, pulled in lazily by transformers' model code, crashes the
interpreter. Importing them here, first, keeps the suite order-independent.
"""

from __future__ import annotations

import os

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")

import sentence_transformers  # noqa: F401
import transformers.modeling_utils  # noqa: F401
