"""Depth and pose along the agent's own closed-loop trajectories (issue 14; README "Evaluation").

``lgvln eval depth`` / ``eval pose`` measure the perception on the expert path (at most 60 frames,
the depth errors attached to the scene, ATE after a Sim(3) alignment). The agent sees something
else: its own path over the whole episode (150+ frames, recovery panoramas), the depth errors
attached to the image, and no alignment -- its map is built with the poses and scale as they are.
This module runs the graph agent (a perception profile, mono by default) on episodes and, for
every frame its geometry pipeline processes once the metric scale is fixed, compares with the
simulator's truth (never shown to the agent):

- ``k``: the scale of the frame's fused points against the truth, the median over its confident
  valid pixels of (distance of the world point from the estimated camera centre) / (true
  distance), i.e. ``T.scale * depth / depth*`` (mono fuses ``T_cam_to_world.apply(points_cam)``,
  ``graph/nodes/frames.py``); measured on the frames that are fused (registration ok);
- heading error: the estimated heading minus the true heading relative to the start (both
  worlds start at the start pose), wrapped, in degrees; position error: the distance between the
  estimated and the true camera position relative to the start (no alignment), metres;
- AbsRel of the depth with the episode's s0 (``absrel_s0``) and after per-frame median alignment
  (``absrel_med``), over valid pixels, as ``eval depth`` computes them.

Per episode: ``|log k|`` at the end (the median of the last ``END_FRAMES`` fused frames) and at its
worst, heading and position error at the end and at their worst; across episodes their medians.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

import rust_tools
from evals.perception_eval import depth_metrics, summarize
from graph.angles import wrap_angle_rad
from graph.config import AgentConfig
from graph.env import FORWARD, TURN_LEFT, TURN_RIGHT, Observation
from graph.perception.registration import yaw_rad

#: fused frames whose median k is the episode's k at its end (one frame can be a depth spike)
END_FRAMES = 5


@dataclass(frozen=True)
class FrameDrift:
    """One processed frame of the agent, against the truth."""

    frame_index: int
    fused: bool  # registration ok (the frame goes into the map)
    k: float | None  # scale of its points against the truth (None without confident pixels)
    heading_err_deg: float
    position_err_m: float
    absrel_s0: float | None
    absrel_med: float | None
    #: the motion commanded since the previous frame: "turn", "forward" or "none"
    command: str = "none"
    #: heading error of the frame's own registration against the true relative motion, when it
    #: registered against the previous frame (degrees; None otherwise)
    registration_yaw_err_deg: float | None = None


def true_camera_pose(env: Any) -> NDArray[np.float64]:
    """``T_cam_to_world`` (4, 4) of the simulator camera of a :class:`evals.agent_env.HouseNavEnv`."""
    from evals.agent_env import camera_pose

    st = env.world_state
    pos = (float(st.position[0]), float(st.position[1]), float(st.position[2]))
    return camera_pose(pos, float(env.env.agent_yaw_rad), float(env.env.config.camera_height_m))


def frame_drift(
    frame: Any,
    depth_true_m: NDArray[np.floating],
    T_true_rel: NDArray[np.float64],
    tau_geo: float,
) -> FrameDrift:
    """The drift of one :class:`graph.perception.pipeline.FrameGeometry` (its pose in the agent's
    world) against the true depth and the true camera pose ``T_true_rel`` expressed in the agent's
    world (relative to the start pose)."""
    T: rust_tools.Sim3 = frame.T_cam_to_world
    gt = np.asarray(depth_true_m, dtype=np.float64)
    d = np.asarray(frame.depth, dtype=np.float64)
    ok = frame.valid & np.isfinite(gt) & (gt > 0) & np.isfinite(d) & (d > 0)
    sel = ok & (frame.confidence >= tau_geo)
    k = float(T.scale * np.median(d[sel] / gt[sel])) if sel.any() else None
    yaw_err = wrap_angle_rad(yaw_rad(T.rotation) - yaw_rad(T_true_rel[:3, :3]))
    t = np.asarray(T.translation, dtype=np.float64)
    pos_err = float(np.hypot(t[0] - T_true_rel[0, 3], t[2] - T_true_rel[2, 3]))
    absrel_s0 = absrel_med = None
    if int(ok.sum()) >= 2:
        absrel_s0 = depth_metrics(d, gt, ok)["absrel"]
        med = d * (np.median(gt[ok]) / np.median(d[ok]))
        absrel_med = depth_metrics(med, gt, ok)["absrel"]
    return FrameDrift(
        int(frame.frame_index),
        bool(frame.fusion_ok),
        k,
        math.degrees(yaw_err),
        pos_err,
        absrel_s0,
        absrel_med,
    )


class DriftRecorder:
    """Wraps the geometry pipeline of a run context: every frame it processes with the metric
    scale fixed is compared with the truth (:func:`frame_drift`). The start pose is the pose of
    the first processed frame (the agent's world starts there: the first scan frame, at the start
    heading, ``graph/nodes/initialization.py``)."""

    def __init__(self, ctx: Any) -> None:
        self.env = ctx.env
        self.pipe = ctx.perception.geometry
        self.tau_geo = float(ctx.config.registration.tau_geo)
        self.height_m = float(ctx.config.camera.height_m)
        #: with our odometry the agent's world starts at the start pose; else it is the simulator's
        self.own_world = bool(ctx.perception.uses_odometry)
        self.frames: list[FrameDrift] = []
        self._T_start: NDArray[np.float64] | None = None
        self._prev: tuple[NDArray[np.float64], bool] | None = None  # true pose, registered
        self._process: Callable[..., Any] = self.pipe.process
        self.pipe.process = self.process

    def process(self, obs: Observation, frame_index: int, actions: Sequence[int] | None = None) -> Any:
        T_true = true_camera_pose(self.env)
        if self._T_start is None:
            self._T_start = T_true
        done = [a for a, _ in self.pipe.pending_actions] if actions is None else list(actions)
        out = self._process(obs, frame_index, actions)
        if out.scale_valid and obs.depth_m is not None and out.error is None:
            d = frame_drift(out, obs.depth_m, self.relative(T_true), self.tau_geo)
            command = "turn" if any(a in (TURN_LEFT, TURN_RIGHT) for a in done) else "none"
            command = "forward" if FORWARD in done else command
            err = None
            reg = out.registration
            first = reg is not None and reg.reason == "first frame"  # a new chain starts here
            if reg is not None and reg.ok and not first and self._prev is not None and self._prev[1]:
                T_rel = np.linalg.inv(T_true) @ self._prev[0]  # true prev -> cur
                d_yaw_rad = yaw_rad(reg.T_prev_to_cur[:3, :3]) - yaw_rad(T_rel[:3, :3])
                err = math.degrees(wrap_angle_rad(d_yaw_rad))
            self.frames.append(replace(d, command=command, registration_yaw_err_deg=err))
        self._prev = (T_true, bool(out.fusion_ok))
        return out

    def relative(self, T_true: NDArray[np.float64]) -> NDArray[np.float64]:
        """The true camera pose in the agent's world: with our odometry the start camera is at
        (0, h_cam, 0) with heading 0; with the simulator pose the world is the simulator's."""
        assert self._T_start is not None
        if not self.own_world:
            return T_true
        rel = np.linalg.inv(self._T_start) @ T_true
        rel[1, 3] += self.height_m
        out: NDArray[np.float64] = rel
        return out


