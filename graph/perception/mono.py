"""Geometry backends of the emulated profiles: scale-free emulated monocular depth (mono, hybrid)."""

from __future__ import annotations

import numpy as np

from graph.config import AgentConfig
from graph.env import Observation
from graph.perception.camera import backproject
from graph.perception.emulated_depth import EmulatedMonoDepth
from graph.perception.types import GeometryResult


class EmulatedMonoGeometry:
    """rgb (+ simulator depth, which the error model degrades) -> scale-free depth, points, confidence.

    ``with_pose`` passes the simulator pose through (the hybrid profile); otherwise the pose is
    left to :class:`graph.perception.registration.MonoOdometry`.
    """

    def __init__(self, config: AgentConfig, episode_seed: int = 0, with_pose: bool = False) -> None:
        self.config = config
        self.with_pose = with_pose
        self.model = EmulatedMonoDepth(config.backends.emulated_depth, episode_seed)
        self.name = "emulated-mono-hybrid" if with_pose else "emulated-mono"

    def reset(self, episode_seed: int) -> None:
        self.model.reset(episode_seed)

    def reconstruct(self, obs: Observation, frame_index: int) -> GeometryResult:
        if obs.depth_m is None:
            raise ValueError(
                "emulated monocular depth degrades the simulator depth: Observation.depth_m is missing"
            )
        world = None
        if obs.T_cam_to_world is not None:
            # the error model may use the simulator pose to attach its errors to the scene; the
            # pose itself is only passed on in the hybrid profile
            T = np.asarray(obs.T_cam_to_world, dtype=np.float64)
            truth = np.asarray(obs.depth_m, dtype=np.float32)
            ok = np.isfinite(truth) & (truth > 0)
            pts = backproject(np.where(ok, truth, 0.0).astype(np.float32), ok, self.config.camera.hfov_deg)
            world = pts.astype(np.float64) @ T[:3, :3].T + T[:3, 3]
        depth, conf, valid = self.model.predict(obs.depth_m, obs.rgb, frame_index, world)
        points = backproject(depth, valid, self.config.camera.hfov_deg)
        pose = None
        if self.with_pose and obs.T_cam_to_world is not None:
            pose = np.asarray(obs.T_cam_to_world, dtype=np.float64)
        return GeometryResult(depth, conf, points, valid, metric=False, T_cam_to_world=pose)
