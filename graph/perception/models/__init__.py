"""Foundation-model adapters of the ``models`` profile (graph/README.md §5), one module per model family.

==================  =========================================  ==============================
adapter             model (library)                            ``backends.`` key
==================  =========================================  ==============================
VggtGeometry        VGGT (vggt, from its upstream repository)  ``vggt_dir``
CleanDiftDescriptor CleanDIFT SD-2.1 UNet + VAE (diffusers)     ``cleandift_dir``
GroundedSam2...     Grounding DINO + SAM 2 (transformers)      ``grounding_dino_dir``, ``sam2_dir``
Blip2Relevance      BLIP-2 ITM (transformers)                  ``blip2_dir``
Blip2Region         BLIP-2 VQA, else ITM (transformers)        ``blip2_vqa_dir`` (optional)
==================  =========================================  ==============================

Each adapter implements a protocol of :mod:`graph.perception.protocols` and also takes a list of
frames (``*_frames`` methods). Weights are read from local directories only
(``local_files_only=True``); this package is imported by :func:`graph.perception.profiles.build_stack`
only for the ``models`` profile.
"""

from __future__ import annotations

import importlib.util
import logging
from dataclasses import dataclass

from graph.config import AgentConfig
from graph.perception.models.blip2 import Blip2Matcher, Blip2Region, Blip2Relevance, Blip2Vqa
from graph.perception.models.cleandift import CleanDiftDescriptor
from graph.perception.models.common import resolve_device, weight_dir
from graph.perception.models.grounded_sam2 import GroundedSam2Detector
from graph.perception.models.vggt import VGGT_INSTALL_HINT, VggtGeometry

__all__ = [
    "Blip2Matcher",
    "Blip2Region",
    "Blip2Relevance",
    "Blip2Vqa",
    "CleanDiftDescriptor",
    "GroundedSam2Detector",
    "ModelBackends",
    "VggtGeometry",
    "load_models",
]


@dataclass
class ModelBackends:
    """The adapters of one configuration."""

    geometry: VggtGeometry
    descriptor: CleanDiftDescriptor
    detector: GroundedSam2Detector
    relevance: Blip2Relevance
    region: Blip2Region


def load_models(config: AgentConfig) -> ModelBackends:
    """Builds every adapter from ``config.backends`` (VGGT itself loads on its first frame)."""
    b = config.backends
    resolve_device(b.device)  # a bad or unavailable device fails before any weights are read
    if importlib.util.find_spec("vggt") is None:
        logging.getLogger(__name__).warning(
            "the vggt package is missing: every frame's reconstruction will fail. %s", VGGT_INSTALL_HINT
        )
    matcher = Blip2Matcher(weight_dir(b.blip2_dir, "blip2_dir"), b.device, b.model_batch_size)
    vqa = None
    if b.blip2_vqa_dir:
        vqa = Blip2Vqa(weight_dir(b.blip2_vqa_dir, "blip2_vqa_dir"), b.device, b.model_batch_size)
    return ModelBackends(
        geometry=VggtGeometry(
            weight_dir(b.vggt_dir, "vggt_dir"),
            config.camera.hfov_deg,
            b.device,
            b.vggt_width_px,
            b.model_batch_size,
        ),
        descriptor=CleanDiftDescriptor(
            weight_dir(b.cleandift_dir, "cleandift_dir"),
            b.device,
            b.cleandift_image_px,
            b.cleandift_up_blocks,
            b.cleandift_timestep,
            b.cleandift_stride,
            b.model_batch_size,
        ),
        detector=GroundedSam2Detector(
            weight_dir(b.grounding_dino_dir, "grounding_dino_dir"),
            weight_dir(b.sam2_dir, "sam2_dir"),
            b.device,
            config.perception.detection_threshold,
            b.detection_nms_iou,
            b.max_detections,
            b.min_instance_px,
            b.model_batch_size,
        ),
        relevance=Blip2Relevance(
            matcher, config.perception.value_patch_px, b.itm_tile_px, config.perception.delta_x
        ),
        region=Blip2Region(matcher, vqa, b.region_question, b.region_caption),
    )
