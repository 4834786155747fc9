"""Sub-instruction constraint tracking (paper §Sub-instruction Constraint Satisfaction, Appendix
constraint_details). The tracker's state is plain JSON kept in the graph state, so it checkpoints.

- Object: detections are confirmed only with temporal support over the last ``K_obj`` semantic
  perception events (a majority of them, at least two), the target position is the median of the
  per-event world estimates, and the relation must hold: approach/stop_at within ``r_obj``; pass =
  came within ``r_obj`` and is moving away again (or walked ``move_away_m`` on from the closest
  approach); move_away = distance grew by ``move_away_m`` from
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
  rotation never satisfies a motion constraint and sideways travel never satisfies a turn. The
  displacement since the start of the sub-instruction counts too (a walk that weaves between
  waypoints is still "forward" overall).

How a careful follower reads them (ours, not in the paper):

- Which instance: an object constraint's qualifiers ("by the window", "in the kitchen", "with the
  purple bed") score every sighting of its phrase (:func:`qualifier_agreement`); the best-agreeing
  one is the constraint's sighting, and one that contradicts a qualifier is no sighting at all.
  The room the route leaves the agent in ("go left into the kitchen, then stop next to the black
  chair") counts as such a qualifier of the destination object (:func:`route_fit`).
- Absence only counts where the target could be seen: a perception event without a detection is
  a miss for a localised target only when the target lies in the camera's view cone and range.
- A manner is not a goal: once every landmark (object / location) constraint of a sub-instruction
  is met, its relative-motion constraints ("walk straight through the hallway", "go left into the
  kitchen") are waived and recorded in ``tracker["waived"]``.
- A look-around (``StepEvidence.scanning``) is no turn of the instruction: its heading changes do
  not count towards turn constraints.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

from graph.angles import wrap_angle_rad
from graph.config import PerceptionConfig
from graph.instructions.schema import (
    LocationConstraint,
    MotionConstraint,
    ObjectConstraint,
    Qualifier,
    SubInstruction,
    TurnConstraint,
    locates_turn,
    turn_leads_into,
)

RegionState = Literal["unknown", "inside", "outside"]
MotionClass = Literal["forward", "backward", "left", "right", "none"]


@dataclass(frozen=True)
class ObjectSighting:
    """One detected instance of an object phrase in one perception event: score, world position and,
    per region name asked about, how strongly the instance lies in that region (``in_region``, in
    [0, 1]; a name missing is unknown)."""

    score: float
    x: float
    z: float
    in_region: dict[str, float] = field(default_factory=dict)
    #: how well it fits the constraint's qualifiers (qualifier_agreement; 1 = every one checked)
    agreement: float = 1.0


#: what perception reports for a phrase: its best sighting, every sighting (best first), or none
Sightings = ObjectSighting | list[ObjectSighting] | None


@dataclass(frozen=True)
class StepEvidence:
    """What one decision step observed. ``perceived`` is False when semantic perception did not run
    this step (then ``objects`` and ``regions`` are empty and object/region evidence is unchanged).

    ``known``: world (x, z) of objects localised before (phrase -> position; the qualifier "near the
    window" is checked against them as well as against this event's sightings). ``view_half_angle_rad``
    and ``view_range_m``: the camera's view cone, within which a missing detection is a miss (None:
    every perception event without a detection is one). ``scanning``: the step is part of a
    look-around, whose heading changes are not the instruction's turns."""

    x: float
    z: float
    yaw_rad: float
    perceived: bool
    objects: dict[str, Sightings] = field(default_factory=dict)  # phrase -> sighting(s)
    regions: dict[str, float] = field(default_factory=dict)  # region -> P(inside)
    known: dict[str, tuple[float, float]] = field(default_factory=dict)
    view_half_angle_rad: float | None = None
    view_range_m: float | None = None
    scanning: bool = False
    #: raw range of the value query's relevance this event (0 when perception did not run)
    query_evidence: float = 0.0
    #: where regions were seen this event (region -> world (x, z) of its visible floor)
    region_seen: dict[str, tuple[float, float]] = field(default_factory=dict)


