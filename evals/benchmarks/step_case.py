"""Benchmark case ``step``: one whole mapping-and-planning step, ours vs the numpy reference.

Identical inputs in one process: the room of ``step_scene`` after 12-heading scans from two
earlier positions (fused into both maps, untimed: the map a mid-episode step works on). The
timed step fuses one more 224x224 frame (50,176 world points with confidence, value and an
8-dim feature), takes the 480x480 window around the agent and plans: safe region, semantic
SLIC, waypoint, FMM field, short-term goal, action. Ours is ``GlobalMap.integrate`` +
``GlobalMap.plan`` (the window, then ``plan_step``; FMM stopped once the agent's cell is
settled); the reference is ``step_reference`` (numpy / scipy / scikit-fmm / scikit-image).
Parameters from ``graph.config.MappingConfig``. Times are medians over ``repeats`` steps, each
fusing the frame again into both maps; the accuracy keys compare the two safe regions (same
definition: exact EDT in both) and the chosen actions.

``ours_integrate_rays_ms`` is the same frame fused with free-space rays from the camera centre
(``GlobalMap.integrate_pixels`` with ``ray_origin``, as the agent fuses), on a third map with the
same scans, beside ``ours_integrate_pixels_ms``, the same call without rays: their difference is
what the rays cost. The numpy reference has no rays, so these two have no reference column.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import numpy as np

import rust_tools
from evals.benchmarks.step_reference import DenseMap, reference_plan
from evals.benchmarks.step_scene import (
    CAMERA_HEIGHT_M,
    FEATURE_DIM,
    HEIGHT_PX,
    WIDTH_PX,
    Frame,
    initial_scan,
    render,
)
from evals.benchmarks.timing import median_ms
from graph.config import AgentConfig, MappingConfig
from graph.mapstore import new_map

AGENT_XZ = (-1.5, -0.3)
YAW_RAD = 0.0
SCAN_POSITIONS = ((-1.5, 1.5), (1.5, 1.5))


def _ours_step(
    m: rust_tools.GlobalMap, f: Frame, cfg: MappingConfig, with_grids: bool = False
) -> tuple[dict[str, float], rust_tools.PlanOutcome]:
    t0 = time.perf_counter()
    m.integrate(f.points_world, f.confidence, 0.0, values=f.values, features=f.features)
    t1 = time.perf_counter()
    out = m.plan(AGENT_XZ, YAW_RAD, cfg.plan_params(), with_grids=with_grids)
    t3 = time.perf_counter()
    plan_ms = sum(out.stage_ms.values())
    # the window is filled inside ``plan``: it is the part of its time not in a planner stage
    t2 = t1 + ((t3 - t1) - plan_ms / 1e3)
    t3 = time.perf_counter()
    stages = {"integrate": (t1 - t0) * 1e3, "window": (t2 - t1) * 1e3}
    stages.update(out.stage_ms)
    stages["total"] = (t3 - t0) * 1e3
    return stages, out


def _ref_step(m: DenseMap, f: Frame, cfg: MappingConfig) -> tuple[dict[str, float], dict[str, Any]]:
    t0 = time.perf_counter()
    m.integrate(f.points_world, f.confidence, 0.0, f.values, f.features)
    t1 = time.perf_counter()
    win = m.window(AGENT_XZ, cfg.local_window_cells)
    t2 = time.perf_counter()
    out = reference_plan(win, AGENT_XZ, YAW_RAD, cfg)
    t3 = time.perf_counter()
    stages = {"integrate": (t1 - t0) * 1e3, "window": (t2 - t1) * 1e3}
    stages.update(out["stage_ms"])
    stages["total"] = (t3 - t0) * 1e3
    return stages, out


def _rays_ms(f: Frame, repeats: int) -> dict[str, float]:
    """Median ms of fusing ``f`` on its pixel grid without and with free-space rays."""
    m = new_map(AgentConfig(), 0)
    for s in (frame for xz in SCAN_POSITIONS for frame in initial_scan(xz)):
        m.integrate(s.points_world, s.confidence, 0.0)
    pts, conf = f.points_world.reshape(HEIGHT_PX, WIDTH_PX, 3), f.confidence.reshape(HEIGHT_PX, WIDTH_PX)
    select = np.ones((HEIGHT_PX, WIDTH_PX), dtype=bool)
    origin = (AGENT_XZ[0], CAMERA_HEIGHT_M, AGENT_XZ[1])
    plain, _ = median_ms(lambda: m.integrate_pixels(pts, conf, select, 0.0), repeats)
    rays, _ = median_ms(lambda: m.integrate_pixels(pts, conf, select, 0.0, ray_origin=origin), repeats)
    return {"ours_integrate_pixels_ms": plain, "ours_integrate_rays_ms": rays}


def _medians(runs: list[dict[str, float]]) -> dict[str, float]:
    return {k: statistics.median(r[k] for r in runs) for k in runs[0]}


def run_step_case(seed: int = 0, repeats: int = 7) -> dict[str, float]:
    """Keys ours_ms, ref_ms, ratio, ours_<stage>_ms, ref_<stage>_ms, region_iou, same_action."""
    del seed  # the scene is deterministic
    cfg = MappingConfig()
    ours_map, ref_map = new_map(AgentConfig(mapping=cfg), FEATURE_DIM), DenseMap(cfg, FEATURE_DIM)
    for f in (frame for xz in SCAN_POSITIONS for frame in initial_scan(xz)):
        ours_map.integrate(f.points_world, f.confidence, 0.0, values=f.values, features=f.features)
        ref_map.integrate(f.points_world, f.confidence, 0.0, f.values, f.features)
    frame = render(AGENT_XZ, YAW_RAD)
    _ours_step(ours_map, frame, cfg)  # warm-up
    _ref_step(ref_map, frame, cfg)
    ours_runs, ref_runs = [], []
    for _ in range(repeats):
        ours_runs.append(_ours_step(ours_map, frame, cfg)[0])
        ref_runs.append(_ref_step(ref_map, frame, cfg)[0])
    ours, ref = _medians(ours_runs), _medians(ref_runs)
    _, ours_out = _ours_step(ours_map, frame, cfg, with_grids=True)  # the region, for accuracy
    _, ref_out = _ref_step(ref_map, frame, cfg)
    a, b = ours_out.region, ref_out["region"]
    assert a is not None  # with_grids
    union = int(np.sum(a | b))
    result: dict[str, float] = {
        "ours_ms": ours["total"],
        "ref_ms": ref["total"],
        "ratio": ref["total"] / ours["total"],
        "region_iou": float(np.sum(a & b)) / union if union else 1.0,
        "region_cells": float(np.sum(a)),
        "candidates_ours": float(len(ours_out.candidates)),
        "candidates_ref": float(len(ref_out["candidates"])),
        "same_action": float(ours_out.action == ref_out["action"]),
        "fmm_settled": float(ours_out.fmm_settled),
    }
    for k in ours:
        if k != "total":
            result[f"ours_{k}_ms"] = ours[k]
            result[f"ref_{k}_ms"] = ref[k]
    result.update(_rays_ms(frame, repeats))
    return result
