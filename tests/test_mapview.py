"""``lgvln map`` (evals.mapview): the truth is drawn in the frame of the agent's map.

With our odometry (mono) the agent's world starts at the start pose; the true trajectory and the
goal must be carried into it, or the picture shows a difference of frames instead of the agent's
error (README, ``lgvln map``)."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from evals.mapview import sim_to_agent_xz

coord = st.floats(-50.0, 50.0, allow_nan=False)
angle = st.floats(-math.pi, math.pi, allow_nan=False)


@given(coord, coord, angle, st.floats(0.0, 20.0), angle)
def test_a_point_ahead_of_the_start_lies_ahead_in_the_agent_world(
    sx: float, sz: float, yaw: float, dist: float, bearing: float
) -> None:
    # heading yaw looks along (-sin yaw, -cos yaw) in the simulator's floor (Habitat: yaw 0 is -z)
    a = yaw + bearing
    p = (sx - dist * math.sin(a), sz - dist * math.cos(a))
    x, z = sim_to_agent_xz(p, (sx, sz), yaw)
    # in the agent's world the start heading is yaw 0: the point lies at `bearing` from -z
    assert math.isclose(x, -dist * math.sin(bearing), abs_tol=1e-9)
    assert math.isclose(z, -dist * math.cos(bearing), abs_tol=1e-9)


def test_the_start_is_the_origin() -> None:
    assert sim_to_agent_xz((3.0, -2.0), (3.0, -2.0), 1.1) == (0.0, 0.0)


@pytest.mark.slow
def test_a_mono_map_draws_the_truth_on_the_estimated_path(tmp_path: Path) -> None:
    """A short mono episode: the true trajectory carried into the agent's world starts where the
    estimated one starts and stays near it (a few forward steps drift by centimetres); drawn in
    the simulator's frame instead it would start metres away."""
    from evals.agent import RunSpec, build_runner, inspect_runner
    from evals.mapview import draw_thread_map
    from graph.nodes.common import pose_xz_yaw
    from graph.store import open_store

    with open_store(str(tmp_path / "m.db")) as store:
        spec = RunSpec(episode_id=1, profile="mono", max_actions=6)
        runner, ep = build_runner(spec, store)
        runner.start(
            "t", str(ep.episode_id), ep.instruction.instruction_text, ep.episode_id, {"spec": spec.to_json()}
        )
        inspector = inspect_runner(store, "t")
        last = next(s for s in inspector.snapshots("t") if s.values)
        aligned = draw_thread_map(inspector, store, "t", tmp_path / "a.png", episode=ep, agent_world=True)
        plain = draw_thread_map(inspector, store, "t", tmp_path / "s.png", episode=ep, agent_world=False)
    assert aligned["frame"] == "agent (start pose)" and plain["frame"] == "simulator"
    assert (tmp_path / "a.png").stat().st_size > 0
    env = last.values["env_state"]
    true_now = sim_to_agent_xz(
        (env["positions"][-1][0], env["positions"][-1][2]),
        (env["positions"][0][0], env["positions"][0][2]),
        env["start_yaw_rad"],
    )
    est_now = pose_xz_yaw(last.values["T_body_to_world"])[:2]
    assert math.dist(true_now, est_now) < 0.5, (true_now, est_now)
    g = ep.goals[0].position
    assert aligned["goal_xz"] == pytest.approx(
        sim_to_agent_xz((g[0], g[2]), (ep.start_position[0], ep.start_position[2]), env["start_yaw_rad"])
    )


def _house_map(frame: str) -> tuple[object, object, tuple[float, float], float]:
    """A map of a generated house's true obstacle cells near a room centre, plus one phantom
    obstacle cell in open floor; in the simulator's frame or in an agent's world that starts there
    heading 0.7 rad."""
    import numpy as np

    import rust_tools
    from evals.world.house import house_from_scene_id
    from evals.world.navigation import navigable_grid
    from evals.world.spec import scene_id_for_seed
    from graph.config import MappingConfig

    grid = navigable_grid(house_from_scene_id(scene_id_for_seed(3)))
    open_cells = np.argwhere(grid.clearance_m > 1.0)
    r0, c0 = (int(v) for v in open_cells[len(open_cells) // 2])
    centre = grid.cell_to_world(r0, c0)
    start, yaw = centre, 0.7
    pts: list[tuple[float, float, float]] = []
    rows, cols = np.nonzero(grid.clearance_m <= 0.0)
    for r, c in zip(rows, cols, strict=True):
        x, z = grid.cell_to_world(int(r), int(c))
        if math.dist((x, z), centre) < 3.0:
            pts += [(x, 0.5, z), (x, 0.02, z)]
    phantom = grid.cell_to_world(r0 + 4, c0)  # 0.2 m from the centre: open floor
    pts += [(phantom[0], 0.5, phantom[1])]
    for dx in np.arange(-1.0, 1.0, 0.05):  # floor around the centre, seen and free
        for dz in np.arange(-1.0, 1.0, 0.05):
            pts.append((centre[0] + dx, 0.02, centre[1] + dz))
    if frame == "agent":
        pts = [(a, y, b) for (x, y, z) in pts for (a, b) in [sim_to_agent_xz((x, z), start, yaw)]]
    m = rust_tools.GlobalMap(MappingConfig().map_params())
    m.integrate(np.asarray(pts, np.float32), np.ones(len(pts), np.float32), 0.0)
    window_centre = (0.0, 0.0) if frame == "agent" else centre
    return m.local_window(window_centre, 160), grid, start, yaw


@pytest.mark.parametrize("frame", ["simulator", "agent"])
def test_map_accuracy_counts_the_phantom_and_the_free_space_it_takes(frame: str) -> None:
    from evals.mapview import map_accuracy

    win, grid, start, yaw = _house_map(frame)
    acc = map_accuracy(win, grid, start if frame == "agent" else None, yaw)
    assert acc["occupied_cells"] > 20
    # one phantom cell among the true obstacle cells (rounding may split it over two cells)
    assert 0 < acc["phantom_share"] <= 2.5 / acc["occupied_cells"]
    assert 0 < acc["free_lost_share"] <= 2.5 / acc["seen_free_cells"]
    # the same map read in the wrong frame is mostly phantoms
    if frame == "agent":
        wrong = map_accuracy(win, grid, None, 0.0)
        assert wrong["phantom_share"] > 10 * acc["phantom_share"]
