"""Sub-instruction constraint tracking (paper §Sub-instruction Constraint Satisfaction, Appendix
constraint_details). The tracker's state is plain JSON kept in the graph state, so it checkpoints.

- Object: detections are confirmed only with temporal support over the last ``K_obj`` semantic
  perception events (a majority of them, at least two), the target position is the median of the
  per-event world estimates, and the relation must hold: approach/stop_at within ``r_obj``; pass =
  came within ``r_obj`` and is moving away again; move_away = distance grew by ``move_away_m`` from
  the start of the sub-instruction; approach_then_move_away = both in order.
- Location: ``unknown/inside/outside`` with ``kappa_in`` / ``kappa_out`` consecutive observations
  for a stable transition; plus visited (ever), and per sub-instruction entered / exited / the
  number of inside observations; traversal = entered, stayed at least ``kappa_in`` observations,
  then exited. Long-term visitation survives a sub-instruction change, the per-step records reset.
- Turn: accumulated signed heading change since the sub-instruction started (+ = left, about +y).
  An explicit turn takes precedence over semantic waypoint selection (paper §Initialization): once
  the constraints written before it are met, the agent turns towards the middle of the turn's
  interval (:func:`pending_turn`), and the turn is marked executed when one more turn would not
  bring it closer, so that later turns of the planner never re-trigger it.
- Motion: displacement over a window of ``tau`` steps, at least ``eps_disp``; angle to the heading
  at the start: < 15 deg forward, >= 120 deg backward, else left/right from the side. An in-place
  rotation never satisfies a motion constraint and sideways travel never satisfies a turn.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

from graph.config import PerceptionConfig
from graph.instructions.schema import (
    LocationConstraint,
    MotionConstraint,
    ObjectConstraint,
    SubInstruction,
    TurnConstraint,
    locates_turn,
)
from graph.scheduling import wrap_angle_rad

RegionState = Literal["unknown", "inside", "outside"]
MotionClass = Literal["forward", "backward", "left", "right", "none"]


@dataclass(frozen=True)
class ObjectSighting:
    """One perception event's best detection of an object phrase: score and world position."""

    score: float
    x: float
    z: float


@dataclass(frozen=True)
class StepEvidence:
    """What one decision step observed. ``perceived`` is False when semantic perception did not run
    this step (then ``objects`` and ``regions`` are empty and object/region evidence is unchanged)."""

    x: float
    z: float
    yaw_rad: float
    perceived: bool
    objects: dict[str, ObjectSighting | None] = field(default_factory=dict)  # phrase -> sighting
    regions: dict[str, float] = field(default_factory=dict)  # region -> P(inside)


def heading_xz(yaw_rad: float) -> tuple[float, float]:
    """Unit heading on the ground plane: yaw 0 looks along -z, positive yaw turns left (CCW from above)."""
    return (-math.sin(yaw_rad), -math.cos(yaw_rad))


def classify_motion(ref_yaw_rad: float, dx: float, dz: float, cfg: PerceptionConfig) -> MotionClass:
    """Eqs. motion_angle_app and motion_side_app, with the 15 / 120 deg boundaries."""
    norm = math.hypot(dx, dz)
    if norm < cfg.eps_disp_m:
        return "none"
    hx, hz = heading_xz(ref_yaw_rad)
    cos_t = max(-1.0, min(1.0, (hx * dx + hz * dz) / norm))
    theta = math.degrees(math.acos(cos_t))
    if theta < cfg.forward_boundary_deg:
        return "forward"
    if theta >= cfg.backward_boundary_deg:
        return "backward"
    # left of the heading is the heading turned +90 deg about +y: (hz... ) -> (-cos, +sin) form
    lx, lz = heading_xz(ref_yaw_rad + math.pi / 2)
    return "left" if lx * dx + lz * dz > 0 else "right"


def new_region_record() -> dict[str, Any]:
    return {"state": "unknown", "pos_run": 0, "neg_run": 0, "visited": False}


def update_region(rec: dict[str, Any], p_inside: float, cfg: PerceptionConfig) -> tuple[str, str]:
    """Debounced region state update; returns ``(before, after)`` stable states."""
    before = str(rec["state"])
    if p_inside > cfg.region_positive_p:
        rec["pos_run"] = int(rec["pos_run"]) + 1
        rec["neg_run"] = 0
    else:
        rec["neg_run"] = int(rec["neg_run"]) + 1
        rec["pos_run"] = 0
    if before != "inside" and rec["pos_run"] >= cfg.kappa_in:
        rec["state"] = "inside"
        rec["visited"] = True
    elif before != "outside" and rec["neg_run"] >= cfg.kappa_out:
        rec["state"] = "outside"
    return before, str(rec["state"])


