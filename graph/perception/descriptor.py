"""The embedded dense descriptor (stand-in for CleanDIFT) and the two uses of it (shared features).

1. registration filtering: the cosine similarity gamma_i of the descriptors at the two ends of a
   correspondence (eq. app_semantic_similarity), see :mod:`graph.perception.registration`;
2. visual-reference relevance A_t (Appendix value_details): reference descriptors aggregated
   under an instance mask, dense cosine similarity with the current frame, bilinearly resized
   to image resolution.
"""

from __future__ import annotations

import cv2
import numpy as np
from numpy.typing import NDArray

import rust_tools
from graph.perception.types import DescriptorMap


class EmbeddedDescriptor:
    """Colour + texture statistics over patches (rust_tools.dense_descriptor), L2-normalised."""

    name = "embedded-descriptor"

    def __init__(self, stride: int = 2, radius: int = 4) -> None:
        if stride < 1 or radius < 1:
            raise ValueError(f"stride and radius must be >= 1, got {stride}, {radius}")
        self.stride = stride
        self.radius = radius

    def describe(self, rgb: NDArray[np.uint8]) -> DescriptorMap:
        img = np.ascontiguousarray(rgb, dtype=np.uint8)
        if img.ndim != 3 or img.shape[2] != 3:
            raise ValueError(f"rgb must have shape (H, W, 3), got {img.shape}")
        feats = rust_tools.dense_descriptor(img, stride=self.stride, radius=self.radius)
        return DescriptorMap(feats, self.stride, (img.shape[0], img.shape[1]))


def descriptor_similarity(a: NDArray[np.float32], b: NDArray[np.float32]) -> NDArray[np.float64]:
    """Row-wise cosine similarity of two (N, D) descriptor sets (eq. app_semantic_similarity)."""
    if a.shape != b.shape:
        raise ValueError(f"descriptor sets differ in shape: {a.shape} vs {b.shape}")
    na = np.linalg.norm(a, axis=1)
    nb = np.linalg.norm(b, axis=1)
    dots = np.einsum("nd,nd->n", a.astype(np.float64), b.astype(np.float64))
    out: NDArray[np.float64] = np.where((na > 0) & (nb > 0), dots / np.maximum(na * nb, 1e-12), 0.0)
    return out


def reference_descriptor(desc: DescriptorMap, mask: NDArray[np.bool_]) -> NDArray[np.float32] | None:
    """Mean descriptor under an (H, W) mask resized to the feature grid, renormalised; None if empty."""
    gh, gw = desc.features.shape[:2]
    small = cv2.resize(mask.astype(np.uint8), (gw, gh), interpolation=cv2.INTER_NEAREST).astype(bool)
    if not small.any():
        return None
    ref = desc.features[small].mean(axis=0)
    n = float(np.linalg.norm(ref))
    return (ref / n).astype(np.float32) if n > 1e-9 else None


def visual_reference_map(desc: DescriptorMap, reference: NDArray[np.float32]) -> NDArray[np.float32]:
    """Dense cosine similarity with ``reference`` (D,), mapped to [0, 1], at image resolution."""
    sim = np.tensordot(desc.features, reference.astype(np.float32), axes=([2], [0]))
    h, w = desc.image_shape
    full = cv2.resize(sim.astype(np.float32), (w, h), interpolation=cv2.INTER_LINEAR)
    return np.clip(full, 0.0, 1.0).astype(np.float32)
