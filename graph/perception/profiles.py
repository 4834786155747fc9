"""The perception profiles of graph/README.md §5, assembled from the backends of this package.

=========  =========================  ========================  ===========================
profile    depth                      pose                      semantics
=========  =========================  ========================  ===========================
oracle     simulator                  simulator                 grounded simulator labels
hybrid     emulated monocular         simulator                 grounded simulator labels
mono       emulated monocular         our Sim(3) registration   grounded simulator labels
models     VGGT (local weights)       VGGT + our registration   Grounding DINO + SAM 2, BLIP-2
=========  =========================  ========================  ===========================

The graph calls ``stack.geometry.process(obs, t)`` each step and the semantic backends when
perception is due; every call is traced (:mod:`graph.tracing`).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from graph import tracing
from graph.config import AgentConfig
from graph.env import Observation
from graph.perception.descriptor import EmbeddedDescriptor
from graph.perception.errors import MissingWeightsError
from graph.perception.grounding import LabelGrounder
from graph.perception.mono import EmulatedMonoGeometry
from graph.perception.oracle import OracleGeometry, OracleSemantics
from graph.perception.pipeline import GeometryPipeline
from graph.perception.protocols import DescriptorBackend, DetectorBackend, RegionBackend, RelevanceBackend
from graph.perception.types import Instance, RelevanceMap


def profile_uses_odometry(profile: str) -> bool:
    """Whether a profile's pose comes from our registration (mono, models). Its world is then the
    agent's own: the body at the start position is the origin, the start heading is yaw 0
    (``graph/nodes/initialization.py``), metres as far as its scale is right; the other profiles
    take the simulator's pose and world."""
    return profile in ("mono", "models")


def _loaded_grounder() -> LabelGrounder:
    """The label grounder of one stack, its sentence embedder loaded (once per process,
    ``grounding.default_embedder``); its phrase memo is the stack's own.

    The model is loaded here, eagerly: importing torch after an EGL context exists can crash."""
    grounder = LabelGrounder()
    _ = grounder.embedder
    return grounder


@dataclass
class PerceptionStack:
    """The backends of one profile; semantic calls go through the tracer."""

    profile: str
    geometry: GeometryPipeline
    descriptor: DescriptorBackend
    detector: DetectorBackend
    relevance_source: RelevanceBackend
    region: RegionBackend

    @property
    def needs_segmentation(self) -> bool:
        """The semantic backends read the simulator's instance labels (every profile but models)."""
        return self.profile != "models"

    @property
    def privileged_pose(self) -> bool:
        """The environment must pass the simulator camera pose (oracle, hybrid)."""
        return self.profile in ("oracle", "hybrid")

    @property
    def uses_odometry(self) -> bool:
        """The pose comes from our registration (mono, models)."""
        return profile_uses_odometry(self.profile)

    def detect(self, obs: Observation, phrases: list[str]) -> list[Instance]:
        return tracing.call(f"detect.{self.detector.name}", self.detector.detect, obs, phrases)

    def relevance(self, obs: Observation, text: str, valid: NDArray[np.bool_] | None = None) -> RelevanceMap:
        return tracing.call(
            f"relevance.{self.relevance_source.name}", self.relevance_source.relevance, obs, text, valid
        )

    def region_probability(self, obs: Observation, region: str) -> float:
        return tracing.call(f"region.{self.region.name}", self.region.region_probability, obs, region)


def check_weight_dirs(config: AgentConfig) -> dict[str, Path]:
    """The local weight directories of the models profile; a clear error naming each missing one."""
    b = config.backends
    named = {
        "vggt_dir": b.vggt_dir,
        "cleandift_dir": b.cleandift_dir,
        "grounding_dino_dir": b.grounding_dino_dir,
        "sam2_dir": b.sam2_dir,
        "blip2_dir": b.blip2_dir,
    }
    missing = [f"backends.{k} is not set" for k, v in named.items() if not v]
    if b.blip2_vqa_dir:  # optional: region answers fall back to image-text matching without it
        named["blip2_vqa_dir"] = b.blip2_vqa_dir
    missing += [
        f"backends.{k} = {v!r} does not exist" for k, v in named.items() if v and not Path(v).is_dir()
    ]
    if missing:
        raise MissingWeightsError(
            "the 'models' profile needs local weights (nothing is downloaded): " + "; ".join(missing)
        )
    return {k: Path(v) for k, v in named.items() if v}


def build_stack(
    config: AgentConfig, grounder: LabelGrounder | None = None, episode_seed: int = 0
) -> PerceptionStack:
    """The backends of ``config.backends.profile``."""
    profile = config.backends.profile
    b = config.backends
    descriptor = EmbeddedDescriptor(b.descriptor_stride, b.descriptor_radius)
    if profile == "models":
        return _models_stack(config)
    if profile == "oracle":
        geometry = GeometryPipeline(config, OracleGeometry(config.camera.hfov_deg), None)
    else:
        geo = EmulatedMonoGeometry(config, episode_seed, with_pose=profile == "hybrid")
        geometry = GeometryPipeline(config, geo, descriptor)
    sem = OracleSemantics(
        grounder or _loaded_grounder(),
        config.perception.detection_threshold,
        b.min_instance_px,
        config.perception.delta_x,
    )
    return PerceptionStack(profile, geometry, descriptor, sem, sem, sem)


def _models_stack(config: AgentConfig) -> PerceptionStack:
    """VGGT + our registration with CleanDIFT filtering; Grounding DINO + SAM 2; BLIP-2 (local weights)."""
    check_weight_dirs(config)
    from graph.perception.models import load_models  # torch, transformers, diffusers only for this profile

    m = load_models(config)
    geometry = GeometryPipeline(config, m.geometry, m.descriptor)
    return PerceptionStack("models", geometry, m.descriptor, m.detector, m.relevance, m.region)
