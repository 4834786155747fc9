"""Depth and pose evaluation of the perception profiles (paper §depth_eval, §pose_eval).

Trajectories: generated episodes of a split (``evals.datasets.generate``), each rendered by the
MuJoCo house renderer along the paper's protocol: the 12-heading initial scan (TURN_LEFT 30 deg
at the start position), then the ground-truth follower's actions (FORWARD 0.25 m, TURN 30 deg).
Ground truth is the renderer's metric depth and camera pose.

Depth metrics (per frame over pixels with valid ground truth and prediction, then aggregated
across frames): AbsRel ``mean |d - d*| / d*``, RMSE, MAE (metres), SILog
``sqrt(mean g^2 - 0.85 (mean g)^2)`` with ``g = log d - log d*``, Pearson correlation. ``s0``
metrics use the episode's ground-plane scale (deployment); ``med`` metrics align every frame by
``median(d*) / median(d)`` (post-hoc analysis only).

Pose metrics: ATE RMSE after Sim(3) alignment and translational RTE RMSE over consecutive frames
(``rust_tools.ate_rmse`` / ``rte_rmse``), averaged over episodes, with and without descriptor
filtering of the correspondences; the share of frames whose registration failed.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

import rust_tools
from evals.datasets.generate import Split, generate_split, quat_xyzw_to_yaw
from evals.datasets.r2r_ce import Episode
from evals.world.house import house_from_scene_id
from evals.world.render import HouseRenderer
from graph.config import AgentConfig
from graph.env import FORWARD, STOP, TURN_LEFT, TURN_RIGHT, Observation
from graph.perception.camera import backproject
from graph.perception.descriptor import EmbeddedDescriptor
from graph.perception.emulated_depth import EmulatedMonoDepth
from graph.perception.mono import EmulatedMonoGeometry
from graph.perception.pipeline import FrameGeometry, GeometryPipeline
from graph.perception.registration import yaw_rotation_sim3
from graph.perception.scale import MetricScale
from graph.perception.types import GeometryResult

SILOG_LAMBDA = 0.85
NEAR_M = 5.0


def yaw_rotation(yaw_rad: float) -> NDArray[np.float64]:
    """Rotation about world +y; yaw 0 looks along -z (Habitat)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def camera_pose(position_xyz: Sequence[float], yaw_rad: float, height_m: float) -> NDArray[np.float64]:
    """``T_cam_to_world`` (4, 4) of a level camera ``height_m`` above the agent's feet."""
    T = np.eye(4)
    T[:3, :3] = yaw_rotation(yaw_rad)
    T[:3, 3] = [position_xyz[0], position_xyz[1] + height_m, position_xyz[2]]
    return T


@dataclass
class RenderedFrame:
    rgb: NDArray[np.uint8]
    depth_m: NDArray[np.float32]
    T_cam_to_world: NDArray[np.float64]
    scan: bool
    action: int | None = None  # the action executed just before this frame (None for the first)


@dataclass
class RenderedEpisode:
    episode_id: int
    scene_id: str
    frames: list[RenderedFrame] = field(default_factory=list)

    @property
    def scan_frames(self) -> int:
        return sum(1 for f in self.frames if f.scan)


Vec3 = tuple[float, float, float]


def _vec3(v: Sequence[float]) -> Vec3:
    return (float(v[0]), float(v[1]), float(v[2]))


def trajectory_poses(
    episode: Episode, actions: Sequence[int], locations: Sequence[Sequence[float]], config: AgentConfig
) -> list[tuple[Vec3, float, bool, int | None]]:
    """(position, yaw, is_scan, action before the frame) per frame: the T_init-heading scan (TURN_LEFT),
    then the ground-truth actions."""
    turn = math.radians(config.actions.turn_deg)
    yaw = quat_xyzw_to_yaw(episode.start_rotation)
    pos = _vec3(episode.start_position)
    out: list[tuple[Vec3, float, bool, int | None]] = []
    for k in range(config.registration.init_headings):
        out.append((pos, yaw + k * turn, True, None if k == 0 else TURN_LEFT))
    out.append((pos, yaw, False, TURN_LEFT))  # after the last scan turn, back at the start heading
    for i, a in enumerate(actions):
        if a == STOP:
            break
        if a == TURN_LEFT:
            yaw += turn
        elif a == TURN_RIGHT:
            yaw -= turn
        elif a == FORWARD and i + 1 < len(locations):
            pos = _vec3(locations[i + 1])
        out.append((pos, yaw, False, int(a)))
    return out


