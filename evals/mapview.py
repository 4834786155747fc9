"""``lgvln map``: the map a thread built, drawn from its checkpoints with a legend.

Everything comes from the store: the global map of the chosen checkpoint (its manifest's tiles),
the agent's estimated trajectory (its body pose at every checkpoint up to it, and the pose history
the state keeps), the waypoints it chose, and the true trajectory the simulator recorded in the
state's environment snapshot. The goal comes from the thread's episode. No environment, renderer or
perception is built.

Everything is drawn in the frame of the agent's map. With the simulator's pose (oracle, hybrid)
that is the simulator's world. With our odometry (mono, models) it is the agent's own world: the
body at the start is the origin and the start heading is yaw 0, looking along -z. The truth (the
true trajectory and the goal) is then carried into that frame through the true start pose, so a
wall of the map on the true path's side, or an estimated path beside the true one, shows the error
the agent made (drift, scale), not a difference of frames.

Colours: obstacles (occupied cells) red; traversable floor green, brighter where the value map is
higher; unknown dark grey; estimated trajectory orange, true trajectory cyan; waypoints yellow
diamonds; the goal a magenta star (with the 3 m success circle); start blue, agent white.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from PIL import Image, ImageDraw

from graph.config import AgentConfig
from graph.mapstore import load_map
from graph.nodes.common import pose_xz_yaw

OBSTACLE = (200, 40, 40)
UNKNOWN = (38, 38, 44)
ESTIMATED = (255, 150, 30)
TRUE = (40, 220, 235)
WAYPOINT = (250, 230, 60)
GOAL = (235, 60, 235)
START = (70, 120, 255)
AGENT = (255, 255, 255)
SCALE = 2  # pixels per map cell
LEGEND_W = 250


def _floor(value: float) -> tuple[int, int, int]:
    v = min(1.0, max(0.0, value))
    return (int(35 + 45 * v), int(95 + 160 * v), int(40 + 40 * v))


def sim_to_agent_xz(
    p_xz: tuple[float, float], start_xz: tuple[float, float], start_yaw_rad: float
) -> tuple[float, float]:
    """A simulator floor point in the agent's own world, whose origin is the start position and
    whose yaw 0 is the start heading ``start_yaw_rad`` (the inverse of the start pose, about +y)."""
    dx, dz = p_xz[0] - start_xz[0], p_xz[1] - start_xz[1]
    c, s = math.cos(start_yaw_rad), math.sin(start_yaw_rad)
    return (c * dx - s * dz, s * dx + c * dz)


def agent_to_sim_xz(
    x: NDArray[np.float64], z: NDArray[np.float64], start_xz: tuple[float, float], start_yaw_rad: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The inverse of :func:`sim_to_agent_xz`, over arrays of agent-world floor points."""
    c, s = math.cos(start_yaw_rad), math.sin(start_yaw_rad)
    return start_xz[0] + c * x + s * z, start_xz[1] - s * x + c * z


#: a map obstacle farther than this from every true obstacle is a phantom (the agent's radius
#: 0.1 m plus its d_safe 0.25 m rounded down: nearer ones only thicken a true obstacle)
PHANTOM_CLEARANCE_M = 0.3


def map_accuracy(
    win: Any, grid: Any, start_xz: tuple[float, float] | None, start_yaw_rad: float
) -> dict[str, Any]:
    """The map of a window against the house's true navigable grid (``evals.world.navigation``).

    Window cells are carried into the simulator's frame (from the agent's own world through the
    start pose when ``start_xz`` is given). Over the cells inside the house: ``phantom_share``, the
    share of occupied cells farther than :data:`PHANTOM_CLEARANCE_M` from any true obstacle;
    ``free_lost_share``, the share of seen cells that far from every true obstacle that the map
    calls occupied (free space the planner cannot use)."""
    occ = np.asarray(win.occupied, bool)
    known = np.asarray(win.known, bool)
    n = occ.shape[0]
    xz = win.window_to_world_array(np.indices((n, n)).reshape(2, -1).T).reshape(n, n, 2)
    ax, az = xz[..., 0], xz[..., 1]
    if start_xz is not None:
        ax, az = agent_to_sim_xz(ax, az, start_xz, start_yaw_rad)
    gc = np.floor((ax - grid.origin_xz[0]) / grid.resolution_m).astype(np.int64)
    gr = np.floor((az - grid.origin_xz[1]) / grid.resolution_m).astype(np.int64)
    h, w = grid.navigable.shape
    inside = (gr >= 0) & (gr < h) & (gc >= 0) & (gc < w)
    gr, gc = np.clip(gr, 0, h - 1), np.clip(gc, 0, w - 1)
    in_house = inside & (grid.room_index[gr, gc] >= 0)
    far = in_house & (grid.clearance_m[gr, gc] > PHANTOM_CLEARANCE_M)
    occupied = occ & in_house
    seen_free = known & far
    return {
        "occupied_cells": int(occupied.sum()),
        "phantom_share": float((occ & far).sum() / max(1, occupied.sum())),
        "seen_free_cells": int(seen_free.sum()),
        "free_lost_share": float((occ & seen_free).sum() / max(1, seen_free.sum())),
        "clearance_m": PHANTOM_CLEARANCE_M,
    }