def sightings_of(value: Sightings) -> list[ObjectSighting]:
    """Every sighting of a phrase, best first."""
    if value is None:
        return []
    return [value] if isinstance(value, ObjectSighting) else list(value)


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
        if isinstance(c, ObjectConstraint | LocationConstraint):
            # the objects qualifiers name are tracked too: where "the window" of "the lamp by the
            # window" is tells which lamp, and where to look for it
            for q in c.qualifiers:
                if not q.region:
                    objects.setdefault(QUALIFIER_KEY + qualifier_phrase(q), new_object_record())
        if isinstance(c, ObjectConstraint):
            objects[c.phrase.text] = new_object_record()
        elif isinstance(c, LocationConstraint):
            rec = region_states.setdefault(c.region, new_region_record())
            # "enter the kitchen" said while already in it (the step before walked in) is met
            inside = rec["state"] == "inside"
            regions[c.region] = {
                "entered": inside,
                "exited": False,
                "inside_obs": 1 if inside else 0,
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


#: tracker key prefix of a qualifier object's record ("q:window")
QUALIFIER_KEY = "q:"


def new_object_record() -> dict[str, Any]:
    return {"events": [], "estimates": [], "min_dist": None, "start_dist": None, "approached": False}


def detector_phrase(c: ObjectConstraint) -> str:
    """The open-vocabulary prompt for a detector: attributes + head, without articles."""
    return " ".join([*c.attributes, c.head]).strip() or c.phrase.text


def qualifier_phrase(q: Qualifier) -> str:
    """What perception is asked about for a qualifier: a region's name, or an object's prompt."""
    return q.head if q.region else " ".join([*q.attributes, q.head]).strip()


def _positions(phrase: str, ev: StepEvidence) -> list[tuple[float, float]]:
    out = [(s.x, s.z) for s in sightings_of(ev.objects.get(phrase))]
    if phrase in ev.known:
        out.append(ev.known[phrase])
    return out


def qualifier_agreement(
    qualifiers: tuple[Qualifier, ...], s: ObjectSighting, ev: StepEvidence, cfg: PerceptionConfig
) -> float:
    """How well one sighting fits the constraint's qualifiers, in [QUALIFIER_MISMATCH, 1]: the
    product over qualifiers of 1 (agrees), QUALIFIER_UNKNOWN (nothing tells yet) or
    QUALIFIER_MISMATCH (contradicted: the sighting is then below any detection threshold).

    near Q: an instance of Q (seen now or localised before) within ``near_m`` agrees, instances in
    view but none that close contradict, one remembered elsewhere does not (there may be others);
    in R: the sighting's ``in_region[R]``; with Y (the room of the target holds a Y): the same with
    ``room_m``."""
    out = 1.0
    for q in qualifiers:
        phrase = qualifier_phrase(q)
        if q.relation == "in" and q.region:
            v = s.in_region.get(phrase)
            f = QUALIFIER_UNKNOWN if v is None else QUALIFIER_MISMATCH + (1.0 - QUALIFIER_MISMATCH) * v
        else:
            if q.region:
                continue  # "with the hallway": no instance to look for
            reach = cfg.room_m if q.relation == "with" else cfg.near_m
            here = [(o.x, o.z) for o in sightings_of(ev.objects.get(phrase))]
            pos = here + ([ev.known[phrase]] if phrase in ev.known else [])
            if any(math.hypot(s.x - px, s.z - pz) <= reach for px, pz in pos):
                f = 1.0
            elif here:
                f = QUALIFIER_MISMATCH  # instances of it in view, none by this one
            else:
                f = QUALIFIER_UNKNOWN  # one remembered far away: there may be others
        out *= f
    return out


#: qualifier factor of a sighting nothing can check yet, and of one a qualifier contradicts
QUALIFIER_UNKNOWN = 0.6
QUALIFIER_MISMATCH = 0.2


def route_fit(s: ObjectSighting, room: str | None) -> float:
    """How well a sighting fits the room the route leaves the agent in (graph.following.route_room):
    like an "in R" qualifier, QUALIFIER_MISMATCH + (1 - QUALIFIER_MISMATCH) x its share of R; 1
    without such a room, or when its share was not measured."""
    v = None if room is None else s.in_region.get(room)
    return 1.0 if v is None else QUALIFIER_MISMATCH + (1.0 - QUALIFIER_MISMATCH) * v


def choose_sighting(
    c: ObjectConstraint, ev: StepEvidence, cfg: PerceptionConfig, room: str | None = None
) -> ObjectSighting | None:
    """The sighting of ``c`` this event: the instance of its phrase whose score times qualifier
    agreement (times :func:`route_fit` to ``room``) is highest, with that product as its score
    (None when nothing was seen)."""
    cands = sightings_of(ev.objects.get(detector_phrase(c), ev.objects.get(c.phrase.text)))
    best: ObjectSighting | None = None
    for s in cands:
        agree = qualifier_agreement(c.qualifiers, s, ev, cfg)
        score = s.score * agree * route_fit(s, room)
        if best is None or score > best.score:
            best = ObjectSighting(score, s.x, s.z, s.in_region, agree)
    return best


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


def hint_turns(sub: SubInstruction) -> dict[int, int]:
    """The turns that lead into a landmark ("turn left into the bedroom"), as turn index -> index
    of that landmark. They are no turn on the spot: the landmark is reached on that side, and the
    turn is met when the landmark is (graph.following, :func:`sub_complete`)."""
    out: dict[int, int] = {}
    for i, t in enumerate(sub.constraints):
        if not isinstance(t, TurnConstraint) or t.direction == "around":
            continue
        for k, c in enumerate(sub.constraints):
            if isinstance(c, ObjectConstraint | LocationConstraint) and turn_leads_into(
                sub.text, sub.start, t, c
            ):
                out[i] = k
                break
    return out


def _turn_walk(sub: SubInstruction, tracker: dict[str, Any], turn_step_deg: float) -> tuple[int, int] | None:
    """The first explicit turn not yet executed whose preceding constraints (in text order) are met,
    as ``(constraint index, direction)``; direction 0 = it needs no further turn. Turns that lead
    into a landmark (:func:`hint_turns`) are not turns on the spot."""
    done = list(tracker.get("turns_done") or [False] * len(sub.constraints))
    sat = tracker["satisfied"]
    hints = hint_turns(sub)
    for i in execution_order(sub):
        c = sub.constraints[i]
        if isinstance(c, TurnConstraint):
            if done[i] or i in hints:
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


def _in_view(tgt: tuple[float, float] | None, ev: StepEvidence) -> bool:
    """Whether a missing detection of a target at ``tgt`` is a miss: the target is unknown, or
    lies in the view cone and range of this event (the evidence says so when it knows the camera)."""
    if tgt is None or ev.view_half_angle_rad is None:
        return True
    dx, dz = tgt[0] - ev.x, tgt[1] - ev.z
    d = math.hypot(dx, dz)
    if ev.view_range_m is not None and d > ev.view_range_m:
        return False
    if d < 1e-6:
        return True
    hx, hz = heading_xz(ev.yaw_rad)
    return (hx * dx + hz * dz) / d >= math.cos(ev.view_half_angle_rad)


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
    travel_m: float = 0.0,
) -> None:
    if perceived:
        hit = sighting is not None and sighting.score >= cfg.detection_threshold
        if hit or _in_view(_target(obj), ev):
            obj["events"] = (obj["events"] + [hit])[-cfg.k_obj :]
        if hit and sighting is not None:
            obj["estimates"] = (obj["estimates"] + [[sighting.x, sighting.z]])[-cfg.k_obj :]
            if sighting.agreement >= 1.0:
                obj["verified"] = True  # seen once with every qualifier checked and agreeing
    tgt = _target(obj)
    if tgt is None or not _confirmed(obj, cfg):
        return
    d = math.hypot(ev.x - tgt[0], ev.z - tgt[1])
    if obj["start_dist"] is None:
        obj["start_dist"] = d
    if obj["min_dist"] is None or d < float(obj["min_dist"]):
        obj["min_dist"] = d
        obj["travel_at_min"] = travel_m
    obj["dist"] = d
    obj["travel_since_min"] = travel_m - float(obj.get("travel_at_min", travel_m))
    if d <= cfg.r_obj_m:
        obj["approached"] = True