def rendered_episodes(
    split: Split, episodes: int, config: AgentConfig, max_frames: int = 60, seed: int = 0
) -> Iterator[RenderedEpisode]:
    """Generates ``episodes`` episodes of ``split`` (one per house) and renders their frames."""
    gen = generate_split(split, houses=episodes, per_house=1, seed=seed, config=config)
    cam = config.camera
    for ep in gen.episodes:
        gt = gen.ground_truth[ep.episode_id]
        house = house_from_scene_id(ep.scene_id)
        out = RenderedEpisode(ep.episode_id, ep.scene_id)
        with HouseRenderer(house, cam.width_px, cam.height_px, cam.hfov_deg, cam.height_m) as renderer:
            for pos, yaw, scan, act in trajectory_poses(ep, gt.actions, gt.locations, config)[:max_frames]:
                f = renderer.render(pos, yaw, depth=True)
                assert f.depth is not None
                T = camera_pose(pos, yaw, cam.height_m)
                out.frames.append(RenderedFrame(f.rgb, f.depth, T, scan, act))
        yield out


# ---- depth --------------------------------------------------------------------------------------


def depth_metrics(
    pred: NDArray[np.floating], gt: NDArray[np.floating], mask: NDArray[np.bool_]
) -> dict[str, float]:
    """AbsRel, RMSE, MAE, SILog, Pearson over ``mask`` (needs >= 2 pixels)."""
    p = np.asarray(pred, dtype=np.float64)[mask]
    g = np.asarray(gt, dtype=np.float64)[mask]
    if p.size < 2:
        raise ValueError("depth metrics need at least two valid pixels")
    err = p - g
    lg = np.log(p) - np.log(g)
    silog = math.sqrt(max(float(np.mean(lg**2) - SILOG_LAMBDA * np.mean(lg) ** 2), 0.0))
    pearson = float(np.corrcoef(p, g)[0, 1]) if p.std() > 0 and g.std() > 0 else 0.0
    return {
        "absrel": float(np.mean(np.abs(err) / g)),
        "rmse_m": float(np.sqrt(np.mean(err**2))),
        "mae_m": float(np.mean(np.abs(err))),
        "silog": silog,
        "pearson": pearson,
    }


def summarize(values: Sequence[float]) -> dict[str, float]:
    v = np.asarray(values, dtype=np.float64)
    if v.size == 0:
        return {k: float("nan") for k in ("mean", "median", "std", "p25", "p75")}
    return {
        "mean": float(v.mean()),
        "median": float(np.median(v)),
        "std": float(v.std()),
        "p25": float(np.percentile(v, 25)),
        "p75": float(np.percentile(v, 75)),
    }


def world_points(frame: RenderedFrame, config: AgentConfig) -> NDArray[np.float64]:
    """Simulator world points (H, W, 3) of a frame's pixels (zeros where the depth is invalid)."""
    d = frame.depth_m
    ok = np.isfinite(d) & (d > 0)
    pts = backproject(np.where(ok, d, 0.0).astype(np.float32), ok, config.camera.hfov_deg).astype(np.float64)
    out: NDArray[np.float64] = pts @ frame.T_cam_to_world[:3, :3].T + frame.T_cam_to_world[:3, 3]
    return out


def episode_s0(model: EmulatedMonoDepth, episode: RenderedEpisode, config: AgentConfig) -> float | None:
    """s0 from the scan frames, and more frames after them until enough estimates are valid."""
    scale = MetricScale(config)
    for t, f in enumerate(episode.frames):
        if not f.scan and not scale.needs_more_headings:
            break
        depth, conf, valid = model.predict(f.depth_m, f.rgb, t, world_points(f, config))
        pts = backproject(depth, valid, config.camera.hfov_deg)
        scale.observe(GeometryResult(depth, conf, pts, valid, metric=False), t)
    return scale.s0


