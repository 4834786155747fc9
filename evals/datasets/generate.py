"""R2R-CE-style episodes in generated houses: splits by house seed, goals at objects, ground truth.

A split draws its houses from a seed range of its own (``train`` and ``val_seen`` share theirs: the
val_seen houses are the first train houses, with episodes drawn from another random stream, as
R2R's val_seen reuses training scans). For each house and episode:

1. a goal object is chosen (its colour and category unique in its room, so the instruction names it
   unambiguously) and the goal is a reachable floor cell 0.2-1.0 m from the object's footprint;
2. the start is a reachable cell in another room whose geodesic distance to the goal is near a
   length drawn around R2R's mean (9.9 m) and inside 5-20 m, preferring starts from which walls hide
   the goal object;
3. the reference path is the taut shortest path resampled R2R-style: a waypoint every ~2 m and at
   every room change, start first, goal last;
4. the ground truth is a greedy geodesic follower's run with FORWARD 0.25 m / TURN 30 deg from a
   random start yaw: ``locations`` (start, then the position after every action before STOP) and
   ``actions`` (STOP last);
5. the instruction is generated from the route (:mod:`evals.datasets.instructions`), with its
   ground-truth segmentation into sub-instructions and its landmark phrases.

Houses come from :func:`evals.world.house.generate_house`; the layout family of a seed is
stratified (:func:`evals.world.layouts.family_for_seed`), so the first N houses of a split cover the
families evenly. Episode files are written with their house specs (``houses/``), which are the
scenes from then on.

Everything is seeded: the same (split, houses, per_house, seed) gives identical files.
Frames: Habitat world, y up, floor at y = 0; the agent looks along -z at yaw 0 and TURN_LEFT adds
+30 deg of yaw about +y, so its forward vector is ``(-sin yaw, 0, -cos yaw)``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from evals.datasets.instructions import RouteFacts, WrittenInstruction, describe_route, world_vocab
from evals.datasets.r2r_ce import (
    GOAL_RADIUS_M,
    Episode,
    GroundTruth,
    InstructionVocab,
)
from evals.world import navigation as nav
from evals.world.agent import forward_vector, heading_yaw, slide_move
from evals.world.house import generate_house
from evals.world.paths import densify
from evals.world.spec import FurnitureObject, HouseSpec
from graph.angles import wrap_angle_rad
from graph.config import AgentConfig
from graph.env import FORWARD, STOP, TURN_LEFT, TURN_RIGHT

Split = Literal["train", "val_seen", "val_unseen", "test"]
SPLITS: tuple[Split, ...] = ("train", "val_seen", "val_unseen", "test")
#: first house seed of each split's range; ranges are HOUSES_PER_SPLIT long and disjoint, except
#: that val_seen reuses the first train houses (different episodes, as R2R's val_seen)
SPLIT_FIRST_SEED: dict[Split, int] = {"train": 0, "val_seen": 0, "val_unseen": 100_000, "test": 200_000}
HOUSES_PER_SPLIT = 100_000
#: stream id of each split's episode random generator (val_seen differs from train)
_SPLIT_STREAM: dict[Split, int] = {"train": 11, "val_seen": 12, "val_unseen": 13, "test": 14}

# Episode-shape parameters (not in the paper; R2R-CE statistics)
MIN_GEODESIC_M = 5.0
MAX_GEODESIC_M = 20.0
#: R2R's mean path length; the target length of an episode is drawn around it
MEAN_GEODESIC_M = 9.9
#: the drawn target length's mean (R2R's, rounded; a few houses cap long paths)
TARGET_MEAN_GEODESIC_M = 10.0
STD_GEODESIC_M = 3.0
REFERENCE_SPACING_M = 2.0
#: goal cells lie this far from the goal object's footprint
GOAL_OFFSET_RANGE_M = (0.2, 1.0)
#: the follower plans on a grid for an agent this much wider, so its 30-degree headings never clip
#: a corner of the true (0.1 m) grid
FOLLOWER_MARGIN_M = 0.05
#: the follower stops when the goal is closer than this (one FORWARD step)
FOLLOWER_STOP_M = 0.25
#: the follower aims at the path point this far ahead of its projection on the path
FOLLOWER_LOOKAHEAD_M = 1.5
#: extra heading error before the follower turns back against its previous turn
FOLLOWER_HYSTERESIS_DEG = 10.0
#: a small object on a larger one (a lamp on a desk) is no goal
_GOAL_MIN_HEIGHT_M = 0.3


class EpisodeGenerationError(RuntimeError):
    """No valid episode could be drawn (a house too small, or too many rejections)."""


def house_seeds(split: Split, houses: int, first: int = 0) -> list[int]:
    """Seeds of the ``houses`` houses of ``split`` starting at index ``first`` of its range."""
    if split not in SPLIT_FIRST_SEED:
        raise ValueError(f"unknown split {split!r}: choose one of {', '.join(SPLITS)}")
    if houses < 0 or first < 0 or first + houses > HOUSES_PER_SPLIT:
        raise ValueError(f"houses {first}..{first + houses} are outside the split's {HOUSES_PER_SPLIT} seeds")
    base = SPLIT_FIRST_SEED[split]
    return list(range(base + first, base + first + houses))


def yaw_to_quat_xyzw(yaw_rad: float) -> tuple[float, float, float, float]:
    """Rotation by ``yaw_rad`` about world +y as ``[x, y, z, w]``."""
    return (0.0, math.sin(yaw_rad / 2.0), 0.0, math.cos(yaw_rad / 2.0))


def quat_xyzw_to_yaw(q: Sequence[float]) -> float:
    """Yaw about +y of a rotation ``[x, y, z, w]`` (the heading part of any rotation)."""
    x, y, z, w = (float(c) for c in q)
    # forward -z rotated by q, projected on the floor
    fx = -2.0 * (x * z + w * y)
    fz = -(1.0 - 2.0 * (x * x + y * y))
    return math.atan2(-fx, -fz)


# ---- visibility ----------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class SightMask:
    """Cells of full-height wall at eye height; a straight line of sight crosses none of them."""

    grid: nav.NavigableGrid
    blocked: NDArray[np.bool_]

    def visible(self, a_xz: tuple[float, float], b_xz: tuple[float, float]) -> bool:
        dist = math.hypot(b_xz[0] - a_xz[0], b_xz[1] - a_xz[1])
        n = max(1, math.ceil(dist / (self.grid.resolution_m * 0.5)))
        t = np.linspace(0.0, 1.0, n + 1)
        cols = np.floor((a_xz[0] + t * (b_xz[0] - a_xz[0]) - self.grid.origin_xz[0]) / self.grid.resolution_m)
        rows = np.floor((a_xz[1] + t * (b_xz[1] - a_xz[1]) - self.grid.origin_xz[1]) / self.grid.resolution_m)
        r = np.clip(rows.astype(np.int64), 0, self.blocked.shape[0] - 1)
        c = np.clip(cols.astype(np.int64), 0, self.blocked.shape[1] - 1)
        return not bool(self.blocked[r, c].any())


def sight_mask(house: HouseSpec, grid: nav.NavigableGrid, eye_height_m: float) -> SightMask:
    blocked = np.zeros(grid.shape, dtype=bool)
    res, (ox, oz) = grid.resolution_m, grid.origin_xz
    for wall in house.walls:
        if wall.min[1] <= eye_height_m <= wall.max[1]:
            c0, c1 = math.floor((wall.min[0] - ox) / res), math.ceil((wall.max[0] - ox) / res)
            r0, r1 = math.floor((wall.min[2] - oz) / res), math.ceil((wall.max[2] - oz) / res)
            blocked[max(r0, 0) : max(r1, 0), max(c0, 0) : max(c1, 0)] = True
    return SightMask(grid, blocked)


# ---- goal and start sampling ---------------------------------------------------------------


def _footprint_distance(grid: nav.NavigableGrid, obj: FurnitureObject) -> NDArray[np.float64]:
    """Distance in metres from every cell centre to the object's footprint rectangle."""
    x0, z0, x1, z1 = obj.footprint()
    rows, cols = grid.shape
    xs = grid.origin_xz[0] + (np.arange(cols) + 0.5) * grid.resolution_m
    zs = grid.origin_xz[1] + (np.arange(rows) + 0.5) * grid.resolution_m
    dx = np.maximum(np.maximum(x0 - xs, xs - x1), 0.0)
    dz = np.maximum(np.maximum(z0 - zs, zs - z1), 0.0)
    out: NDArray[np.float64] = np.hypot(dz[:, None], dx[None, :])
    return out