def draw_thread_map(
    runner: Any,
    store: Any,
    thread: str,
    out: Path,
    step: int | None = None,
    episode: Any = None,
    agent_world: bool = False,
) -> dict[str, Any]:
    """Draws the map of ``thread`` after decision step ``step`` (default: its last checkpoint).

    ``agent_world``: the thread's pose came from our odometry, so its map is in the agent's own
    world and the truth is carried into it through the true start pose (the module docs)."""
    from graph.runner import RunError

    snaps = [s for s in reversed(list(runner.snapshots(thread))) if s.values]
    if not snaps:
        raise RunError(f"thread {thread!r} has no checkpoints in {store.location}")
    chosen = snaps[-1]
    if step is not None:
        at = [s for s in snaps if int(s.values.get("step", 0)) == step]
        if not at:
            steps = sorted({int(s.values.get("step", 0)) for s in snaps})
            raise RunError(
                f"thread {thread!r} has no checkpoint after step {step} (steps {steps[0]}..{steps[-1]})"
            )
        chosen = at[-1]
    upto = snaps[: snaps.index(chosen) + 1]
    v = chosen.values
    config = AgentConfig()
    world_map, _ = load_map(config, store, v.get("map_manifest"))
    estimated = [pose_xz_yaw(s.values["T_body_to_world"])[:2] for s in upto if s.values.get("map_manifest")]
    hist = [(float(p[0]), float(p[1])) for p in v.get("pose_history", [])]
    if hist:  # the bounded pose history is finer (one pose per action, recovery turns included)
        cut = next((i for i, p in enumerate(estimated) if math.dist(p, hist[0]) < 1e-6), len(estimated))
        estimated = [*estimated[:cut], *hist]
    env_state = v.get("env_state") or {}
    positions = env_state.get("positions") or []
    true_xz = [(float(p[0]), float(p[2])) for p in positions]
    aligned = agent_world and bool(true_xz)
    start_xz = true_xz[0] if aligned else (0.0, 0.0)
    start_yaw = float(env_state.get("start_yaw_rad", 0.0)) if aligned else 0.0

    def to_map(p: tuple[float, float]) -> tuple[float, float]:
        return sim_to_agent_xz(p, start_xz, start_yaw) if aligned else p

    true_xz = [to_map(p) for p in true_xz]
    waypoints = {(round(float(w[2]), 3), round(float(w[3]), 3)) for w in v.get("waypoint_history", [])}
    for s in upto:
        wp = s.values.get("waypoint")
        if wp:
            waypoints.add((round(float(wp[0]), 3), round(float(wp[1]), 3)))
    goal = None
    if episode is not None:
        g = episode.goals[0].position
        goal = to_map((float(g[0]), float(g[2])))
    pts = [*estimated, *true_xz, *waypoints, *([goal] if goal else [])]
    if not pts:
        pts = [(0.0, 0.0)]
    res = config.mapping.resolution_m
    xs, zs = [p[0] for p in pts], [p[1] for p in pts]
    cx, cz = (min(xs) + max(xs)) / 2, (min(zs) + max(zs)) / 2
    extent_m = max(max(xs) - min(xs), max(zs) - min(zs)) + 6.0
    size = int(min(640, max(160, math.ceil(extent_m / res))))
    win = world_map.local_window((cx, cz), size)
    val = np.clip(np.nan_to_num(np.asarray(win.value, np.float32)), 0.0, 1.0)
    img = np.empty((size, size, 3), np.uint8)
    img[:] = UNKNOWN
    nav = np.asarray(win.navigable, bool)
    low, high = np.array(_floor(0.0), np.float32), np.array(_floor(1.0), np.float32)
    img[nav] = (low + (high - low) * val[nav][:, None]).astype(np.uint8)
    img[np.asarray(win.occupied, bool)] = OBSTACLE
    pic = Image.new("RGB", (size * SCALE + LEGEND_W, max(size * SCALE, 420)), (250, 250, 250))
    pic.paste(Image.fromarray(img).resize((size * SCALE, size * SCALE), Image.Resampling.NEAREST), (0, 0))
    d = ImageDraw.Draw(pic)

    def px(p: tuple[float, float]) -> tuple[float, float] | None:
        cell = win.world_to_window(p[0], p[1])
        return None if cell is None else ((cell[1] + 0.5) * SCALE, (cell[0] + 0.5) * SCALE)

    def polyline(points: list[tuple[float, float]], colour: tuple[int, int, int], width: int) -> None:
        xy = [q for q in (px(p) for p in points) if q is not None]
        if len(xy) >= 2:
            d.line(xy, fill=colour, width=width, joint="curve")

    if goal is not None and (g_px := px(goal)) is not None:
        r = 3.0 / res * SCALE  # VLN-CE success radius
        d.ellipse([g_px[0] - r, g_px[1] - r, g_px[0] + r, g_px[1] + r], outline=GOAL, width=2)
        _star(d, g_px, 9, GOAL)
    polyline(true_xz, TRUE, 4)
    polyline(estimated, ESTIMATED, 2)
    for w in sorted(waypoints):
        q = px(w)
        if q is not None:
            d.polygon(
                [(q[0], q[1] - 6), (q[0] + 6, q[1]), (q[0], q[1] + 6), (q[0] - 6, q[1])],
                fill=WAYPOINT,
                outline=(0, 0, 0),
            )
    for p, colour in (
        (true_xz[0] if true_xz else None, START),
        (estimated[-1] if estimated else None, AGENT),
    ):
        q = px(p) if p is not None else None
        if q is not None:
            d.ellipse([q[0] - 6, q[1] - 6, q[0] + 6, q[1] + 6], fill=colour, outline=(0, 0, 0))
    truth = _truth_of(win, env_state.get("scene_id"), start_xz if aligned else None, start_yaw)
    frame = "agent (start pose)" if aligned else "simulator"
    _legend(d, size * SCALE + 12, thread, int(v.get("step", 0)), res, frame)
    out.parent.mkdir(parents=True, exist_ok=True)
    pic.save(out)
    return {
        "png": str(out),
        "thread": thread,
        "step": int(v.get("step", 0)),
        "checkpoint_id": str(chosen.config["configurable"]["checkpoint_id"]),
        "estimated_poses": len(estimated),
        "true_positions": len(true_xz),
        "waypoints": len(waypoints),
        "goal_xz": goal,
        "frame": frame,
        "truth": truth,
        "window_cells": size,
    }