def evaluate_depth(episodes: Sequence[RenderedEpisode], config: AgentConfig) -> dict[str, Any]:
    """Per-frame depth metrics of the emulated monocular depth, aggregated across frames."""
    model = EmulatedMonoDepth(config.backends.emulated_depth)
    rows: dict[str, list[float]] = {
        k: []
        for k in (
            "absrel_s0",
            "absrel_med",
            "absrel_s0_near",
            "absrel_med_near",
            "rmse_m",
            "mae_m",
            "silog",
            "pearson",
        )
    }
    no_scale = 0
    frames = 0
    for ep in episodes:
        model.reset(ep.episode_id)
        s0 = episode_s0(model, ep, config)
        if s0 is None:
            no_scale += 1
        for t, f in enumerate(ep.frames):
            depth, _, valid = model.predict(f.depth_m, f.rgb, t, world_points(f, config))
            mask = valid & np.isfinite(f.depth_m) & (f.depth_m > 0)
            if mask.sum() < 2:
                continue
            frames += 1
            gt = f.depth_m
            med = depth * (np.median(gt[mask]) / np.median(depth[mask]))
            near = mask & (gt < NEAR_M)
            m_med = depth_metrics(med, gt, mask)
            rows["absrel_med"].append(m_med["absrel"])
            if near.sum() >= 2:
                rows["absrel_med_near"].append(depth_metrics(med, gt, near)["absrel"])
            if s0 is not None:
                m = depth_metrics(depth * s0, gt, mask)
                rows["absrel_s0"].append(m["absrel"])
                for k in ("rmse_m", "mae_m", "silog", "pearson"):
                    rows[k].append(m[k])
                if near.sum() >= 2:
                    rows["absrel_s0_near"].append(depth_metrics(depth * s0, gt, near)["absrel"])
    out: dict[str, Any] = {k: summarize(v) for k, v in rows.items()}
    out["frames"] = frames
    out["episodes"] = len(episodes)
    out["episodes_without_scale"] = no_scale
    out["paper_band"] = list(PAPER_DEPTH_BAND)
    out["outside_paper_range"] = outside_paper_range(out)
    return out


#: the band (ours / paper) the emulated depth is calibrated to stay in on the paper's depth figures
#: (graph/README.md section 5): outside it, mono numbers measured with it do not stand for the
#: paper's model
PAPER_DEPTH_BAND = (1 / 1.5, 1.5)
#: the figures checked against the band: the relative error magnitudes (errors in metres, RMSE and
#: MAE, scale with the houses' depth range, not with the model; Pearson is bounded near 1)
CHECKED_DEPTH = ("absrel_s0", "absrel_med", "silog")


def outside_paper_range(result: dict[str, Any]) -> list[str]:
    """The checked depth figures (mean and median) outside :data:`PAPER_DEPTH_BAND` of the paper's."""
    lo, hi = PAPER_DEPTH_BAND
    out = []
    for key in CHECKED_DEPTH:
        for stat in ("mean", "median"):
            ours, ref = float(result[key][stat]), PAPER_DEPTH[key][stat]
            if not (math.isfinite(ours) and lo <= ours / ref <= hi):
                out.append(f"{key} {stat} {ours:.4f} is {ours / ref:.2f}x the paper's {ref:.4f}")
    return out


# ---- pose ---------------------------------------------------------------------------------------


@dataclass
class PoseRun:
    est: list[rust_tools.Sim3]
    gt: list[rust_tools.Sim3]
    failed: int
    frames: int