def goal_candidates(house: HouseSpec) -> list[FurnitureObject]:
    """Objects an instruction can name unambiguously: colour + category unique in their room."""
    out = []
    for obj in house.objects:
        if obj.position[1] - obj.size[1] / 2.0 > 0.05 and obj.size[1] < _GOAL_MIN_HEIGHT_M:
            continue  # small things standing on other furniture
        same = [
            o for o in house.objects_in(obj.room) if o.category == obj.category and o.colour == obj.colour
        ]
        if len(same) == 1:
            out.append(obj)
    return out


def _pick_cell(
    grid: nav.NavigableGrid, mask: NDArray[np.bool_], rng: np.random.Generator
) -> tuple[float, float]:
    cells = np.flatnonzero(mask)
    row, col = np.unravel_index(int(cells[int(rng.integers(0, cells.size))]), grid.shape)
    x, z = grid.cell_to_world(int(row), int(col))
    return (round(x, 4), round(z, 4))


@dataclass(frozen=True)
class EpisodeDraft:
    """Everything drawn for one episode before its instruction is written."""

    house: HouseSpec
    goal_object: FurnitureObject
    start_xyz: tuple[float, float, float]
    goal_xyz: tuple[float, float, float]
    start_rotation: tuple[float, float, float, float]
    #: the yaw of ``start_rotation``
    start_yaw_rad: float
    geodesic_m: float
    #: taut shortest path (N, 3) on the true grid, start to goal
    path_xyz: NDArray[np.float64]
    reference_path: tuple[tuple[float, float, float], ...]
    ground_truth: GroundTruth