def _truth_of(
    win: Any, scene_id: str | None, start_xz: tuple[float, float] | None, start_yaw_rad: float
) -> dict[str, Any] | None:
    """:func:`map_accuracy` against the generated house ``scene_id`` (None for other scenes)."""
    from evals.world.house import house_from_scene_id
    from evals.world.navigation import navigable_grid

    if not scene_id:
        return None
    try:
        house = house_from_scene_id(scene_id)
    except ValueError:
        return None  # not a generated house (an R2R-CE scene): no truth to compare with
    return map_accuracy(win, navigable_grid(house), start_xz, start_yaw_rad)


def _star(d: ImageDraw.ImageDraw, c: tuple[float, float], r: float, colour: tuple[int, int, int]) -> None:
    pts = []
    for k in range(10):
        a = math.pi / 2 + k * math.pi / 5
        rr = r if k % 2 == 0 else r * 0.45
        pts.append((c[0] + rr * math.cos(a), c[1] - rr * math.sin(a)))
    d.polygon(pts, fill=colour, outline=(0, 0, 0))


def _legend(d: ImageDraw.ImageDraw, x: int, thread: str, step: int, res: float, frame: str) -> None:
    y = 12
    d.text((x, y), f"thread {thread}"[:36], fill=(0, 0, 0))
    d.text((x, y + 16), f"after step {step}", fill=(0, 0, 0))
    d.text((x, y + 32), f"frame: {frame}", fill=(0, 0, 0))
    y += 60
    entries: list[tuple[str, str, tuple[int, int, int]]] = [
        ("box", "obstacle (occupied)", OBSTACLE),
        ("box", "traversable, low value", _floor(0.0)),
        ("box", "traversable, high value", _floor(1.0)),
        ("box", "unknown", UNKNOWN),
        ("line", "estimated trajectory (agent)", ESTIMATED),
        ("line", "true trajectory (simulator)", TRUE),
        ("diamond", "waypoint", WAYPOINT),
        ("star", "goal (circle: 3 m success)", GOAL),
        ("dot", "start", START),
        ("dot", "agent now", AGENT),
    ]
    for kind, label, colour in entries:
        cy = y + 7
        if kind == "box":
            d.rectangle([x, y, x + 22, y + 14], fill=colour, outline=(0, 0, 0))
        elif kind == "line":
            d.line([x, cy, x + 22, cy], fill=colour, width=4)
        elif kind == "diamond":
            d.polygon(
                [(x + 11, cy - 6), (x + 17, cy), (x + 11, cy + 6), (x + 5, cy)],
                fill=colour,
                outline=(0, 0, 0),
            )
        elif kind == "star":
            _star(d, (x + 11, cy), 8, colour)
        else:
            d.ellipse([x + 5, cy - 6, x + 17, cy + 6], fill=colour, outline=(0, 0, 0))
        d.text((x + 30, y + 1), label, fill=(0, 0, 0))
        y += 24
    d.text((x, y + 8), f"1 cell = {res:.2f} m, 1 m = {SCALE / res:.0f} px", fill=(60, 60, 60))