def _object_satisfied(c: ObjectConstraint, obj: dict[str, Any], cfg: PerceptionConfig) -> bool:
    if not _confirmed(obj, cfg) or "dist" not in obj:
        return False
    d, dmin, d0 = float(obj["dist"]), float(obj["min_dist"]), float(obj["start_dist"])
    if c.relation in ("approach", "stop_at"):
        return d <= cfg.r_obj_m
    if c.relation == "pass":
        # went by it: farther again than at the closest approach, or walked on from there
        moved_on = float(obj.get("travel_since_min", 0.0)) >= cfg.move_away_m
        return bool(obj["approached"]) and (d > dmin + 0.5 * cfg.move_away_m or moved_on)
    if c.relation == "move_away":
        return d >= d0 + cfg.move_away_m
    return bool(obj["approached"]) and d >= dmin + cfg.move_away_m  # approach_then_move_away


def _location_satisfied(
    c: LocationConstraint, sub_rec: dict[str, Any], rec: dict[str, Any], cfg: PerceptionConfig
) -> bool:
    if any(q.relation == "with" and not q.region for q in c.qualifiers) and c.mode in ("enter", "inside"):
        # "enter the bedroom with the purple bed": the right bedroom, once its bed was seen inside
        return bool(sub_rec.get("with_seen")) and rec["state"] == "inside"
    if c.mode == "enter":
        return bool(sub_rec["entered"])
    if c.mode == "exit":
        return bool(sub_rec["exited"])
    if c.mode == "inside":
        return bool(rec["state"] == "inside")
    if c.mode == "visited":
        return bool(rec["visited"])
    # a traversal: entered, stayed, then left (an exit seen before the entry is not its end)
    return bool(sub_rec.get("left_after_entry")) and int(sub_rec["inside_obs"]) >= cfg.kappa_in


