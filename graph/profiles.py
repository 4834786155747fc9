"""Perception profiles (DESIGN §5) assembled into the stack the nodes call.

| profile | depth | pose | semantics |
|---|---|---|---|
| oracle | simulator | simulator | simulator labels grounded with a sentence embedder |
| hybrid | emulated monocular | simulator | as oracle |
| mono | emulated monocular | our registration + ground-plane scale | as oracle |
| models | real model adapters from local weights (the `models` extra) | | |
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

from graph.config import AgentConfig
from graph.perception.descriptor import EmbeddedDescriptor
from graph.perception.grounding import LabelGrounder
from graph.perception.mono import EmulatedMonoGeometry
from graph.perception.oracle import OracleGeometry, OracleSemantics
from graph.perception.pipeline import GeometryPipeline
from graph.perception.protocols import DescriptorBackend

Profile = Literal["oracle", "hybrid", "mono", "models"]
PROFILES: tuple[Profile, ...] = ("oracle", "hybrid", "mono", "models")


class ProfileError(ValueError):
    """A profile that cannot be built here (unknown, or missing weights / extras)."""


@dataclass
class PerceptionStack:
    """The backends of one profile. ``semantics`` detects, scores relevance and answers regions."""

    profile: Profile
    pipeline: GeometryPipeline
    semantics: Any  # DetectorBackend & RelevanceBackend & RegionBackend
    descriptor: DescriptorBackend | None
    needs_segmentation: bool  # semantics read the simulator's instance labels
    privileged_pose: bool  # the environment must pass the simulator camera pose
    uses_odometry: bool  # the pose comes from our registration

    def reset(self, episode_seed: int) -> None:
        self.pipeline.reset(episode_seed=episode_seed)


_GROUNDER: LabelGrounder | None = None


def shared_grounder() -> LabelGrounder:
    """One label grounder (and sentence embedder) per process: loading the model takes seconds."""
    global _GROUNDER
    if _GROUNDER is None:
        _GROUNDER = LabelGrounder()
        # load torch and the model now: importing torch after an EGL context exists can crash
        _ = _GROUNDER.embedder
    return _GROUNDER


def build_stack(profile: str, config: AgentConfig, episode_seed: int = 0) -> PerceptionStack:
    """The stack of ``profile``; ``models`` needs the `models` extra and local weight directories."""
    b = config.backends
    desc = EmbeddedDescriptor(b.descriptor_stride, b.descriptor_radius)
    semantics = OracleSemantics(
        shared_grounder(),
        detection_threshold=config.perception.detection_threshold,
        min_instance_px=b.min_instance_px,
        delta_x=config.perception.delta_x,
    )
    if profile == "oracle":
        pipe = GeometryPipeline(config, OracleGeometry(config.camera.hfov_deg), desc)
        return PerceptionStack("oracle", pipe, semantics, desc, True, True, False)
    if profile == "hybrid":
        geo = EmulatedMonoGeometry(config, episode_seed, with_pose=True)
        return PerceptionStack(
            "hybrid", GeometryPipeline(config, geo, desc), semantics, desc, True, True, False
        )
    if profile == "mono":
        geo = EmulatedMonoGeometry(config, episode_seed, with_pose=False)
        return PerceptionStack(
            "mono", GeometryPipeline(config, geo, desc), semantics, desc, True, False, True
        )
    if profile == "models":
        missing = [
            name
            for name, path in (
                ("vggt_dir", b.vggt_dir),
                ("cleandift_dir", b.cleandift_dir),
                ("grounding_dino_dir", b.grounding_dino_dir),
                ("sam2_dir", b.sam2_dir),
                ("blip2_dir", b.blip2_dir),
            )
            if not path
        ]
        raise ProfileError(
            "the models profile runs VGGT, CleanDIFT, Grounding DINO + SAM 2 and BLIP-2 from local weights; "
            f"set backends.{', backends.'.join(missing) or 'the weight directories'} in the configuration "
            "and install the `models` extra (nothing is downloaded at run time)"
        )
    raise ProfileError(f"unknown profile {profile!r}; choose one of {', '.join(PROFILES)}")