class HouseEpisodeSampler:
    """Draws episodes in one house (grids, sight mask and fields are computed once here)."""

    def __init__(self, house: HouseSpec, config: AgentConfig | None = None) -> None:
        self.config = config or AgentConfig()
        self.house = house
        radius = self.config.actions.agent_radius_m
        self.grid = nav.navigable_grid(house, agent_radius_m=radius)
        self.plan_grid = nav.navigable_grid(house, agent_radius_m=radius + FOLLOWER_MARGIN_M)
        self.sight = sight_mask(house, self.grid, self.config.camera.height_m)
        self.goals = goal_candidates(house)

    def _goal_xyz(self, obj: FurnitureObject, rng: np.random.Generator) -> tuple[float, float, float] | None:
        dist = _footprint_distance(self.grid, obj)
        lo, hi = GOAL_OFFSET_RANGE_M
        mask = self.plan_grid.reachable & (self.grid.room_index == obj.room) & (dist >= lo) & (dist <= hi)
        if not mask.any():
            return None
        nearest = float(dist[mask].min())
        x, z = _pick_cell(self.grid, mask & (dist <= nearest + 0.3), rng)
        return (x, 0.0, z)

    def _start_xyz(
        self,
        obj: FurnitureObject,
        field: NDArray[np.float32],
        rng: np.random.Generator,
    ) -> tuple[float, float, float] | None:
        ok = (
            self.plan_grid.reachable
            & np.isfinite(field)
            & (field >= MIN_GEODESIC_M)
            & (field <= MAX_GEODESIC_M)
        )
        ok &= (self.grid.room_index >= 0) & (self.grid.room_index != obj.room)
        if not ok.any():
            return None
        target = float(
            np.clip(rng.normal(TARGET_MEAN_GEODESIC_M, STD_GEODESIC_M), MIN_GEODESIC_M + 0.5, MAX_GEODESIC_M)
        )
        values = np.where(ok, field, np.inf)
        gap = np.abs(values - target)
        near = ok & (gap <= max(0.5, float(gap.min()) + 0.25))
        # prefer starts from which walls hide the goal object
        cells = np.flatnonzero(near)
        order = rng.permutation(cells.size)[:40]
        obj_xz = (obj.position[0], obj.position[2])
        starts = []
        for i in order:
            row, col = np.unravel_index(int(cells[int(i)]), self.grid.shape)
            starts.append(self.grid.cell_to_world(int(row), int(col)))
        x, z = next((xz for xz in starts if not self.sight.visible(xz, obj_xz)), starts[0])
        return (round(x, 4), 0.0, round(z, 4))

    def draw(self, rng: np.random.Generator, max_tries: int = 40) -> EpisodeDraft:
        """One episode; ``EpisodeGenerationError`` when ``max_tries`` draws all fail."""
        if not self.goals:
            raise EpisodeGenerationError(f"{self.house.scene_id}: no object can serve as a goal")
        for _ in range(max_tries):
            obj = self.goals[int(rng.integers(0, len(self.goals)))]
            goal = self._goal_xyz(obj, rng)
            if goal is None:
                continue
            field = nav.distance_field(self.grid, goal)
            start = self._start_xyz(obj, field, rng)
            if start is None:
                continue
            # the follower starts from the yaw the world env reads back from the stored quaternion
            rotation = yaw_to_quat_xyzw(float(rng.uniform(-math.pi, math.pi)))
            draft = self._complete(obj, start, goal, rotation, field)
            if draft is not None:
                return draft
        raise EpisodeGenerationError(f"{self.house.scene_id}: no valid episode in {max_tries} draws")

    def _complete(
        self,
        obj: FurnitureObject,
        start: tuple[float, float, float],
        goal: tuple[float, float, float],
        rotation: tuple[float, float, float, float],
        field: NDArray[np.float32],
    ) -> EpisodeDraft | None:
        yaw = quat_xyzw_to_yaw(rotation)
        row, col = self.grid.world_to_cell(start[0], start[2])
        geodesic = float(field[row, col])
        path = nav.path_from_field(self.grid, field, start, goal)
        plan_field = nav.distance_field(self.plan_grid, goal)
        if not np.isfinite(plan_field[self.plan_grid.world_to_cell(start[0], start[2])]):
            return None
        plan_path = nav.path_from_field(self.plan_grid, plan_field, start, goal)
        try:
            gt = follow_path(self.grid, self.plan_grid, plan_path, start, yaw, self.config)
        except EpisodeGenerationError:
            return None
        reference = resample_reference(path, self.grid.room_at, REFERENCE_SPACING_M)
        return EpisodeDraft(self.house, obj, start, goal, rotation, yaw, geodesic, path, reference, gt)