@dataclass
class EpisodeDrift:
    episode_id: int
    outcome: str
    success: bool
    ne_m: float
    frames: int
    fused_share: float
    abs_log_k_end: float | None
    abs_log_k_worst: float | None
    k_end: float | None
    heading_err_end_deg: float
    heading_err_worst_deg: float
    position_err_end_m: float
    position_err_worst_m: float
    series: list[FrameDrift] = field(default_factory=list)


def episode_drift(episode_id: int, record: dict[str, Any], frames: Sequence[FrameDrift]) -> EpisodeDrift:
    """The episode's summary of its frames (end and worst)."""
    ks = [f.k for f in frames if f.fused and f.k is not None and f.k > 0]
    logs = [abs(math.log(k)) for k in ks]
    k_end = float(np.median(ks[-END_FRAMES:])) if ks else None
    metrics = record.get("metrics") or {}
    heading = [abs(f.heading_err_deg) for f in frames]
    pos = [f.position_err_m for f in frames]
    return EpisodeDrift(
        episode_id=episode_id,
        outcome=str(record.get("outcome")),
        success=bool(metrics.get("success", 0.0) >= 0.5),
        ne_m=float(metrics.get("distance_to_goal", metrics.get("ne", float("nan")))),
        frames=len(frames),
        fused_share=sum(f.fused for f in frames) / len(frames) if frames else float("nan"),
        abs_log_k_end=None if k_end is None else abs(math.log(k_end)),
        abs_log_k_worst=max(logs) if logs else None,
        k_end=k_end,
        heading_err_end_deg=heading[-1] if heading else float("nan"),
        heading_err_worst_deg=max(heading) if heading else float("nan"),
        position_err_end_m=pos[-1] if pos else float("nan"),
        position_err_worst_m=max(pos) if pos else float("nan"),
        series=list(frames),
    )


def _median(values: Sequence[float | None]) -> float:
    v = [x for x in values if x is not None and math.isfinite(x)]
    return float(np.median(v)) if v else float("nan")


