"""The agent-trajectory drift evaluation (evals/drift_eval.py): its per-frame measures on frames
with known errors, the episode summary, and a closed-loop run whose truth is exact (oracle)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

import rust_tools
from evals.drift_eval import AgentTrajectories, FrameDrift, episode_drift, frame_drift, run_agent_trajectories
from evals.perception_eval import camera_pose
from graph.perception.registration import yaw_rotation_sim3


@dataclass
class _Frame:
    frame_index: int
    depth: np.ndarray
    confidence: np.ndarray
    valid: np.ndarray
    T_cam_to_world: rust_tools.Sim3
    fusion_ok: bool = True


def _frame(
    depth_factor: float, pose_scale: float, yaw_deg: float, xz: tuple[float, float]
) -> tuple[_Frame, np.ndarray]:
    rng = np.random.default_rng(0)
    truth = rng.uniform(0.5, 6.0, (24, 32)).astype(np.float32)
    T = yaw_rotation_sim3(math.radians(yaw_deg), [xz[0], 1.25, xz[1]])
    T = rust_tools.Sim3(pose_scale, T.quat_xyzw, list(T.translation))
    f = _Frame(
        3, (truth * depth_factor).astype(np.float32), np.ones_like(truth), np.ones(truth.shape, bool), T
    )
    return f, truth


@pytest.mark.parametrize("depth_factor,pose_scale", [(1.0, 1.0), (1.3, 1.0), (1.0, 0.8), (1.2, 1.1)])
def test_k_is_the_scale_of_the_points_in_the_world(depth_factor: float, pose_scale: float) -> None:
    f, truth = _frame(depth_factor, pose_scale, 0.0, (0.0, 0.0))
    d = frame_drift(f, truth, camera_pose((0.0, 0.0, 0.0), 0.0, 1.25), tau_geo=0.0)
    assert d.k == pytest.approx(depth_factor * pose_scale, rel=1e-5)
    assert d.absrel_s0 == pytest.approx(abs(depth_factor - 1.0), abs=1e-5)
    assert d.absrel_med == pytest.approx(0.0, abs=1e-5)


def test_heading_and_position_errors_are_unaligned() -> None:
    f, truth = _frame(1.0, 1.0, 10.0, (1.0, 2.0))
    T_true = camera_pose((1.3, 0.0, 2.4), math.radians(3.0), 1.25)
    d = frame_drift(f, truth, T_true, tau_geo=0.0)
    assert d.heading_err_deg == pytest.approx(7.0, abs=1e-6)
    assert d.position_err_m == pytest.approx(0.5, abs=1e-6)
    # the sign says which way, across the +-180 deg seam too
    f2, _ = _frame(1.0, 1.0, -178.0, (0.0, 0.0))
    d2 = frame_drift(f2, truth, camera_pose((0.0, 0.0, 0.0), math.radians(178.0), 1.25), tau_geo=0.0)
    assert d2.heading_err_deg == pytest.approx(4.0, abs=1e-6)


def test_unconfident_pixels_do_not_count() -> None:
    f, truth = _frame(1.0, 1.0, 0.0, (0.0, 0.0))
    f.depth[:, :20] *= 3.0
    f.confidence[:, :20] = 0.0
    d = frame_drift(f, truth, camera_pose((0.0, 0.0, 0.0), 0.0, 1.25), tau_geo=0.1)
    assert d.k == pytest.approx(1.0, rel=1e-5)


def test_episode_summary_end_is_a_median_and_worst_a_max() -> None:
    ks = [1.0, 1.0, 1.5, 1.1, 1.1, 1.1, 1.2, 1.1]
    frames = [FrameDrift(i, True, k, float(i), 0.1 * i, None, None) for i, k in enumerate(ks)]
    frames.append(FrameDrift(99, False, 3.0, -20.0, 0.0, None, None))  # not fused: its k is not counted
    e = episode_drift(7, {"outcome": "stopped", "metrics": {"success": 1.0, "distance_to_goal": 1.5}}, frames)
    assert e.k_end == pytest.approx(1.1)
    assert e.abs_log_k_worst == pytest.approx(math.log(1.5))
    assert e.heading_err_end_deg == 20.0 and e.heading_err_worst_deg == 20.0
    assert e.success and e.ne_m == 1.5
    assert e.fused_share == pytest.approx(8 / 9)


@pytest.mark.slow
def test_oracle_agent_has_no_drift() -> None:
    """The oracle's depth and pose are the simulator's: k 1, no heading or position error, on the
    agent's own closed-loop path."""
    s = run_agent_trajectories(AgentTrajectories(profile="oracle", limit=1, max_actions=6), with_series=True)
    assert s["episodes"] == 1 and s["frames"] >= 5
    series = s["series"]["1"]
    assert all(abs(math.log(f["k"])) < 1e-3 for f in series if f["k"] is not None)
    assert all(abs(f["heading_err_deg"]) < 1e-3 and f["position_err_m"] < 1e-3 for f in series)