# ---- reference path ------------------------------------------------------------------------


def resample_reference(
    path_xyz: NDArray[np.float64], room_at: Callable[[float, float], int], spacing_m: float
) -> tuple[tuple[float, float, float], ...]:
    """R2R-style waypoints: the start, one every ``spacing_m`` of arc and one at each room change
    (the first point inside the new room), then the goal; none closer than a third of the spacing."""
    dense, arcs = densify(path_xyz, 0.05)
    rooms = [room_at(float(p[0]), float(p[2])) for p in dense]
    keep = [0]
    for i in range(1, len(dense) - 1):
        since = arcs[i] - arcs[keep[-1]]
        room_change = rooms[i] != rooms[i - 1] and rooms[i] >= 0
        if since >= spacing_m - 1e-6 or (room_change and since >= spacing_m / 3.0):
            keep.append(i)
    if arcs[-1] - arcs[keep[-1]] < spacing_m / 3.0 and len(keep) > 1:
        keep.pop()
    keep.append(len(dense) - 1)
    return tuple((round(float(p[0]), 4), 0.0, round(float(p[2]), 4)) for p in dense[keep])


# ---- ground truth follower -----------------------------------------------------------------


def follow_path(
    grid: nav.NavigableGrid,
    plan_grid: nav.NavigableGrid,
    plan_path: NDArray[np.float64],
    start_xyz: Sequence[float],
    start_yaw_rad: float,
    config: AgentConfig,
    lookahead_m: float = FOLLOWER_LOOKAHEAD_M,
    hysteresis_deg: float = FOLLOWER_HYSTERESIS_DEG,
) -> GroundTruth:
    """Greedy pure-pursuit follower of a taut path with the discrete actions.

    Each step it aims at the path point ``lookahead_m`` beyond its own projection on the path (or
    the farthest earlier one in straight sight on ``plan_grid``). It turns while the heading error
    exceeds half the turn angle; turning back against its previous turn needs ``hysteresis_deg``
    more, which stops the left-right zig-zag a straight line between two heading bins would
    cause. Otherwise it moves forward, and it calls STOP once the goal is closer than one FORWARD
    step. Forward moves go through the world's own kinematics (:func:`evals.world.agent.slide_move`),
    so the locations are what the environment reproduces; a move that would collide turns the agent
    towards its target instead, and one straight at the target raises ``EpisodeGenerationError``.
    """
    step_m = config.actions.forward_m
    turn_rad = math.radians(config.actions.turn_deg)
    hysteresis = math.radians(hysteresis_deg)
    dense, arcs = densify(plan_path, 0.05)
    goal = np.asarray(plan_path[-1], dtype=np.float64)
    pos = np.asarray(start_xyz, dtype=np.float64)
    heading_steps = 0  # yaw = start + steps * turn, as the world env keeps it (exact)
    yaw = start_yaw_rad
    locations = [tuple(float(c) for c in pos)]
    actions: list[int] = []
    last_turn = 0
    proj = 0
    max_steps = int(4 * float(arcs[-1]) / step_m + 4 * math.pi / turn_rad + 20)
    for _ in range(max_steps):
        if float(np.linalg.norm(goal - pos)) < FOLLOWER_STOP_M:
            actions.append(STOP)
            return GroundTruth.from_actions(locations, actions)
        window = dense[proj : proj + 200]
        proj += int(np.argmin(np.linalg.norm(window - pos, axis=1)))
        xz = (float(pos[0]), float(pos[2]))
        j = int(np.searchsorted(arcs, arcs[proj] + lookahead_m).clip(0, len(dense) - 1))
        while j > proj + 1 and not nav.line_of_sight(plan_grid, xz, (float(dense[j][0]), float(dense[j][2]))):
            j -= 1
        target = dense[j]
        err = wrap_angle_rad(heading_yaw(float(target[0] - pos[0]), float(target[2] - pos[2])) - yaw)
        left_needed = turn_rad / 2.0 + (hysteresis if last_turn < 0 else 0.0) + 1e-9
        right_needed = turn_rad / 2.0 + (hysteresis if last_turn > 0 else 0.0) + 1e-9
        fx, fz = forward_vector(yaw)
        move = slide_move(grid, xz[0], xz[1], step_m * fx, step_m * fz)
        blocked = move.collided
        if err > left_needed or (blocked and err > 0.0):
            heading_steps += 1
            yaw = start_yaw_rad + heading_steps * turn_rad
            actions.append(TURN_LEFT)
            last_turn = 1
        elif err < -right_needed or (blocked and err < 0.0):
            heading_steps -= 1
            yaw = start_yaw_rad + heading_steps * turn_rad
            actions.append(TURN_RIGHT)
            last_turn = -1
        elif blocked:
            raise EpisodeGenerationError(f"the follower would collide at ({xz[0]:.3f}, {xz[1]:.3f})")
        else:
            pos = np.array([move.x, float(pos[1]), move.z])
            actions.append(FORWARD)
        locations.append(tuple(float(c) for c in pos))
    raise EpisodeGenerationError(f"the follower did not reach the goal in {max_steps} steps")


