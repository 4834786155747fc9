"""``lgvln demo``: one full episode of the agent on the embedded default (a generated val_unseen
house, the ``mono`` profile), checkpointed in SQLite, with a picture of what it mapped."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image, ImageDraw

from evals.agent import RunSpec, build_runner, trace_file
from graph.nodes.common import pose_xz_yaw
from graph.store import CheckpointStore


def map_picture(runner: Any, state: dict[str, Any], path: Path, size_cells: int = 320) -> Path:
    """The agent's global map around its final pose: traversable (green), occupied (red), unknown
    (dark), value (brightness), the trajectory coloured by time, start (blue) and end (white)."""
    x, z, _ = pose_xz_yaw(state["T_body_to_world"])
    hist = state["pose_history"]
    cx = float(np.mean([p[0] for p in hist])) if hist else x
    cz = float(np.mean([p[1] for p in hist])) if hist else z
    win = runner.ctx.world_map.local_window((cx, cz), size_cells)
    img = np.full((size_cells, size_cells, 3), 30, np.uint8)
    val = np.clip(np.nan_to_num(win.value), 0.0, 1.0)
    img[win.navigable] = np.stack([40 + 60 * val, 120 + 120 * val, 40 + 60 * val], -1)[win.navigable].astype(
        np.uint8
    )
    img[win.occupied] = (200, 40, 40)
    scale = 2
    pic = Image.fromarray(img).resize((size_cells * scale, size_cells * scale), Image.Resampling.NEAREST)
    d = ImageDraw.Draw(pic)
    pts = []
    for p in hist:
        cell = win.world_to_window(p[0], p[1])
        if cell is not None:
            pts.append((cell[1] * scale, cell[0] * scale))
    for i in range(1, len(pts)):
        t = i / max(1, len(pts) - 1)
        d.line(
            [pts[i - 1], pts[i]], fill=(int(255 * t), int(200 * (1 - t)) + 55, 255 - int(200 * t)), width=3
        )
    if pts:
        d.ellipse([pts[0][0] - 5, pts[0][1] - 5, pts[0][0] + 5, pts[0][1] + 5], fill=(60, 120, 255))
        d.ellipse([pts[-1][0] - 5, pts[-1][1] - 5, pts[-1][0] + 5, pts[-1][1] + 5], fill=(255, 255, 255))
    path.parent.mkdir(parents=True, exist_ok=True)
    pic.save(path)
    return path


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
        picture = map_picture(runner, final, Path(out_dir) / f"{thread}_map.png")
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