def start_sub_instruction(
    sub: SubInstruction, ev: StepEvidence, region_states: dict[str, dict[str, Any]]
) -> dict[str, Any]:
    """The per-sub-instruction tracker state when ``sub`` becomes active."""
    objects: dict[str, Any] = {}
    regions: dict[str, Any] = {}
    for c in sub.constraints:
        if isinstance(c, ObjectConstraint):
            objects[c.phrase.text] = {
                "events": [],
                "estimates": [],
                "min_dist": None,
                "start_dist": None,
                "approached": False,
            }
        elif isinstance(c, LocationConstraint):
            rec = region_states.setdefault(c.region, new_region_record())
            regions[c.region] = {
                "entered": False,
                "exited": False,
                "inside_obs": 0,
                "start_state": rec["state"],
            }
    return {
        "ref_yaw_rad": ev.yaw_rad,
        "delta_psi_deg": 0.0,
        "last_yaw_rad": ev.yaw_rad,
        "start_xz": [ev.x, ev.z],
        "travel_m": 0.0,
        "last_xz": [ev.x, ev.z],
        "recent_xz": [[ev.x, ev.z]],
        "objects": objects,
        "regions": regions,
        "satisfied": [False] * len(sub.constraints),
        "turns_done": [False] * len(sub.constraints),
    }


def detector_phrase(c: ObjectConstraint) -> str:
    """The open-vocabulary prompt for a detector: attributes + head, without articles."""
    return " ".join([*c.attributes, c.head]).strip() or c.phrase.text


def _text_start(c: Any) -> int:
    return int(c.trigger.start) if isinstance(c, TurnConstraint | MotionConstraint) else int(c.phrase.start)


def execution_order(sub: SubInstruction) -> list[int]:
    """The constraint indices in the order they are carried out: text order, except that a landmark
    saying where a turn happens ("turn left at the door") comes before its turn, since the agent
    reaches the door and then turns. Whichever parser produced ``sub``."""
    key = {i: float(_text_start(c)) for i, c in enumerate(sub.constraints)}
    for i, c in enumerate(sub.constraints):
        if not isinstance(c, ObjectConstraint | LocationConstraint):
            continue
        for t in sub.constraints:
            if isinstance(t, TurnConstraint) and locates_turn(sub.text, sub.start, t, c):
                key[i] = t.trigger.start - 0.5
                break
    return sorted(key, key=lambda i: key[i])


def _turn_direction(c: TurnConstraint, delta_psi_deg: float, turn_step_deg: float) -> int:
    """+1 (left) or -1 (right) when one more turn brings the heading change closer to the middle
    of the turn's interval, else 0. A turn around goes left unless it has started to the right."""
    mid = 0.5 * (c.min_deg + c.max_deg)
    if c.either_sign and delta_psi_deg < 0.0:
        mid = -mid
    sign = 1 if mid > delta_psi_deg else -1
    closer = abs(delta_psi_deg + sign * turn_step_deg - mid) < abs(delta_psi_deg - mid) - 1e-6
    return sign if closer else 0


def _turn_walk(sub: SubInstruction, tracker: dict[str, Any], turn_step_deg: float) -> tuple[int, int] | None:
    """The first explicit turn not yet executed whose preceding constraints (in text order) are met,
    as ``(constraint index, direction)``; direction 0 = it needs no further turn."""
    done = list(tracker.get("turns_done") or [False] * len(sub.constraints))
    sat = tracker["satisfied"]
    for i in execution_order(sub):
        c = sub.constraints[i]
        if isinstance(c, TurnConstraint):
            if done[i]:
                continue
            return i, _turn_direction(c, float(tracker["delta_psi_deg"]), turn_step_deg)
        if not sat[i]:
            return None
    return None


def pending_turn(sub: SubInstruction, tracker: dict[str, Any], turn_step_deg: float) -> Literal[1, -1] | None:
    """The turn to execute now for an explicit turn constraint: +1 = TURN_LEFT, -1 = TURN_RIGHT."""
    walk = _turn_walk(sub, tracker, turn_step_deg)
    if walk is None or walk[1] == 0:
        return None
    return 1 if walk[1] > 0 else -1


def _mark_turns_done(sub: SubInstruction, tracker: dict[str, Any], turn_step_deg: float) -> None:
    done = list(tracker.get("turns_done") or [False] * len(sub.constraints))
    while True:
        walk = _turn_walk(sub, {**tracker, "turns_done": done}, turn_step_deg)
        if walk is None or walk[1] != 0:
            break
        done[walk[0]] = True
    tracker["turns_done"] = done