Transitions = dict[str, tuple[str, str]]


def update_regions(
    region_states: dict[str, dict[str, Any]], ev: StepEvidence, cfg: PerceptionConfig
) -> Transitions:
    """Folds one perception event's region answers into the episode's region records (in place);
    returns each answered region's ``(before, after)`` stable state. Once per step, whatever number
    of sub-instructions are tracked."""
    if not ev.perceived:
        return {}
    return {
        region: update_region(region_states.setdefault(region, new_region_record()), p, cfg)
        for region, p in ev.regions.items()
    }


def update_sub_instruction(
    sub: SubInstruction,
    tracker: dict[str, Any],
    region_states: dict[str, dict[str, Any]],
    ev: StepEvidence,
    cfg: PerceptionConfig,
    turn_step_deg: float = 30.0,
    transitions: Transitions | None = None,
    room: str | None = None,
) -> bool:
    """Folds one step of evidence into ``tracker`` and ``region_states`` (in place); returns
    whether every constraint of ``sub`` is now satisfied (eq. subinstruction_done). Satisfaction is
    latched: a constraint once met stays met for this sub-instruction.

    ``transitions``: the region transitions :func:`update_regions` already made this step (when
    several trackers see the same evidence); None updates ``region_states`` here. ``room``: the
    room the route places the objects ``sub`` arrives at in (graph.following.route_room); their
    instances are chosen by it unless they name their own region."""
    dyaw = wrap_angle_rad(ev.yaw_rad - float(tracker["last_yaw_rad"]))
    if not ev.scanning:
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
        _update_object(
            tracker["objects"][c.phrase.text],
            choose_sighting(c, ev, cfg, room if _in_route_room(c) else None),
            ev.perceived,
            ev,
            cfg,
            float(tracker["travel_m"]),
        )
    for key, rec in tracker["objects"].items():
        if key.startswith(QUALIFIER_KEY):
            found = sightings_of(ev.objects.get(key[len(QUALIFIER_KEY) :]))
            _update_object(
                rec, found[0] if found else None, ev.perceived, ev, cfg, float(tracker["travel_m"])
            )
    if transitions is None:
        transitions = update_regions(region_states, ev, cfg)
    if ev.perceived:
        for region, (before, after) in transitions.items():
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
                if sub_rec["entered"]:
                    sub_rec["left_after_entry"] = True
    for c in sub.constraints:
        if not isinstance(c, LocationConstraint):
            continue
        if _with_seen(c, region_states, ev, cfg):
            tracker["regions"][c.region]["with_seen"] = True
        if c.region in ev.region_seen:
            tracker["regions"][c.region]["seen_xz"] = list(ev.region_seen[c.region])
    sat: list[bool] = list(tracker["satisfied"])
    for i, c in enumerate(sub.constraints):
        if sat[i]:
            continue
        if isinstance(c, ObjectConstraint):
            obj = tracker["objects"][c.phrase.text]
            sat[i] = _object_satisfied(c, obj, cfg)
            if sat[i] and c.relation == "stop_at" and c.qualifiers and not obj.get("verified"):
                # "stop by the mirror near the coat rack": which mirror is checked before stopping;
                # after a re-grounding (graph.following) the best guess is taken
                sat[i] = tracker.get("regrounded") is not None
        elif isinstance(c, LocationConstraint):
            # the episode's region record exists once the region was perceived (or the tracker was
            # started against the episode's records); before that it is the unknown state
            rec = region_states.setdefault(c.region, new_region_record())
            sat[i] = _location_satisfied(c, tracker["regions"][c.region], rec, cfg)
        elif isinstance(c, TurnConstraint):
            sat[i] = c.satisfied_by(float(tracker["delta_psi_deg"]))
        elif isinstance(c, MotionConstraint) and not ev.scanning:
            ref = float(tracker["ref_yaw_rad"])
            (x0, z0), (x1, z1) = tracker["recent_xz"][0], tracker["recent_xz"][-1]
            sx, sz = tracker["start_xz"]
            sat[i] = c.direction in (
                classify_motion(ref, x1 - x0, z1 - z0, cfg),
                classify_motion(ref, ev.x - sx, ev.z - sz, cfg),
            )
    tracker["satisfied"] = sat
    _mark_turns_done(sub, tracker, turn_step_deg)
    if not sub.constraints:
        return float(tracker["travel_m"]) >= cfg.free_travel_m
    waive_manner(sub, tracker)
    return sub_complete(sub, tracker, cfg)


