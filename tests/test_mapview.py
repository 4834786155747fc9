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
