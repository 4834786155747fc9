"""How a careful follower moves through the sub-instructions (ours; the paper leaves this policy open).

The paper advances to the next sub-instruction only when every constraint of the active one is
satisfied (eq. subinstruction_done). A person following directions does more, and so does the
agent here, on top of the same constraint trackers (:mod:`graph.constraints`):

- **Watching ahead.** The landmarks of the next ``lookahead`` sub-instructions and of the
  destination are tracked too (their trackers run on the same evidence). Entering the region a
  later sub-instruction asks for (enter / inside) means the steps before it are behind the agent:
  they end as ``overtaken``. The destination reached (its object approached, or its region entered)
  ends every step before it, but only where the route the instruction describes allows it: the
  agent must be inside the last region the instruction names before the destination (and inside
  the destination's own "in the kitchen"). Nothing overtakes a step that asks to leave a region
  while the agent is still inside it ("leave the master bedroom ... enter the living room": the
  living room seen through the bedroom's door, or a second bedroom the phrase also grounds to,
  is not an entry before the bedroom is left: such entries are forgotten).
- **The instance the route leads to.** The destination object is looked for in the room the route
  leaves the agent in (:func:`route_room`): "go left into the kitchen, then stop next to the black
  chair" is not ended by a black chair in the dining room, even after the kitchen step was skipped
  as stalled (its entry never registered).
- **Bounded effort.** A sub-instruction without progress (a constraint newly met, or a closer
  approach to its localised target) for ``stall_steps`` is re-grounded (its target hypotheses are
  dropped and perception is refreshed); after as many more it is skipped as ``stalled``. The
  destination is never skipped: the agent keeps looking rather than stop where it never saw it.
- **No endless turning.** After ``spin_steps`` turns in a row without moving, explicit turns still
  pending are given up (``waived``) and the planner must move.

Every ending is recorded in the sub-instruction's tracker as ``tracker["outcome"]``
(``done`` / ``overtaken`` / ``stalled``) with the step, so an episode record says why each step ended.
"""

from __future__ import annotations

import math
from typing import Any, Literal

from graph.config import FollowingConfig
from graph.env import FORWARD
from graph.instructions.schema import LocationConstraint, ObjectConstraint, SubInstruction

Outcome = Literal["done", "overtaken", "stalled"]
StallAction = Literal["reground", "skip"]


def destination_index(subs: list[SubInstruction]) -> int | None:
    """The sub-instruction that says where the agent ends: the last one with a landmark."""
    for i in range(len(subs) - 1, -1, -1):
        if any(isinstance(c, ObjectConstraint | LocationConstraint) for c in subs[i].constraints):
            return i
    return None


def watched_indices(subs: list[SubInstruction], active: int, dest: int | None, lookahead: int) -> list[int]:
    """The later sub-instructions whose landmarks are tracked while ``active`` is: the next
    ``lookahead`` ones, the destination and the one naming the room it lies in (route_entry)."""
    out = [j for j in range(active + 1, min(len(subs), active + 1 + lookahead))]
    extra = [] if dest is None else [dest, *(k for k, _ in [route_entry(subs, dest)] if k is not None)]
    for j in extra:
        if j > active and j not in out:
            out.append(j)
    return sorted(out)


def arrival_met(sub: SubInstruction, tracker: dict[str, Any], objects: bool) -> bool:
    """Whether ``sub`` has an arrival landmark and every arrival landmark is met: a region to enter
    or be inside, and with ``objects`` an object to approach or stop at. Passing, leaving and
    traversing say nothing about where the agent is now."""
    sat = tracker["satisfied"]
    arrivals = [i for i, c in enumerate(sub.constraints) if _is_arrival(c, objects)]
    return bool(arrivals) and all(sat[i] for i in arrivals)


def _is_arrival(c: object, objects: bool) -> bool:
    if isinstance(c, LocationConstraint):
        return c.mode in ("enter", "inside")
    return objects and isinstance(c, ObjectConstraint) and c.relation in ("approach", "stop_at")


def route_entry(subs: list[SubInstruction], dest: int) -> tuple[int | None, LocationConstraint | None]:
    """The last region the instruction enters up to the destination ("go into the bedroom with the
    navy bed. Stop by the wardrobe"): its sub-instruction index and constraint."""
    found: tuple[int | None, LocationConstraint | None] = (None, None)
    for k, sub in enumerate(subs[: dest + 1]):
        for c in sub.constraints:
            if isinstance(c, LocationConstraint) and c.mode in ("enter", "inside"):
                found = (k, c)
    return found


def route_room(subs: list[SubInstruction], dest: int) -> str | None:
    """The room the route leaves the agent in when it reaches the destination ("go left into the
    kitchen. Then stop next to the black chair": the chair in the kitchen): the region of the last
    location constraint up to the destination, when that one enters it (enter / inside). None when
    the route then leaves or walks through a region, or names none."""
    last: LocationConstraint | None = None
    for sub in subs[: dest + 1]:
        for c in sub.constraints:
            if isinstance(c, LocationConstraint):
                last = c
    return last.region if last is not None and last.mode in ("enter", "inside") else None


