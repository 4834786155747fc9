"""The per-frame geometry path of one decision step (graph/README.md §3): reconstruct, scale, register.

:class:`GeometryPipeline` turns an :class:`~graph.env.Observation` into a :class:`FrameGeometry`
with metric-scaled depth and points, a camera pose and the flags the graph routes on:

- ``fusion_ok``: registration succeeded (or the pose is the simulator's); False means "keep
  the previous pose and skip map fusion" (Appendix slam_details);
- ``scale_valid``: the metric scale s0 is established (always True for metric backends).

Every backend call goes through :mod:`graph.tracing`. Any exception of a backend is caught and
reported as a failed frame, never raised into the graph.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

import rust_tools
from graph import tracing
from graph.config import AgentConfig
from graph.env import Observation
from graph.perception.protocols import DescriptorBackend, GeometryBackend
from graph.perception.registration import (
    FrameRecord,
    MatchMethod,
    MonoOdometry,
    close_yaw_loop,
    motion_prior,
    register_with_prior,
    wrap_angle,
    yaw_rad,
    yaw_rotation_sim3,
)
from graph.perception.scale import MetricScale
from graph.perception.types import DescriptorMap, GeometryResult, RegistrationResult

#: median depth (metres) assumed for the working unit before any ground-plane scale is known; not in
#: the paper: it only makes the RANSAC threshold meaningful during the first scan frames
PROVISIONAL_MEDIAN_DEPTH_M = 2.0


@dataclass(frozen=True)
class FrameGeometry:
    """One frame's geometry in the working unit (metres once ``scale_valid``)."""

    frame_index: int
    depth: NDArray[np.float32]
    confidence: NDArray[np.float32]
    points_cam: NDArray[np.float32]
    valid: NDArray[np.bool_]
    T_cam_to_world: rust_tools.Sim3
    fusion_ok: bool
    scale_valid: bool
    scale: float
    registration: RegistrationResult | None
    descriptors: DescriptorMap | None
    error: str | None = None
    #: relative standard deviation of the depth's range error the map fuses it with
    #: (``mapping.range_sigma_rel`` for predicted depth, 0 for metric depth)
    range_sigma_rel: float = 0.0

    def trace_summary(self) -> str:
        return (
            f"FrameGeometry[t={self.frame_index}, fusion_ok={self.fusion_ok}, scale_valid={self.scale_valid}]"
        )


@dataclass(frozen=True)
class PipelineResume:
    """The pipeline's resumable state (:meth:`GeometryPipeline.resume_state`); the variances are
    None in states written before they were kept."""

    s0: float | None
    working_scale: float | None
    scan_done: bool
    T_cam_to_world: rust_tools.Sim3
    T_ref_to_world: rust_tools.Sim3
    failures: int
    log_scale_var: float | None
    ref_log_scale_var: float | None