def _target(obj: dict[str, Any]) -> tuple[float, float] | None:
    est = obj["estimates"]
    if not est:
        return None
    xs = sorted(e[0] for e in est)
    zs = sorted(e[1] for e in est)
    return xs[len(xs) // 2], zs[len(zs) // 2]


def _confirmed(obj: dict[str, Any], cfg: PerceptionConfig) -> bool:
    events = obj["events"][-cfg.k_obj :]
    hits = sum(1 for e in events if e)
    return hits >= 2 and hits * 2 > len(events)


def _update_object(
    obj: dict[str, Any],
    sighting: ObjectSighting | None,
    perceived: bool,
    ev: StepEvidence,
    cfg: PerceptionConfig,
) -> None:
    if perceived:
        hit = sighting is not None and sighting.score >= cfg.detection_threshold
        obj["events"] = (obj["events"] + [hit])[-cfg.k_obj :]
        if hit and sighting is not None:
            obj["estimates"] = (obj["estimates"] + [[sighting.x, sighting.z]])[-cfg.k_obj :]
    tgt = _target(obj)
    if tgt is None or not _confirmed(obj, cfg):
        return
    d = math.hypot(ev.x - tgt[0], ev.z - tgt[1])
    if obj["start_dist"] is None:
        obj["start_dist"] = d
    obj["min_dist"] = d if obj["min_dist"] is None else min(float(obj["min_dist"]), d)
    obj["dist"] = d
    if d <= cfg.r_obj_m:
        obj["approached"] = True


def _object_satisfied(c: ObjectConstraint, obj: dict[str, Any], cfg: PerceptionConfig) -> bool:
    if not _confirmed(obj, cfg) or "dist" not in obj:
        return False
    d, dmin, d0 = float(obj["dist"]), float(obj["min_dist"]), float(obj["start_dist"])
    if c.relation in ("approach", "stop_at"):
        return d <= cfg.r_obj_m
    if c.relation == "pass":
        return bool(obj["approached"]) and d > dmin + 0.5 * cfg.move_away_m
    if c.relation == "move_away":
        return d >= d0 + cfg.move_away_m
    return bool(obj["approached"]) and d >= dmin + cfg.move_away_m  # approach_then_move_away


def _location_satisfied(
    c: LocationConstraint, sub_rec: dict[str, Any], rec: dict[str, Any], cfg: PerceptionConfig
) -> bool:
    if c.mode == "enter":
        return bool(sub_rec["entered"])
    if c.mode == "exit":
        return bool(sub_rec["exited"])
    if c.mode == "inside":
        return bool(rec["state"] == "inside")
    if c.mode == "visited":
        return bool(rec["visited"])
    return bool(sub_rec["entered"]) and bool(sub_rec["exited"]) and int(sub_rec["inside_obs"]) >= cfg.kappa_in


def update_sub_instruction(
    sub: SubInstruction,
    tracker: dict[str, Any],
    region_states: dict[str, dict[str, Any]],
    ev: StepEvidence,
    cfg: PerceptionConfig,
    turn_step_deg: float = 30.0,
) -> bool:
    """Folds one step of evidence into ``tracker`` and ``region_states`` (in place); returns
    whether every constraint of ``sub`` is now satisfied (eq. subinstruction_done). Satisfaction is
    latched: a constraint once met stays met for this sub-instruction."""
    dyaw = wrap_angle_rad(ev.yaw_rad - float(tracker["last_yaw_rad"]))
    # rounded so that 2 x 30 deg compares equal to a 60 deg boundary
    tracker["delta_psi_deg"] = round(float(tracker["delta_psi_deg"]) + math.degrees(dyaw), 6)
    tracker["last_yaw_rad"] = ev.yaw_rad
    lx, lz = tracker["last_xz"]
    tracker["travel_m"] = float(tracker["travel_m"]) + math.hypot(ev.x - lx, ev.z - lz)
    tracker["last_xz"] = [ev.x, ev.z]
    tracker["recent_xz"] = (tracker["recent_xz"] + [[ev.x, ev.z]])[-(cfg.motion_window_steps + 1) :]
    seen: set[str] = set()
    for c in sub.constraints:
        if not isinstance(c, ObjectConstraint) or c.phrase.text in seen:
            continue
        seen.add(c.phrase.text)
        # perception reports sightings under the detector prompt; a caller may also key them by
        # the constraint's own phrase
        sighting = ev.objects.get(detector_phrase(c), ev.objects.get(c.phrase.text))
        _update_object(tracker["objects"][c.phrase.text], sighting, ev.perceived, ev, cfg)
    if ev.perceived:
        for region, p in ev.regions.items():
            rec = region_states.setdefault(region, new_region_record())
            before, after = update_region(rec, p, cfg)
            sub_rec = tracker["regions"].get(region)
            if sub_rec is None:
                continue
            if after == "inside":
                sub_rec["inside_obs"] = int(sub_rec["inside_obs"]) + 1
                if before != "inside":
                    sub_rec["entered"] = True
            # an exit is a stable transition to outside: from inside, or from the unknown state the
            # episode starts in (the agent may begin inside a region it has not yet confirmed)
            if after == "outside" and before != "outside":
                sub_rec["exited"] = True
    sat: list[bool] = list(tracker["satisfied"])
    for i, c in enumerate(sub.constraints):
        if sat[i]:
            continue
        if isinstance(c, ObjectConstraint):
            sat[i] = _object_satisfied(c, tracker["objects"][c.phrase.text], cfg)
        elif isinstance(c, LocationConstraint):
            # the episode's region record exists once the region was perceived (or the tracker was
            # started against the episode's records); before that it is the unknown state
            rec = region_states.setdefault(c.region, new_region_record())
            sat[i] = _location_satisfied(c, tracker["regions"][c.region], rec, cfg)
        elif isinstance(c, TurnConstraint):
            sat[i] = c.satisfied_by(float(tracker["delta_psi_deg"]))
        elif isinstance(c, MotionConstraint):
            (x0, z0), (x1, z1) = tracker["recent_xz"][0], tracker["recent_xz"][-1]
            sat[i] = classify_motion(float(tracker["ref_yaw_rad"]), x1 - x0, z1 - z0, cfg) == c.direction
    tracker["satisfied"] = sat
    _mark_turns_done(sub, tracker, turn_step_deg)
    if not sub.constraints:
        return float(tracker["travel_m"]) >= cfg.free_travel_m
    turns = [tracker["turns_done"][i] for i, c in enumerate(sub.constraints) if isinstance(c, TurnConstraint)]
    return all(sat) and all(turns)


def ambiguous(
    tracker: dict[str, Any], region_states: dict[str, dict[str, Any]], cfg: PerceptionConfig
) -> bool:
    """An object seen but not yet confirmed, or a region with a partial debounce run: perception
    should refresh sooner (Appendix perception_failure)."""
    if any(any(obj["events"]) and not _confirmed(obj, cfg) for obj in tracker["objects"].values()):
        return True
    runs = [region_states[r] for r in tracker["regions"] if r in region_states]
    return any(0 < int(r["pos_run"]) < cfg.kappa_in or 0 < int(r["neg_run"]) < cfg.kappa_out for r in runs)


def target_position(sub: SubInstruction, tracker: dict[str, Any]) -> tuple[float, float] | None:
    """World (x, z) of the sub-instruction's object target, when one is known."""
    for c in sub.constraints:
        if isinstance(c, ObjectConstraint):
            tgt = _target(tracker["objects"][c.phrase.text])
            if tgt is not None:
                return tgt
    return None


#: which constraint steers the value map, best first: where the agent must end or arrive, then
#: what it must pass on the way, then what it must leave behind (inverted relevance)
_QUERY_PRIORITY: dict[tuple[str, str], int] = {
    ("object", "stop_at"): 0,
    ("object", "approach"): 1,
    ("location", "inside"): 2,
    ("location", "enter"): 2,
    ("object", "approach_then_move_away"): 3,
    ("object", "pass"): 3,
    ("location", "traverse"): 4,
    ("location", "visited"): 4,
    ("location", "exit"): 5,
    ("object", "move_away"): 6,
}
_INVERTED = {("location", "exit"), ("object", "move_away")}


def relevance_query(sub: SubInstruction, detector_phrase: dict[int, str]) -> tuple[str, bool]:
    """The text of the active value query and whether its relevance is inverted.

    An exit ("walk out of the living room") or move-away constraint names the place to leave: its
    image-text relevance is turned around (1 - B over valid pixels) so the value map draws the agent
    away from it instead of into it. ``detector_phrase`` gives the detector prompt of object
    constraints by index."""
    ranked: list[tuple[int, int, str, bool]] = []
    for i, c in enumerate(sub.constraints):
        key: tuple[str, str]
        if isinstance(c, ObjectConstraint):
            key = ("object", c.relation)
            text = detector_phrase.get(i, c.phrase.text)
        elif isinstance(c, LocationConstraint):
            key = ("location", c.mode)
            text = c.region
        else:
            continue
        ranked.append((_QUERY_PRIORITY.get(key, 4), i, text, key in _INVERTED))
    if ranked:
        _, _, text, inverted = min(ranked)
        return text, inverted
    return (sub.landmarks[0].text if sub.landmarks else sub.text), False