def route_ok(
    subs: list[SubInstruction],
    dest: int,
    trackers: dict[int, dict[str, Any]],
    region_states: dict[str, dict[str, Any]],
) -> bool:
    """Whether the agent is where the route places the destination: inside the last region the
    instruction enters (and, for "the bedroom with the navy bed", that bed was seen inside it)
    and inside the destination object's own "in" region ("the plant in the kitchen")."""
    k, entry = route_entry(subs, dest)
    regions = [] if entry is None else [entry.region]
    for c in subs[dest].constraints:
        if isinstance(c, ObjectConstraint):
            regions += [q.head for q in c.qualifiers if q.relation == "in" and q.region]
    if not all(region_states.get(r, {}).get("state") == "inside" for r in regions):
        return False
    if entry is not None and any(q.relation == "with" and not q.region for q in entry.qualifiers):
        rec = (trackers.get(k) or {}).get("regions", {}).get(entry.region, {}) if k is not None else {}
        return bool(rec.get("with_seen"))
    return True


def left_behind(
    subs: list[SubInstruction],
    start: int,
    stop: int,
    trackers: dict[int, dict[str, Any]],
    region_states: dict[str, dict[str, Any]],
) -> bool:
    """Whether the regions the steps ``start`` .. ``stop - 1`` ask to leave are left: each such
    exit is met in its tracker, or the agent is not inside that region now. A later landmark may
    overtake those steps only then. ``trackers``: the active and watched steps' trackers by index
    (the regions of other steps are not asked about, so their state says nothing now)."""
    for k in range(start, stop):
        if k not in trackers:
            continue  # a step neither active nor watched: its regions are not asked about
        sat = trackers[k]["satisfied"]
        for idx, c in enumerate(subs[k].constraints):
            if not isinstance(c, LocationConstraint) or c.mode != "exit" or sat[idx]:
                continue
            if region_states.get(c.region, {}).get("state") == "inside":
                return False
    return True


def forget_entries(sub: SubInstruction, tracker: dict[str, Any]) -> None:
    """Drops the region entries a watched step saw while a step before it still asks to leave the
    room the agent is in (:func:`left_behind`), and the region constraints they met: the room seen
    through the door, or one the phrase also grounds to, is entered only once the route gets there."""
    for idx, c in enumerate(sub.constraints):
        if isinstance(c, LocationConstraint):
            tracker["satisfied"][idx] = False
    for rec in tracker["regions"].values():
        rec["entered"] = False
        rec["left_after_entry"] = False
        rec["inside_obs"] = 0


def verified(sub: SubInstruction, tracker: dict[str, Any]) -> bool:
    """Every object the sub-instruction stops at or approaches was seen with all its qualifiers
    agreeing at least once ("the wardrobe beside the navy bed", with the navy bed in view)."""
    return all(
        bool(tracker["objects"][c.phrase.text].get("verified"))
        for c in sub.constraints
        if isinstance(c, ObjectConstraint) and c.relation in ("approach", "stop_at")
    )


def progress_count(tracker: dict[str, Any]) -> int:
    """Steps towards completion so far: constraints met (or waived), explicit turns executed,
    regions entered, objects approached, and the first evidence of the value query's target."""
    waived = set(tracker.get("waived", []))
    met = sum(1 for i, ok in enumerate(tracker["satisfied"]) if ok or i in waived)
    met += sum(1 for d in tracker.get("turns_done", []) if d)
    met += sum(1 for r in tracker["regions"].values() if r.get("entered"))
    met += sum(1 for k, o in tracker["objects"].items() if o.get("approached") and not k.startswith("q:"))
    return met + (1 if tracker.get("evidence_step") is not None else 0)


def note_progress(
    tracker: dict[str, Any], step: int, target_dist_m: float | None, cfg: FollowingConfig
) -> None:
    """Records the step of the last progress: more constraints met, or the localised target
    ``target_dist_m`` away is ``progress_m`` closer than ever before."""
    count = progress_count(tracker)
    closer = False  # the first localisation of the target counts as progress too
    if target_dist_m is not None:
        best = tracker.get("best_target_m")
        if best is None or target_dist_m < float(best) - cfg.progress_m:
            tracker["best_target_m"] = target_dist_m
            closer = True
    if count > int(tracker.get("progress_count", 0)) or closer:
        tracker["progress_step"] = step
    tracker["progress_count"] = max(count, int(tracker.get("progress_count", 0)))
    tracker.setdefault("progress_step", step)


def stall_action(
    tracker: dict[str, Any], step: int, is_destination: bool, cfg: FollowingConfig
) -> StallAction | None:
    """What to do about a sub-instruction without progress: re-ground it after ``stall_steps``,
    skip it after as many more (never the destination: it is re-grounded again instead)."""
    since = step - int(tracker.get("progress_step", step))
    if since < cfg.stall_steps:
        return None
    if tracker.get("regrounded") is None or is_destination:
        return "reground"
    return "skip"


def spinning(actions: list[int], poses: list[list[float]], cfg: FollowingConfig, min_move_m: float) -> bool:
    """The last ``spin_steps`` actions were all turns and the agent did not move."""
    n = cfg.spin_steps
    if len(actions) < n or len(poses) < n + 1:
        return False
    if any(a == FORWARD for a in actions[-n:]):
        return False
    a, b = poses[-n - 1], poses[-1]
    return math.hypot(b[0] - a[0], b[1] - a[1]) < min_move_m


def end_tracker(tracker: dict[str, Any], outcome: Outcome, step: int) -> None:
    tracker["outcome"] = outcome
    tracker["ended_step"] = step