def run_pose(
    episode: RenderedEpisode, config: AgentConfig, use_filter: bool, use_motion_prior: bool = True
) -> PoseRun:
    """Our mono pipeline over one episode, starting at the ground-truth first pose.

    With ``use_motion_prior`` (the agent's way, graph.nodes.initialization) the pipeline is told
    each commanded action, the scan headings are loop closed (``GeometryPipeline.scan_headings``)
    and odometry restarts in metres at the start pose once the scan is back at its first heading;
    without, the frames are registered one after the other with no prior (the paper's bare
    pipeline)."""
    geometry = EmulatedMonoGeometry(config, episode.episode_id)
    desc = EmbeddedDescriptor(config.backends.descriptor_stride, config.backends.descriptor_radius)
    pipe = GeometryPipeline(config, geometry, desc, use_descriptor_filter=use_filter)
    T0 = rust_tools.Sim3.from_matrix(episode.frames[0].T_cam_to_world, 1e-6)
    pipe.reset(T0, episode_seed=episode.episode_id)
    est: list[rust_tools.Sim3] = []
    gt: list[rust_tools.Sim3] = []
    scan: list[FrameGeometry] = []
    failed = 0
    scanning = True
    for t, f in enumerate(episode.frames):
        if scanning and not f.scan:
            pipe.finish_scan()
            scanning = False
            if use_motion_prior:
                headings = pipe.scan_headings(scan, [g.rgb for g in episode.frames[: len(scan)]], TURN_LEFT)
                if headings is not None:
                    est[: len(scan)] = [T0 @ yaw_rotation_sim3(h, [0.0, 0.0, 0.0]) for h in headings]
                pipe.odometry.reset(T0)  # back at the first heading: navigation starts here
        # the simulator pose goes to the depth error model only (see EmulatedMonoGeometry)
        obs = Observation(rgb=f.rgb, depth_m=f.depth_m, T_cam_to_world=f.T_cam_to_world)
        actions = ([] if f.action is None else [f.action]) if use_motion_prior else None
        out = pipe.process(obs, t, actions)
        if scanning:
            scan.append(out)
        if t > 0 and not out.fusion_ok:
            failed += 1
        est.append(out.T_cam_to_world)
        gt.append(rust_tools.Sim3.from_matrix(f.T_cam_to_world, 1e-6))
    return PoseRun(est, gt, failed, len(episode.frames))


def pose_errors(run: PoseRun) -> tuple[float, float]:
    est_p = np.array([T.translation for T in run.est])
    gt_p = np.array([T.translation for T in run.gt])
    return float(rust_tools.ate_rmse(est_p, gt_p)), float(rust_tools.rte_rmse(run.est, run.gt))


def write_tum(path: Path, poses: Sequence[rust_tools.Sim3]) -> None:
    """TUM trajectory: ``timestamp tx ty tz qx qy qz qw`` (camera-to-world), one line per frame."""
    lines = []
    for i, T in enumerate(poses):
        t = T.translation
        q = T.quat_xyzw
        lines.append(
            f"{float(i):.1f} {t[0]:.6f} {t[1]:.6f} {t[2]:.6f} {q[0]:.6f} {q[1]:.6f} {q[2]:.6f} {q[3]:.6f}"
        )
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")


def evaluate_pose(
    episodes: Sequence[RenderedEpisode], config: AgentConfig, out_dir: Path | None = None
) -> dict[str, Any]:
    result: dict[str, Any] = {}
    for name, use in (("with_filter", True), ("without_filter", False)):
        ates, rtes = [], []
        failed = frames = 0
        for ep in episodes:
            run = run_pose(ep, config, use)
            ate, rte = pose_errors(run)
            ates.append(ate)
            rtes.append(rte)
            failed += run.failed
            frames += run.frames - 1
            if out_dir is not None:
                write_tum(out_dir / f"episode_{ep.episode_id}" / f"{name}.txt", run.est)
                write_tum(out_dir / f"episode_{ep.episode_id}" / "gt.txt", run.gt)
        result[name] = {
            "ate_rmse_m": float(np.mean(ates)) if ates else float("nan"),
            "rte_rmse_m": float(np.mean(rtes)) if rtes else float("nan"),
            "failed_share": failed / frames if frames else float("nan"),
            "frames": frames,
        }
    result["episodes"] = len(episodes)
    return result