class GeometryPipeline:
    """Geometry backend + (for scale-free backends) ground-plane scale and Sim(3) odometry."""

    def __init__(
        self,
        config: AgentConfig,
        geometry: GeometryBackend,
        descriptor: DescriptorBackend | None,
        use_descriptor_filter: bool = True,
        method: MatchMethod = "orb+dis",
    ) -> None:
        self.config = config
        self.geometry = geometry
        self.descriptor = descriptor
        self.use_descriptor_filter = use_descriptor_filter and descriptor is not None
        self.scale_model = MetricScale(config)
        self.odometry = MonoOdometry(config, use_descriptor=self.use_descriptor_filter, method=method)
        self.reset()

    def reset(self, T_cam_to_world: rust_tools.Sim3 | None = None, episode_seed: int | None = None) -> None:
        """Starts an episode at ``T_cam_to_world`` (identity if None)."""
        reset = getattr(self.geometry, "reset", None)
        if episode_seed is not None and callable(reset):
            reset(episode_seed)
        self.scale_model.reset()
        self.odometry.reset(T_cam_to_world or rust_tools.Sim3.identity())
        self.s0: float | None = None
        self._working_scale: float | None = None
        self.scan_done = False
        self.pending_actions: list[tuple[int, bool]] = []

    def command(self, action: int, collided: bool = False) -> None:
        """Notes an action executed since the last :meth:`process` (and whether it collided): the
        actions noted until the next frame make up its motion prior; :meth:`process` clears them.
        Every ``env.act`` between two processed frames must be noted, or the prior is wrong."""
        self.pending_actions.append((int(action), bool(collided)))

    def finish_scan(self) -> bool:
        """Called after the T_init headings: fixes s0 if enough estimates are valid; returns scale_valid."""
        self.scan_done = True
        self._try_fix_scale()
        return self.s0 is not None

    def _try_fix_scale(self) -> None:
        if self.s0 is not None:
            return
        s0 = self.scale_model.s0
        if s0 is None:
            return
        old = self._working_scale
        self.s0 = s0
        self._working_scale = s0
        if old is not None:
            self.odometry.rescale(old, s0)

    def process(
        self, obs: Observation, frame_index: int, actions: Sequence[int] | None = None
    ) -> FrameGeometry:
        """Reconstructs, estimates scale until s0 is fixed, and registers one frame.

        ``actions``: the discrete actions executed since the previous processed frame (graph.env
        FORWARD / TURN_LEFT / TURN_RIGHT / STOP; the last one collided if ``obs.collided``), else
        those noted with :meth:`command`; with neither the motion is unknown. Their motion is the
        prior of registration (graph.perception.registration)."""
        if actions is not None:
            done = [(int(a), False) for a in actions]
            if done:
                done[-1] = (done[-1][0], obs.collided)
        else:
            done = self.pending_actions
        self.pending_actions = []
        prior = None if actions is None and not done else motion_prior(done, self.config)
        try:
            geo = tracing.call(f"geometry.{self.geometry.name}", self.geometry.reconstruct, obs, frame_index)
        except Exception as exc:  # a backend that raises must not crash the agent
            return self._failed(obs, frame_index, f"geometry backend failed: {type(exc).__name__}: {exc}")
        if geo.metric:
            return self._metric(geo, frame_index)
        desc = None
        if self.descriptor is not None:
            try:
                desc = tracing.call(f"descriptor.{self.descriptor.name}", self.descriptor.describe, obs.rgb)
            except Exception as exc:
                return self._failed(
                    obs, frame_index, f"descriptor backend failed: {type(exc).__name__}: {exc}"
                )
        if self.s0 is None:
            tracing.call("perception.ground_scale", self.scale_model.observe, geo, frame_index)
            if self.scan_done:
                self._try_fix_scale()
        if self._working_scale is None:
            med = float(np.median(geo.depth[geo.valid])) if geo.valid.any() else 0.0
            if med <= 0.0:
                return self._failed(obs, frame_index, "no valid depth to set a provisional scale", geo, desc)
            self._working_scale = PROVISIONAL_MEDIAN_DEPTH_M / med
        scale = self._working_scale
        if geo.T_cam_to_world is not None:
            # hybrid: simulator pose, our scale
            pose = rust_tools.Sim3.from_matrix(geo.T_cam_to_world, 1e-5)
            reg = None
            ok = True
        else:
            record = FrameRecord(obs.rgb, geo, desc, scale)
            ground = self._ground_scale(geo, frame_index, scale)
            reg = tracing.call("perception.register", self.odometry.step, record, frame_index, prior, ground)
            pose = self.odometry.T_cam_to_world
            ok = reg.ok
        return FrameGeometry(
            frame_index,
            (geo.depth * scale).astype(np.float32),
            geo.confidence,
            (geo.points_cam * scale).astype(np.float32),
            geo.valid,
            pose,
            fusion_ok=ok,
            scale_valid=self.s0 is not None,
            scale=scale,
            registration=reg,
            descriptors=desc,
            range_sigma_rel=self.config.mapping.range_sigma_rel,
        )

    def _ground_scale(self, geo: GeometryResult, frame_index: int, working_scale: float) -> float | None:
        """The pose scale this frame's floor asks for once s0 is fixed (``MetricScale.frame_scale``
        gives the metres per unit of its raw depth; the pose scales the working unit), else None."""
        if self.s0 is None:
            return None
        s, _ = tracing.call("perception.ground_scale", self.scale_model.frame_scale, geo, frame_index)
        return None if s is None else s / working_scale

    def register_frames(
        self,
        prev: FrameGeometry,
        rgb_prev: NDArray[np.uint8],
        cur: FrameGeometry,
        rgb_cur: NDArray[np.uint8],
        action: int,
    ) -> rust_tools.Sim3 | None:
        """``T_prev_to_cur`` between two already processed frames of this episode (e.g. the last and
        the first heading of the initial scan, to close its loop), validated against the motion of the
        commanded ``action`` between them; None if they do not register or disagree with it."""
        prior = motion_prior([(action, False)], self.config)
        if prev.registration is None or cur.registration is None:
            return None
        records = [
            FrameRecord(
                rgb,
                GeometryResult(f.depth, f.confidence, f.points_cam, f.valid, metric=False),
                f.descriptors,
                1.0,
            )
            for f, rgb in ((prev, rgb_prev), (cur, rgb_cur))
        ]
        return register_with_prior(
            records[0],
            records[1],
            prior,
            self.config,
            self.use_descriptor_filter,
            self.odometry.method,
            seed=cur.frame_index,
        )

    def scan_headings(
        self, frames: Sequence[FrameGeometry], rgbs: Sequence[NDArray[np.uint8]], turn_action: int
    ) -> list[float] | None:
        """Loop-closed headings (radians about +y, the first 0) of a scan in place: ``frames`` were
        taken one ``turn_action`` apart around a full circle, so the last one is one turn before the
        first. Registering the last frame to the first closes the loop, and the error the chained
        registrations accumulated (about a degree per turn with the emulated depth, of one sign in
        an episode) is spread over the turns (``close_yaw_loop``). A closing registration that fails
        or disagrees with the commanded turn counts as the commanded turn. None when the poses are
        not ours (a metric backend with the simulator pose) or there are fewer than two frames."""
        if len(frames) < 2 or any(f.registration is None for f in frames):
            return None
        steps = [
            wrap_angle(yaw_rad(a.T_cam_to_world.rotation.T @ b.T_cam_to_world.rotation))
            for a, b in itertools.pairwise(frames)
        ]
        closing = self.register_frames(frames[-1], rgbs[-1], frames[0], rgbs[0], turn_action)
        if closing is None:
            prior = motion_prior([(turn_action, False)], self.config)
            last = wrap_angle(yaw_rad(prior.T_cur_to_prev.rotation))
        else:
            last = wrap_angle(yaw_rad(closing.inverse().rotation))
        return close_yaw_loop([*steps, last])

    def close_panorama(
        self,
        frames: Sequence[FrameGeometry],
        rgbs: Sequence[NDArray[np.uint8]],
        turn_action: int,
        T_before: rust_tools.Sim3,
    ) -> list[rust_tools.Sim3] | None:
        """Loop-closed poses of a panorama in place (the recovery's R1), like the initial scan's.

        ``frames`` were taken one ``turn_action`` apart after the pose ``T_before`` (the first one
        turn after it, the last back at its heading: a full circle), so the last is one turn before
        the first. Their headings are :meth:`scan_headings` (relative to the first frame), anchored
        at the first frame's registered heading; their position is ``T_before``'s (a turn in place
        does not move the camera) and each keeps its own scale. None when the poses are not ours
        or the circle is incomplete. After it, :meth:`apply_correction` moves the odometry along."""
        n = self.config.registration.init_headings
        if len(frames) != n:
            return None
        headings = self.scan_headings(frames, rgbs, turn_action)
        if headings is None:
            return None
        anchor = yaw_rad(frames[0].T_cam_to_world.rotation)
        t = [float(v) for v in T_before.translation]
        out = []
        for f, h in zip(frames, headings, strict=True):
            level = yaw_rotation_sim3(anchor + h, t)
            out.append(rust_tools.Sim3(f.T_cam_to_world.scale, level.quat_xyzw, list(level.translation)))
        return out

    def apply_correction(self, T_old: rust_tools.Sim3, T_new: rust_tools.Sim3) -> None:
        """Moves the odometry's current and reference poses by the rigid correction that takes the
        last frame's pose ``T_old`` to ``T_new`` (both with the same scale)."""
        odo = self.odometry
        C = T_new @ T_old.inverse()
        odo.T_cam_to_world = C @ odo.T_cam_to_world
        odo._T_ref_to_world = C @ odo._T_ref_to_world

    # ---- exact resume (graph/nodes/pipeline_state.py keeps this in the graph state) ----

    def resume_state(self) -> PipelineResume:
        """What a resumed run needs to continue exactly where this pipeline is (the reference
        frame aside: an image, re-rendered by the caller, see :meth:`restore_reference`)."""
        odo = self.odometry
        return PipelineResume(
            s0=self.s0,
            working_scale=self._working_scale,
            scan_done=bool(self.scan_done),
            T_cam_to_world=odo.T_cam_to_world,
            T_ref_to_world=odo._T_ref_to_world,
            failures=int(odo._failures),
            log_scale_var=float(odo.log_scale_var),
            ref_log_scale_var=float(odo._ref_log_scale_var),
        )

    def restore(self, r: PipelineResume, pending_actions: list[tuple[int, bool]]) -> None:
        """Puts the pipeline where :meth:`resume_state` was taken, without a reference frame."""
        self.s0 = r.s0
        self._working_scale = r.working_scale
        self.scan_done = r.scan_done
        odo = self.odometry
        odo.T_cam_to_world = r.T_cam_to_world
        odo._T_ref_to_world = r.T_ref_to_world
        odo._failures = r.failures
        if r.log_scale_var is not None and r.ref_log_scale_var is not None:
            odo.log_scale_var = r.log_scale_var
            odo._ref_log_scale_var = r.ref_log_scale_var
        odo._ref = None
        self.pending_actions = list(pending_actions)

    @property
    def reference(self) -> FrameRecord | None:
        """The odometry's reference frame (the last one that registered)."""
        return self.odometry._ref

    def restore_reference(self, obs: Observation, frame_index: int) -> FrameRecord | None:
        """Rebuilds the reference frame from its re-rendered observation (rendering and the
        emulated depth are deterministic); None for a metric frame, which is no reference."""
        geo = self.geometry.reconstruct(obs, frame_index)
        if geo.metric:
            return None
        desc = self.descriptor.describe(obs.rgb) if self.descriptor is not None else None
        assert self._working_scale is not None, "a scale-free reference frame has a working scale"
        self.odometry._ref = FrameRecord(obs.rgb, geo, desc, float(self._working_scale))
        return self.odometry._ref

    def _metric(self, geo: GeometryResult, frame_index: int) -> FrameGeometry:
        if geo.T_cam_to_world is None:
            return FrameGeometry(
                frame_index,
                geo.depth,
                geo.confidence,
                geo.points_cam,
                geo.valid,
                self.odometry.T_cam_to_world,
                False,
                True,
                1.0,
                None,
                None,
                "metric backend gave no pose",
            )
        pose = rust_tools.Sim3.from_matrix(geo.T_cam_to_world, 1e-5)
        self.odometry.T_cam_to_world = pose
        return FrameGeometry(
            frame_index,
            geo.depth,
            geo.confidence,
            geo.points_cam,
            geo.valid,
            pose,
            True,
            True,
            1.0,
            None,
            None,
        )

    def _failed(
        self,
        obs: Observation,
        frame_index: int,
        why: str,
        geo: GeometryResult | None = None,
        desc: DescriptorMap | None = None,
    ) -> FrameGeometry:
        h, w = obs.rgb.shape[:2]
        zeros = np.zeros((h, w), dtype=np.float32)
        return FrameGeometry(
            frame_index,
            zeros if geo is None else geo.depth,
            zeros if geo is None else geo.confidence,
            np.zeros((h, w, 3), np.float32) if geo is None else geo.points_cam,
            np.zeros((h, w), bool) if geo is None else geo.valid,
            self.odometry.T_cam_to_world,
            fusion_ok=False,
            scale_valid=self.s0 is not None,
            scale=self._working_scale or 1.0,
            registration=None,
            descriptors=desc,
            error=why,
        )