def summarize_drift(episodes: Sequence[EpisodeDrift]) -> dict[str, Any]:
    """Medians over episodes of the end and worst drift, the agent-path depth tables, and the
    per-episode rows (without their frame series)."""
    frames = [f for e in episodes for f in e.series]
    keys = (
        "abs_log_k_end",
        "abs_log_k_worst",
        "heading_err_end_deg",
        "heading_err_worst_deg",
        "position_err_end_m",
        "position_err_worst_m",
        "fused_share",
    )
    return {
        "episodes": len(episodes),
        "frames": len(frames),
        "sr": sum(e.success for e in episodes) / len(episodes) if episodes else float("nan"),
        "unrecoverable": sum(e.outcome == "unrecoverable" for e in episodes),
        "median": {k: _median([getattr(e, k) for e in episodes]) for k in keys},
        "depth": {
            "absrel_s0": summarize([f.absrel_s0 for f in frames if f.absrel_s0 is not None]),
            "absrel_med": summarize([f.absrel_med for f in frames if f.absrel_med is not None]),
        },
        "per_episode": [{k: v for k, v in asdict(e).items() if k != "series"} for e in episodes],
    }


@dataclass(frozen=True)
class AgentTrajectories:
    """Which episodes to run the agent on, and how (the ``eval nav`` options that matter here)."""

    profile: str = "mono"
    split: str = "val_seen"
    houses: int = 2
    per_house: int = 3
    seed: int = 0
    limit: int | None = None
    overrides: tuple[str, ...] = ()
    max_actions: int | None = None


def run_agent_trajectories(run: AgentTrajectories, with_series: bool = False) -> dict[str, Any]:
    """Runs the graph agent on the episodes and returns :func:`summarize_drift` (with every frame's
    drift under ``series`` when ``with_series``)."""
    from evals.agent import RunSpec, build_runner
    from evals.nav_eval import NavRun, config_for, select_episodes
    from evals.world.env import HouseEnv, WorldConfig
    from graph.store import CheckpointStore

    nav = NavRun(
        agent="lgvln",
        profile=run.profile,
        overrides=run.overrides,
        split=run.split,
        houses=run.houses,
        per_house=run.per_house,
        episode_seed=run.seed,
        max_actions=run.max_actions,
    )
    config: AgentConfig = config_for(nav)
    episodes = select_episodes(nav, run.limit)
    results: list[EpisodeDrift] = []
    env = HouseEnv(episodes=episodes, config=WorldConfig.from_agent_config(config))
    with tempfile.TemporaryDirectory() as tmp:
        store = CheckpointStore(Path(tmp) / "drift.sqlite")
        try:
            for ep in episodes:
                spec = RunSpec(
                    episode_id=ep.episode_id,
                    profile=run.profile,
                    split=run.split,
                    houses=run.houses,
                    per_house=run.per_house,
                    episode_seed=run.seed,
                    max_actions=run.max_actions,
                )
                runner, _ = build_runner(spec, store, config=config, episodes=episodes, env=env)
                rec = DriftRecorder(runner.ctx)
                out = runner.start(
                    f"drift-{ep.episode_id}",
                    str(ep.episode_id),
                    ep.instruction.instruction_text,
                    int(ep.episode_id),
                    {"spec": spec.to_json()},
                )
                results.append(episode_drift(ep.episode_id, dict(out.get("record") or {}), rec.frames))
        finally:
            store.close()
            env.close()
    summary = summarize_drift(results)
    if with_series:
        summary["series"] = {str(e.episode_id): [asdict(f) for f in e.series] for e in results}
    return summary


def print_drift(summary: dict[str, Any], what: str) -> None:
    """``what``: "pose" (drift table) or "depth" (the depth tables on the agent's frames)."""
    print(
        f"agent trajectories: {summary['episodes']} episodes, {summary['frames']} metric frames, "
        f"SR {summary['sr']:.3f}, {summary['unrecoverable']} unrecoverable"
    )
    if what == "depth":
        for key in ("absrel_s0", "absrel_med"):
            s = summary["depth"][key]
            print(
                f"  {key:12s} mean {s['mean']:.4f}  median {s['median']:.4f}  "
                f"p25 {s['p25']:.4f}  p75 {s['p75']:.4f}"
            )
        return
    m = summary["median"]
    print(
        f"  median over episodes: |log k| end {m['abs_log_k_end']:.3f} worst {m['abs_log_k_worst']:.3f}  "
        f"heading end {m['heading_err_end_deg']:.1f} deg worst {m['heading_err_worst_deg']:.1f} deg  "
        f"position end {m['position_err_end_m']:.2f} m worst {m['position_err_worst_m']:.2f} m  "
        f"fused {100 * m['fused_share']:.0f} %"
    )
    print(
        f"  {'episode':>8s}{'outcome':>21s}{'k end':>8s}{'|log k| max':>12s}"
        f"{'head end':>10s}{'head max':>10s}{'pos end':>9s}"
    )
    for e in summary["per_episode"]:
        k = e["k_end"]
        worst = e["abs_log_k_worst"]
        print(
            f"  {e['episode_id']:>8d}{e['outcome']:>21s}{'-' if k is None else f'{k:.3f}':>8s}"
            f"{'-' if worst is None else f'{worst:.3f}':>12s}{e['heading_err_end_deg']:10.1f}"
            f"{e['heading_err_worst_deg']:10.1f}{e['position_err_end_m']:9.2f}"
        )