def _in_route_room(c: ObjectConstraint) -> bool:
    """An object the agent arrives at whose own phrase names no region it lies in."""
    own = any(q.relation == "in" and q.region for q in c.qualifiers)
    return c.relation in ("approach", "stop_at") and not own


def sub_complete(sub: SubInstruction, tracker: dict[str, Any], cfg: PerceptionConfig) -> bool:
    """Eq. subinstruction_done on the tracker as it stands: every constraint met or waived and every
    explicit turn executed (a step without constraints: ``free_travel_m`` walked)."""
    if not sub.constraints:
        return float(tracker["travel_m"]) >= cfg.free_travel_m
    waived = set(tracker.get("waived", []))
    sat = list(tracker["satisfied"])
    for t, k in hint_turns(sub).items():
        # "turn left into the bedroom": done when the bedroom is entered, whatever the heading
        sat[t] = sat[t] or sat[k]
        if sat[k]:
            tracker["turns_done"][t] = True
    turns = [tracker["turns_done"][i] for i, c in enumerate(sub.constraints) if isinstance(c, TurnConstraint)]
    return all(ok or i in waived for i, ok in enumerate(sat)) and all(turns)


def waive_turns(sub: SubInstruction, tracker: dict[str, Any]) -> list[int]:
    """Gives up the explicit turns of ``sub`` not yet executed (they go to ``tracker["waived"]``
    and count as executed); returns their indices."""
    done = list(tracker.get("turns_done") or [False] * len(sub.constraints))
    idx = [i for i, c in enumerate(sub.constraints) if isinstance(c, TurnConstraint) and not done[i]]
    for i in idx:
        done[i] = True
    tracker["turns_done"] = done
    if idx:
        tracker["waived"] = sorted(set(tracker.get("waived", [])) | set(idx))
    return idx