# ---- whole splits --------------------------------------------------------------------------


@dataclass(frozen=True)
class GeneratedSplit:
    split: Split
    houses: tuple[HouseSpec, ...]
    episodes: tuple[Episode, ...]
    ground_truth: dict[int, GroundTruth]
    vocab: InstructionVocab
    #: house seeds passed over, with the reason (generation failed, or no valid episode)
    skipped: dict[int, str]
    #: each episode's instruction with its sub-instruction and landmark spans, by episode id
    written: dict[int, WrittenInstruction] = field(default_factory=dict)
    #: the taut shortest path (N, 3) of each episode, by episode id
    paths: dict[int, NDArray[np.float64]] = field(default_factory=dict)


def _episode(draft: EpisodeDraft, episode_id: int, text: str, vocab: InstructionVocab) -> Episode:
    return Episode.model_validate(
        {
            "episode_id": episode_id,
            "trajectory_id": episode_id,
            "scene_id": draft.house.scene_id,
            "start_position": draft.start_xyz,
            "start_rotation": draft.start_rotation,
            "info": {"geodesic_distance": draft.geodesic_m},
            "goals": [{"position": draft.goal_xyz, "radius": GOAL_RADIUS_M}],
            "instruction": {"instruction_text": text, "instruction_tokens": vocab.encode(text)},
            "reference_path": draft.reference_path,
        },
        strict=False,
    )


