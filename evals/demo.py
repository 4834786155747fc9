"""``lgvln demo``: one full episode of the agent on the embedded default (a generated val_unseen
house, the ``mono`` profile), checkpointed in SQLite, with the picture ``lgvln map`` draws of what it
mapped (legend: estimated and true trajectory, goal, waypoints, value, obstacles)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from evals.agent import RunSpec, build_runner, trace_file
from evals.mapview import draw_thread_map
from graph.perception.profiles import profile_uses_odometry
from graph.store import CheckpointStore


def run_demo(profile: str, episode_id: int, db: str, out_dir: str) -> dict[str, Any]:
    thread = f"demo-{profile}-{episode_id}-{time.strftime('%Y%m%d-%H%M%S')}"
    spec = RunSpec(episode_id=episode_id, profile=profile)
    t0 = time.perf_counter()
    with CheckpointStore(db) as store:
        runner, ep = build_runner(spec, store, trace_path=trace_file(db, thread))
        text = ep.instruction.instruction_text
        final: dict[str, Any] = dict(
            runner.start(thread, str(ep.episode_id), text, int(ep.episode_id), {"spec": spec.to_json()})
        )
        picture = Path(
            draw_thread_map(
                runner,
                store,
                thread,
                Path(out_dir) / f"{thread}_map.png",
                episode=ep,
                agent_world=profile_uses_odometry(profile),
            )["png"]
        )
    rec: dict[str, Any] = dict(final.get("record") or {})
    return {
        "thread": thread,
        "db": db,
        "episode_id": ep.episode_id,
        "scene_id": ep.scene_id,
        "instruction": text,
        "profile": profile,
        "outcome": rec.get("outcome"),
        "sub_instructions_done": f"{rec.get('sub_instructions_done')}/{rec.get('sub_instructions')}",
        "steps": final.get("step"),
        "metrics": rec.get("metrics", {}),
        "map_png": str(picture),
        "trace": str(trace_file(db, thread)),
        "seconds": time.perf_counter() - t0,
    }