def reset_objects(tracker: dict[str, Any]) -> None:
    """Drops the tracker's object hypotheses (support, estimates, distances): re-grounding."""
    tracker["objects"] = {
        k: {**v, "events": [], "estimates": [], "min_dist": None, "start_dist": None, "approached": False}
        for k, v in tracker["objects"].items()
    }
    for v in tracker["objects"].values():
        v.pop("dist", None)
        v.pop("verified", None)


def qualifier_targets(tracker: dict[str, Any], cfg: PerceptionConfig) -> dict[str, tuple[float, float]]:
    """Confirmed positions of the qualifier objects the tracker follows (phrase -> world (x, z))."""
    out = {}
    for key, rec in tracker["objects"].items():
        if key.startswith(QUALIFIER_KEY):
            tgt = _target(rec)
            if tgt is not None and _confirmed(rec, cfg):
                out[key[len(QUALIFIER_KEY) :]] = tgt
    return out


def object_targets(
    sub: SubInstruction, tracker: dict[str, Any], cfg: PerceptionConfig
) -> list[tuple[int, tuple[float, float]]]:
    """The localised and confirmed object targets of ``sub``, in execution order, as
    ``(constraint index, world (x, z))``."""
    out = []
    for i in execution_order(sub):
        c = sub.constraints[i]
        if isinstance(c, ObjectConstraint):
            obj = tracker["objects"][c.phrase.text]
            tgt = _target(obj)
            if tgt is not None and _confirmed(obj, cfg):
                out.append((i, tgt))
    return out


def is_landmark(c: Any) -> bool:
    return isinstance(c, ObjectConstraint | LocationConstraint)


def waive_manner(sub: SubInstruction, tracker: dict[str, Any]) -> None:
    """Once every landmark constraint of ``sub`` is met, its open relative-motion constraints are a
    manner of getting there, no longer a goal: their indices go to ``tracker["waived"]``."""
    sat = tracker["satisfied"]
    marks = [i for i, c in enumerate(sub.constraints) if is_landmark(c)]
    if not marks or not all(sat[i] for i in marks):
        return
    open_motion = [i for i, c in enumerate(sub.constraints) if isinstance(c, MotionConstraint) and not sat[i]]
    if open_motion:
        tracker["waived"] = sorted(set(tracker.get("waived", [])) | set(open_motion))


def _with_seen(
    c: LocationConstraint, region_states: dict[str, dict[str, Any]], ev: StepEvidence, cfg: PerceptionConfig
) -> bool:
    """ "The bedroom with the purple bed": inside the region, an instance of each ``with`` object is
    seen within ``room_m`` of the agent."""
    withs = [q for q in c.qualifiers if q.relation == "with" and not q.region]
    if not withs or region_states.get(c.region, {}).get("state") != "inside":
        return False
    return all(
        any(math.hypot(px - ev.x, pz - ev.z) <= cfg.room_m for px, pz in _positions(qualifier_phrase(q), ev))
        for q in withs
    )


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