def sample_reference_path(house: HouseSpec, seed: int) -> NDArray[np.float64] | None:
    """The reference path of one episode drawn in ``house`` with ``seed`` (``lgvln world render``
    draws it on the map), or None when no episode can be drawn there."""
    try:
        draft = HouseEpisodeSampler(house).draw(np.random.default_rng(seed))
    except EpisodeGenerationError:
        return None
    return np.array(draft.reference_path)


def route_facts(sampler: HouseEpisodeSampler, draft: EpisodeDraft) -> RouteFacts:
    start_xz = (draft.start_xyz[0], draft.start_xyz[2])
    return RouteFacts(
        house=sampler.house,
        grid=sampler.grid,
        path_xyz=draft.path_xyz,
        start_yaw_rad=draft.start_yaw_rad,
        goal_object=draft.goal_object,
        visible_from_start=lambda xz: sampler.sight.visible(start_xz, xz),
    )


def house_episodes(
    house: HouseSpec, per_house: int, rng: np.random.Generator, config: AgentConfig | None = None
) -> list[tuple[EpisodeDraft, WrittenInstruction]]:
    """``per_house`` drafts in one house with their instructions (text and segmentation)."""
    sampler = HouseEpisodeSampler(house, config)
    out = []
    for _ in range(per_house):
        draft = sampler.draw(rng)
        out.append((draft, describe_route(route_facts(sampler, draft), rng)))
    return out


def generate_split(
    split: Split,
    houses: int,
    per_house: int,
    *,
    first_house: int = 0,
    seed: int = 0,
    config: AgentConfig | None = None,
    progress: Callable[[int], object] | None = None,
) -> GeneratedSplit:
    """``per_house`` episodes in each of ``houses`` houses of ``split``; episode ids count from 1.

    Houses are taken in seed order from index ``first_house`` of the split's range; a house whose
    generation fails or that yields no valid episode is passed over (listed in ``skipped``) and the
    next seed is used, at most ``2 * houses + 10`` seeds in all.
    """
    if per_house <= 0 or houses <= 0:
        raise ValueError(f"houses and per_house must be positive, got {houses} and {per_house}")
    vocab = world_vocab()
    specs: list[HouseSpec] = []
    episodes: list[Episode] = []
    gt: dict[int, GroundTruth] = {}
    skipped: dict[int, str] = {}
    written: dict[int, WrittenInstruction] = {}
    paths: dict[int, NDArray[np.float64]] = {}
    budget = min(2 * houses + 10, HOUSES_PER_SPLIT - first_house)
    for house_seed in house_seeds(split, budget, first_house):
        if len(specs) == houses:
            break
        try:
            house = generate_house(house_seed)
            rng = np.random.default_rng([seed, _SPLIT_STREAM[split], house_seed])
            drafts = house_episodes(house, per_house, rng, config)
        except (ValueError, EpisodeGenerationError) as exc:
            skipped[house_seed] = f"{type(exc).__name__}: {exc}"
            continue
        specs.append(house)
        for draft, instruction in drafts:
            ep = _episode(draft, len(episodes) + 1, instruction.text, vocab)
            episodes.append(ep)
            gt[ep.episode_id] = draft.ground_truth
            written[ep.episode_id] = instruction
            paths[ep.episode_id] = draft.path_xyz
        if progress is not None:
            progress(1)
    if len(specs) < houses:
        raise EpisodeGenerationError(
            f"only {len(specs)} of {houses} houses gave episodes; passed over: {skipped}"
        )
    return GeneratedSplit(split, tuple(specs), tuple(episodes), gt, vocab, skipped, written, paths)
