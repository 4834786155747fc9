"""``lgvln bench world``: throughput of the house env, beside a reference renderer in the same process.

Measured on generated val_unseen houses at the configured resolution (224 x 224 by default):

- ``steps_per_second``: ``env.step`` calls per second with RGB + depth observations (random
  FORWARD/TURN actions, collisions and metrics included);
- ``render_rgbd_ms``: our RGB + depth render alone (one ``mjr_render``, one ``mjr_readPixels``, view
  culling), median over the same poses;
- the reference: ``mujoco.Renderer`` (MuJoCo's Python renderer) on the same model and poses, an RGB
  render then a depth render, no culling; ``speedup_vs_reference`` is the ratio of the medians;
- ``segmentation_extra_ms``: what asking for the instance segmentation adds to a frame;
- ``reset_ms_new_house`` / ``reset_ms_same_house``: ``env.reset`` to an episode in another house
  (house generation, grid, scene compile, GL context) and in the house already loaded.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from evals.datasets.r2r_ce import Episode
from evals.world.env import HouseEnv, WorldConfig
from evals.world.render import HouseRenderer, gl_backend


def _median_ms(samples: list[float]) -> float:
    return 1e3 * statistics.median(samples) if samples else float("nan")


def _reference_ms(renderer: HouseRenderer, poses: list[tuple[np.ndarray[Any, Any], float]]) -> float:
    """``mujoco.Renderer``: RGB then depth, as two renders, on our model and poses."""
    import mujoco

    model, data = renderer.model, renderer.data
    model.geom_rgba[:, 3] = 1.0  # no culling
    ref = mujoco.Renderer(model, renderer.height, renderer.width)
    times = []
    try:
        for pos, yaw in poses:
            data.mocap_pos[0] = pos
            data.mocap_quat[0] = (np.cos(yaw / 2.0), 0.0, np.sin(yaw / 2.0), 0.0)
            mujoco.mj_kinematics(model, data)
            mujoco.mj_camlight(model, data)
            t0 = time.perf_counter()
            ref.update_scene(data, camera="eye")
            ref.render()
            ref.enable_depth_rendering()
            ref.render()
            ref.disable_depth_rendering()
            times.append(time.perf_counter() - t0)
    finally:
        ref.close()
    return _median_ms(times)


def run_world_bench(episodes: Sequence[Episode], steps: int = 300, seed: int = 0) -> dict[str, Any]:
    """Runs the measurements above on ``episodes`` (``lgvln bench world``: two generated val_unseen
    episodes per house); ``seed`` draws the random actions. See the module docstring for the keys."""
    if not episodes or steps <= 0:
        raise ValueError(
            f"need episodes and a positive step count, got {len(episodes)} episodes, {steps} steps"
        )
    env = HouseEnv(episodes=episodes, config=WorldConfig(depth=True))
    rng = np.random.default_rng(seed)
    try:
        # resets: alternate between houses, then stay in one
        new_house: list[float] = []
        same_house: list[float] = []
        for ep in env.episodes:
            changed = env.loaded_scene_id != ep.scene_id
            t0 = time.perf_counter()
            env.reset(options={"episode_id": ep.episode_id})
            (new_house if changed else same_house).append(time.perf_counter() - t0)
        # steps with RGB + depth
        step_times, poses, geoms = [], [], []
        env.reset(options={"episode_id": env.episodes[0].episode_id})
        done_steps = 0
        while done_steps < steps:
            action = int(rng.choice([1, 2, 3], p=[0.7, 0.15, 0.15]))
            t0 = time.perf_counter()
            _, _, terminated, truncated, _ = env.step(action)
            step_times.append(time.perf_counter() - t0)
            done_steps += 1
            poses.append((np.array(env.get_agent_state().position), env.agent_yaw_rad))
            geoms.append(env.renderer.geoms_drawn)
            if terminated or truncated:
                env.reset()
        renderer = env.renderer
        poses = poses[-min(len(poses), 120) :]
        rgbd, seg = [], []
        for pos, yaw in poses:
            t0 = time.perf_counter()
            renderer.render(pos, yaw, depth=True)
            t1 = time.perf_counter()
            renderer.render(pos, yaw, depth=True, semantic=True)
            t2 = time.perf_counter()
            rgbd.append(t1 - t0)
            seg.append(t2 - t1)
        ours_ms = _median_ms(rgbd)
        ref_ms = _reference_ms(renderer, poses)
        total_geoms = renderer.ngeom
    finally:
        env.close()
    return {
        "backend": gl_backend(),
        "resolution": [env.config.width_px, env.config.height_px],
        "houses": len({ep.scene_id for ep in episodes}),
        "steps": len(step_times),
        "steps_per_second": len(step_times) / sum(step_times),
        "step_ms_median": _median_ms(step_times),
        "render_rgbd_ms": ours_ms,
        "reference_mujoco_renderer_rgb_then_depth_ms": ref_ms,
        "speedup_vs_reference": ref_ms / ours_ms,
        "segmentation_extra_ms": _median_ms(seg) - ours_ms,
        "reset_ms_new_house": _median_ms(new_house),
        "reset_ms_same_house": _median_ms(same_house),
        "geoms_in_house": total_geoms,
        "geoms_drawn_mean": float(np.mean(geoms)),
    }