# ---- commands -----------------------------------------------------------------------------------

#: the paper's figures (Tables depth_metrics, depth_metrics_decomp, pose_metrics) for comparison
PAPER_DEPTH = {
    "absrel_s0": {"mean": 0.5874, "median": 0.2643},
    "absrel_med": {"mean": 0.0493, "median": 0.0319},
    "absrel_s0_near": {"mean": 0.5875, "median": 0.2629},
    "absrel_med_near": {"mean": 0.0484, "median": 0.0299},
    "rmse_m": {"mean": 0.6339, "median": 0.4863},
    "mae_m": {"mean": 0.5371, "median": 0.3941},
    "silog": {"mean": 0.1486, "median": 0.1128},
    "pearson": {"mean": 0.9107, "median": 0.9723},
}
PAPER_POSE = {
    "without_filter": {"ate_rmse_m": 0.322, "rte_rmse_m": 0.150},
    "with_filter": {"ate_rmse_m": 0.318, "rte_rmse_m": 0.092},
}


def print_depth_tables(result: dict[str, Any]) -> None:
    print(
        f"depth of the emulated monocular model: {result['frames']} frames, {result['episodes']} episodes "
        f"({result['episodes_without_scale']} without a valid s0)"
    )
    print("\nTable depth_metrics (fixed s0)")
    cols = ("absrel_s0", "rmse_m", "mae_m", "silog", "pearson")
    print(f"{'':8s}" + "".join(f"{c:>12s}" for c in ("AbsRel", "RMSE m", "MAE m", "SILog", "Pearson")))
    for stat in ("mean", "median", "std", "p25", "p75"):
        print(f"{stat:8s}" + "".join(f"{result[c][stat]:12.4f}" for c in cols))
    print("\nTable depth_metrics_decomp")
    decomp = ("absrel_s0", "absrel_med", "absrel_s0_near", "absrel_med_near")
    print(
        f"{'':8s}"
        + "".join(f"{c:>17s}" for c in ("AbsRel_s0", "AbsRel_med", "AbsRel_s0<5m", "AbsRel_med<5m"))
    )
    for stat in ("mean", "median", "p25", "p75"):
        print(f"{stat:8s}" + "".join(f"{result[c][stat]:17.4f}" for c in decomp))
    print("\nours / paper")
    for key, ref in PAPER_DEPTH.items():
        print(
            f"  {key:16s} mean {result[key]['mean']:.4f} / {ref['mean']:.4f}   "
            f"median {result[key]['median']:.4f} / {ref['median']:.4f}"
        )
    for line in depth_range_warnings(result):
        print(line, file=sys.stderr)


def depth_range_warnings(result: dict[str, Any]) -> list[str]:
    """Warning lines when the emulated depth left the paper's range (:func:`outside_paper_range`)."""
    outside = result.get("outside_paper_range") or []
    if not outside:
        return []
    lo, hi = result.get("paper_band", PAPER_DEPTH_BAND)
    return [
        f"warning: the emulated depth is outside {lo:.2f}-{hi:.2f}x of the paper's figures, so mono "
        "results measured with it do not stand for the paper's depth model:",
        *(f"  {o}" for o in outside),
    ]


def print_pose_table(result: dict[str, Any]) -> None:
    print(f"pose of our mono pipeline: {result['episodes']} episodes")
    print(
        f"{'mode':24s}{'ATE RMSE m':>12s}{'RTE RMSE m':>12s}{'failed':>9s}"
        f"{'paper ATE':>11s}{'paper RTE':>11s}"
    )
    for key, label in (("without_filter", "w/o descriptor filter"), ("with_filter", "w/ descriptor filter")):
        r, p = result[key], PAPER_POSE[key]
        print(
            f"{label:24s}{r['ate_rmse_m']:12.3f}{r['rte_rmse_m']:12.3f}{100 * r['failed_share']:8.1f}%"
            f"{p['ate_rmse_m']:11.3f}{p['rte_rmse_m']:11.3f}"
        )
