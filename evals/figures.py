"""The report's figures as PNG (OpenCV drawing; matplotlib is not a dependency).

* :func:`navi_figure` — the paper's Fig. NAVI for chosen decision steps of one graph episode: the
  RGB frame with the active sub-instruction, the descriptor (CleanDIFT-role) score map of the
  visual reference, the fused image-space value map, and the top-down navigation state
  (traversable grey, obstacles green, SLIC boundaries white, the five best superpixel centroids,
  the trajectory from blue to green). The internal state of a step is obtained by forking the
  episode's thread from the checkpoint that starts the step (on a copy of its database) with a
  recorder that captures what the navigation subgraph hands to ``--rerun`` recordings.
* :func:`depth_figure` — Fig. depth_examples: RGB, simulator depth, emulated monocular depth
  after the fixed scale s0, absolute error, confidence and a predicted-vs-true scatter with the
  ``y = x`` line and the ``delta < 1.25`` band.
* :func:`trajectory_figure` — an episode over the house map (:func:`evals.world.topdown.render_topdown`
  draws the house and the reference path) with each agent's path.
"""

from __future__ import annotations

import contextlib
import math
import shutil
import sqlite3
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
from numpy.typing import NDArray

if TYPE_CHECKING:
    import rust_tools
    from evals.datasets.r2r_ce import Episode
    from evals.rundir import EpisodeRecord, RunData
    from evals.world.spec import HouseSpec

U8 = NDArray[np.uint8]
F32 = NDArray[np.float32]

PANEL_PX = 320  # side of one square panel
CAPTION_PX = 44  # caption bar above a panel
TOP_K = 5  # superpixel centroids drawn (Fig. NAVI)
#: colours (RGB) of the five best centroids, best first
TOP_COLOURS = ((255, 40, 40), (255, 160, 0), (250, 240, 40), (200, 60, 255), (40, 220, 255))
#: (RGB) per run in trajectory plots, by the start of its name (``<agent>-<profile>-<variant>``)
RUN_COLOURS = (
    ("lgvln-mono-default", (30, 90, 230)),
    ("lgvln-hybrid-default", (0, 170, 200)),
    ("lgvln-oracle-default", (120, 40, 200)),
    ("lgvln-", (90, 140, 255)),
    ("frontier", (230, 120, 20)),
    ("forward", (200, 60, 160)),
    ("random", (120, 120, 120)),
    ("follower", (20, 160, 60)),
)
TOPDOWN_MARGIN_M = 0.5  # evals.world.topdown.render_topdown's margin around the house


class FigureError(RuntimeError):
    """A figure that cannot be drawn (no such step, no checkpoints)."""


# ---- drawing helpers ----------------------------------------------------------------------------


def colourize(
    values: NDArray[np.floating], mask: NDArray[np.bool_] | None = None, vmax: float | None = None
) -> U8:
    """JET colours (RGB) of ``values`` scaled to [0, ``vmax``] (default: their maximum); black
    outside ``mask``."""
    v = np.nan_to_num(np.asarray(values, dtype=np.float32))
    top = float(v[mask].max()) if mask is not None and mask.any() else float(v.max(initial=0.0))
    top = vmax if vmax is not None else top
    scaled = np.clip(v / top, 0.0, 1.0) if top > 0 else np.zeros_like(v)
    bgr = cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_JET)
    rgb: U8 = np.asarray(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), np.uint8)
    if mask is not None:
        rgb[~mask] = 0
    return rgb


def _wrap(text: str, width_chars: int) -> list[str]:
    lines, cur = [], ""
    for word in text.split():
        if cur and len(cur) + 1 + len(word) > width_chars:
            lines.append(cur)
            cur = word
        else:
            cur = f"{cur} {word}".strip()
    return [*lines, cur] if cur else lines


def panel(img: NDArray[np.uint8], caption: str, size_px: int = PANEL_PX) -> U8:
    """``img`` (RGB) scaled into a ``size_px`` square with a caption bar (two lines at most) above."""
    h, w = img.shape[:2]
    s = size_px / max(h, w)
    interp = cv2.INTER_NEAREST if s >= 1.0 else cv2.INTER_AREA
    scaled = cv2.resize(img, (max(1, round(w * s)), max(1, round(h * s))), interpolation=interp)
    out = np.full((size_px + CAPTION_PX, size_px, 3), 255, np.uint8)
    y0 = CAPTION_PX + (size_px - scaled.shape[0]) // 2
    x0 = (size_px - scaled.shape[1]) // 2
    out[y0 : y0 + scaled.shape[0], x0 : x0 + scaled.shape[1]] = scaled
    for i, line in enumerate(_wrap(caption, 44)[:2]):
        cv2.putText(out, line, (6, 17 + 19 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (20, 20, 20), 1, cv2.LINE_AA)
    return out


def grid(rows: Sequence[Sequence[U8]], gap_px: int = 6) -> U8:
    """Panels of equal size laid out in rows, white gaps between them."""
    h, w = rows[0][0].shape[:2]
    n = max(len(r) for r in rows)
    out = np.full((len(rows) * (h + gap_px) - gap_px, n * (w + gap_px) - gap_px, 3), 255, np.uint8)
    for i, r in enumerate(rows):
        for j, p in enumerate(r):
            out[i * (h + gap_px) : i * (h + gap_px) + h, j * (w + gap_px) : j * (w + gap_px) + w] = p
    return out


def save_png(img: NDArray[np.uint8], path: Path) -> Path:
    """Writes an RGB image as PNG (creating the directory)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(path), cv2.cvtColor(img, cv2.COLOR_RGB2BGR)):
        raise FigureError(f"could not write {path}")
    return path


def time_colour(t: float) -> tuple[int, int, int]:
    """Blue at t = 0 to green at t = 1 (RGB), the paper's trajectory colouring."""
    t = min(1.0, max(0.0, t))
    return (0, round(90 + 130 * t), round(255 * (1.0 - t)))


# ---- Fig. NAVI ----------------------------------------------------------------------------------


@dataclass
class NaviStep:
    """What one decision step showed and decided (captured while the forked step runs)."""

    step: int
    sub_instruction: str
    rgb: U8
    descriptor_score: F32 | None  # visual-reference similarity in [0, 1], None without a detected target
    value: F32 | None  # fused image-space value, None when no perception event ran this step
    valid: NDArray[np.bool_]
    navigable: NDArray[np.bool_]  # local window (row from z, column from x)
    occupied: NDArray[np.bool_]
    labels: NDArray[np.int32] | None
    window: rust_tools.LocalWindow  # the map window navigable, occupied and labels are cells of
    candidates: list[tuple[tuple[float, float], float]]
    waypoint_xz: tuple[float, float] | None
    trajectory_xz: list[tuple[float, float]]
    agent_xz_yaw: tuple[float, float, float]
    planned: bool = True  # False: the agent turned as the instruction said; the planner ran for the picture


class CaptureDoneError(Exception):
    """Raised by :class:`NaviCapture` once its step is captured: stops the forked episode."""


class NaviCapture:
    """Captures one decision step of a forked episode. As the ``ctx.recorder`` it receives what the
    navigation subgraph hands to recordings after planning (``log_step``); as a tap on the
    environment it sees the step's action go out, captures the step if the planner was skipped
    (an explicit turn of the instruction: the planner is then run here on the same map, for the
    picture only) and stops the episode before the action is executed."""

    def __init__(self, runner: Any, step: int, start_values: dict[str, Any]) -> None:
        self.runner = runner
        self.step = step
        self.captured: NaviStep | None = None
        self.start_values = start_values
        self.env = runner.ctx.env
        self.trajectory = [(float(p[0]), float(p[1])) for p in start_values.get("pose_history", [])]

    # ---- the recorder protocol (graph.recording.RerunRecorder) ---------------------------------
    def log_step(
        self, step: int, fp: Any, plan: rust_tools.PlanOutcome | None, window: Any, height_m: float
    ) -> None:
        if step == self.step and self.captured is None and window is not None:
            self.captured = self._capture(fp, plan, window, planned=True)

    def close(self) -> None:
        """Nothing to flush."""

    # ---- the environment tap -------------------------------------------------------------------
    def act(self, action: int, *, scan: bool = False) -> Any:
        fp = self.runner.ctx.step.peek("frame")
        if self.captured is None and fp is not None and not scan:
            self.captured = self._capture_unplanned(fp)
        raise CaptureDoneError

    def __getattr__(self, name: str) -> Any:
        return getattr(self.env, name)

    # ---- capture -------------------------------------------------------------------------------
    def _capture_unplanned(self, fp: Any) -> NaviStep:
        from graph.nodes.common import body_from_camera, sim3_to_state
        from graph.nodes.decision import plan

        ctx = self.runner.ctx
        pose = sim3_to_state(body_from_camera(fp.T_cam_to_world, ctx.config.camera.height_m))
        out = plan(ctx, {**self.start_values, "T_body_to_world": pose})  # type: ignore[typeddict-item]
        t = fp.T_cam_to_world.translation
        window = ctx.world_map.local_window((float(t[0]), float(t[2])), ctx.config.mapping.local_window_cells)
        return self._capture(fp, out, window, planned=False)

    def _capture(self, fp: Any, plan: rust_tools.PlanOutcome | None, window: Any, planned: bool) -> NaviStep:
        from graph.nodes.common import yaw_of

        ctx = self.runner.ctx
        values = self.start_values
        subs = values.get("sub_instructions", [])
        index = int(values.get("active_index", 0))
        text = str(subs[index]["text"]) if 0 <= index < len(subs) else "(all sub-instructions done)"
        vocabs = values.get("vocabulary", [])
        vocab = vocabs[index] if 0 <= index < len(vocabs) else {}
        p = ctx.step.peek("perception")
        sel = None if plan is None else plan.selection.xz
        labels = None if plan is None else plan.labels
        t = fp.T_cam_to_world.translation
        return NaviStep(
            step=self.step,
            sub_instruction=text,
            rgb=np.asarray(fp.obs.rgb, np.uint8).copy(),
            descriptor_score=descriptor_score(ctx, fp, list(vocab.get("objects", []))),
            value=None if p is None else np.asarray(p.value.value, np.float32).copy(),
            valid=np.asarray(fp.select, bool).copy(),
            navigable=np.asarray(window.navigable, bool),
            occupied=np.asarray(window.occupied, bool),
            labels=None if labels is None else np.asarray(labels, np.int32),
            window=window,
            candidates=[] if plan is None else [((c[0][0], c[0][1]), c[1]) for c in plan.candidates],
            waypoint_xz=None if sel is None else (float(sel[0]), float(sel[1])),
            trajectory_xz=[*self.trajectory, (float(t[0]), float(t[2]))],
            agent_xz_yaw=(float(t[0]), float(t[2]), yaw_of(fp.T_cam_to_world)),
            planned=planned,
        )


def descriptor_score(ctx: Any, fp: Any, phrases: list[str]) -> F32 | None:
    """The dense descriptor similarity to the visual reference of the best detected target phrase
    (what the value fusion's ``A`` term starts from), or None when no target is detected."""
    from graph.perception.descriptor import reference_descriptor, visual_reference_map

    stack = ctx.perception
    if not phrases or stack.descriptor is None:
        return None
    obs = fp.obs
    if stack.needs_segmentation and obs.instance_ids is None:
        obs = ctx.env.observe(semantic=True)
    instances = stack.detect(obs, phrases)
    if not instances:
        return None
    desc = getattr(fp.frame, "descriptors", None)
    if desc is None:
        desc = stack.descriptor.describe(obs.rgb)
    ref = reference_descriptor(desc, instances[0].mask)
    if ref is None:
        return None
    score: F32 = np.asarray(visual_reference_map(desc, ref), np.float32)
    if score.shape != fp.select.shape:
        score = np.asarray(
            cv2.resize(score, fp.select.shape[::-1], interpolation=cv2.INTER_LINEAR), np.float32
        )
    return score


def _copy_db(src: Path, dst: Path) -> None:
    """A consistent copy of a SQLite database (the online backup API)."""
    with sqlite3.connect(f"file:{src}?mode=ro", uri=True) as a, sqlite3.connect(dst) as b:
        a.backup(b)


def capture_steps(db: Path, thread: str, steps: Sequence[int]) -> list[NaviStep]:
    """For each of ``steps``: forks ``thread`` from the checkpoint that starts the step (on a
    temporary copy of ``db``, which stays untouched) and captures the step's internal products.
    A step the episode does not reach, or where it does not act, is left out."""
    from evals.agent import build_runner, spec_of_thread
    from graph.runner import thread_config
    from graph.store import CheckpointStore

    tmp = Path(tempfile.mkdtemp(prefix="lgvln-navi-"))
    out = []
    try:
        copy = tmp / "fork.sqlite"
        _copy_db(db, copy)
        with CheckpointStore(copy) as store:
            spec = spec_of_thread(store, thread)
            for step in sorted(set(steps)):
                runner, _ = build_runner(spec, store)
                rows = [r for r in runner.history(thread) if r.subgraph == "navigation" and r.step == step]
                if not rows:
                    continue
                values = dict(runner.graph.get_state(thread_config(thread, rows[0].checkpoint_id)).values)
                capture = NaviCapture(runner, step, values)
                runner.ctx.recorder = capture
                runner.ctx.env = capture
                with contextlib.suppress(CaptureDoneError):
                    runner.fork(thread, rows[0].checkpoint_id, {}, f"figure-navi/{thread}/{step}")
                if capture.captured is not None:
                    out.append(capture.captured)
        return out
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def topdown_state(s: NaviStep, size_px: int = PANEL_PX, view_m: float = 10.0) -> U8:
    """The top-down navigation state around the agent (``view_m`` square; x right, z down)."""
    nav, occ = s.navigable, s.occupied
    img = np.full((*nav.shape, 3), 25, np.uint8)
    img[nav] = (150, 150, 150)
    img[occ] = (40, 190, 70)
    if s.labels is not None:
        lab = s.labels
        inside = lab >= 0
        edge = np.zeros(lab.shape, bool)  # a cell whose left or upper neighbour is another superpixel
        edge[:, 1:] |= (lab[:, 1:] != lab[:, :-1]) & inside[:, 1:] & inside[:, :-1]
        edge[1:, :] |= (lab[1:, :] != lab[:-1, :]) & inside[1:, :] & inside[:-1, :]
        img[edge] = (255, 255, 255)
    win = s.window
    x, z, yaw = s.agent_xz_yaw
    half = round(view_m / win.resolution_m / 2)
    ar, ac = win.world_to_window_float(x, z)
    ci, cj = round(ar), round(ac)
    pad = np.full((nav.shape[0] + 2 * half, nav.shape[1] + 2 * half, 3), 25, np.uint8)
    pad[half : half + nav.shape[0], half : half + nav.shape[1]] = img
    crop = pad[ci : ci + 2 * half, cj : cj + 2 * half]
    scale = size_px / crop.shape[0]
    out = np.asarray(cv2.resize(crop, (size_px, size_px), interpolation=cv2.INTER_NEAREST), np.uint8)

    def px(wx: float, wz: float) -> tuple[int, int]:
        r, c = win.world_to_window_float(wx, wz)
        return (round((c - cj + half) * scale), round((r - ci + half) * scale))

    traj = [px(a, b) for a, b in s.trajectory_xz]
    for k in range(1, len(traj)):
        cv2.line(out, traj[k - 1], traj[k], time_colour(k / max(1, len(traj) - 1)), 2, cv2.LINE_AA)
    best = sorted(s.candidates, key=lambda c: -c[1])[:TOP_K]
    for (cx, cz), colour in zip((c[0] for c in best), TOP_COLOURS, strict=False):
        cv2.circle(out, px(cx, cz), 6, colour, -1, cv2.LINE_AA)
        cv2.circle(out, px(cx, cz), 6, (0, 0, 0), 1, cv2.LINE_AA)
    if s.waypoint_xz is not None:
        cv2.drawMarker(out, px(*s.waypoint_xz), (255, 255, 255), cv2.MARKER_CROSS, 14, 2)
    a = px(x, z)
    # the camera looks along -z at yaw 0 (Habitat); yaw turns left (counter-clockwise from above)
    tip = px(x - 0.6 * math.sin(yaw), z - 0.6 * math.cos(yaw))
    cv2.arrowedLine(out, a, tip, (0, 0, 0), 2, cv2.LINE_AA, tipLength=0.35)  # heading, black
    return out


def navi_row(s: NaviStep) -> list[U8]:
    """The four panels of one step (Fig. NAVI, left to right)."""
    rgb = panel(s.rgb, f"step {s.step}: {s.sub_instruction}")
    how = "" if s.planned else " (agent turned as told)"
    if s.descriptor_score is None:
        score = panel(np.zeros_like(s.rgb), "descriptor score: no target detected")
    else:
        score = panel(colourize(s.descriptor_score, s.valid, vmax=1.0), "descriptor score map (JET)")
    if s.value is None:
        value = panel(np.zeros_like(s.rgb), "fused value: no perception event this step")
    else:
        vmax = float(s.value[s.valid].max()) if s.valid.any() else 0.0
        value = panel(colourize(s.value, s.valid), f"fused semantic value map (JET, 0-{vmax:.2f})")
    state = panel(topdown_state(s), f"top-down: SLIC, top-5 centroids, trajectory{how}")
    return [rgb, score, value, state]


def navi_figure(steps: Sequence[NaviStep], path: Path) -> Path:
    """One row per captured step."""
    if not steps:
        raise FigureError("no captured steps to draw")
    return save_png(grid([navi_row(s) for s in steps]), path)


def perception_steps(trace: Path | None) -> list[int]:
    """Navigation steps of a thread with a perception event (a value fusion span in its trace)."""
    if trace is None or not trace.exists():
        return []
    from graph import tracing

    return sorted(
        {
            int(s.step)
            for s in tracing.read_jsonl(trace)
            if s.tool == "graph.value_fusion" and s.subgraph == "navigation" and s.step is not None
        }
    )


def pick_steps(wanted: Sequence[int], available: Sequence[int], last_step: int, slack: int = 5) -> list[int]:
    """For each wanted step, the first available (perception) step in ``[w, w + slack]``, else the
    wanted step itself; all clamped to the episode's last step."""
    out = []
    for w in wanted:
        near = [s for s in available if w <= s <= w + slack]
        out.append(min(near[0] if near else w, last_step))
    return sorted(set(out))


# ---- Fig. depth_examples ------------------------------------------------------------------------


def _scatter(
    pred: F32, gt: F32, mask: NDArray[np.bool_], size_px: int = PANEL_PX, max_points: int = 4000
) -> U8:
    """Predicted vs true depth: points, the y = x line and the delta < 1.25 band (dashed edges)."""
    img = np.full((size_px, size_px, 3), 255, np.uint8)
    p, g = pred[mask], gt[mask]
    top = max(float(np.percentile(g, 99)), float(np.percentile(p, 99)), 1e-3) * 1.05
    m0, m1 = 30, size_px - 10  # plot area margins

    def px(xv: float, yv: float) -> tuple[int, int]:
        return (round(m0 + (m1 - m0) * xv / top), round(m1 - (m1 - m0) * yv / top))

    band = np.array([px(0, 0), px(top, top / 1.25), px(top / 1.25, top)], np.int32)
    cv2.fillPoly(img, [band], (225, 240, 225))
    rng = np.random.default_rng(0)
    idx: NDArray[np.int64] = rng.choice(len(g), size=min(max_points, len(g)), replace=False)
    for i in idx.tolist():
        if g[i] <= top and p[i] <= top:  # the axes end at the 99th percentile (x 1.05)
            cv2.circle(img, px(float(g[i]), float(p[i])), 1, (40, 80, 200), -1)
    cv2.line(img, px(0, 0), px(top, top), (20, 20, 20), 1, cv2.LINE_AA)
    for k in range(0, 20, 2):  # dashed band edges
        a, b = k / 20 * top, (k + 1) / 20 * top
        cv2.line(img, px(a, a / 1.25), px(b, b / 1.25), (60, 140, 60), 1)
        cv2.line(img, px(a / 1.25, a), px(b / 1.25, b), (60, 140, 60), 1)
    cv2.rectangle(img, px(0, 0), px(top, top), (0, 0, 0), 1)
    cv2.putText(img, "true depth (m)", (m0 + 80, size_px - 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1)
    cv2.putText(img, f"{top:.1f}", (m1 - 24, m1 + 0), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 1)
    cv2.putText(img, "pred", (2, m0 + 10), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (0, 0, 0), 1)
    return img


@dataclass
class DepthExample:
    rgb: U8
    depth_m: F32  # simulator depth
    pred_m: F32  # emulated monocular depth times s0
    confidence: F32
    valid: NDArray[np.bool_]
    s0: float
    episode_id: int
    frame: int


def widest_depth_frame(depths: Sequence[F32]) -> int:
    """The frame whose valid simulator depth spans the widest range (5th to 95th percentile)."""
    spans = []
    for d in depths:
        ok = np.isfinite(d) & (d > 0)
        spans.append(float(np.percentile(d[ok], 95) - np.percentile(d[ok], 5)) if ok.sum() > 10 else -1.0)
    return int(np.argmax(spans))


def depth_example(
    split: str = "val_seen", episode_index: int = 0, frame: int | None = None, max_frames: int = 16
) -> DepthExample:
    """The emulated monocular depth of one rendered frame, scaled by its episode's s0 (``frame``
    None: the frame with the widest depth range among the first ``max_frames``)."""
    from evals.perception_eval import episode_s0, rendered_episodes, world_points
    from graph.config import AgentConfig
    from graph.perception.emulated_depth import EmulatedMonoDepth

    config = AgentConfig()
    eps = list(rendered_episodes(split, episode_index + 1, config, max_frames))  # type: ignore[arg-type]
    ep = eps[episode_index]
    model = EmulatedMonoDepth(config.backends.emulated_depth)
    model.reset(ep.episode_id)
    s0 = episode_s0(model, ep, config)
    if frame is None:
        frame = widest_depth_frame([f.depth_m for f in ep.frames])
    f = ep.frames[frame]
    depth, conf, valid = model.predict(f.depth_m, f.rgb, frame, world_points(f, config))
    scale = 1.0 if s0 is None else float(s0)
    ok = valid & np.isfinite(f.depth_m) & (f.depth_m > 0)
    return DepthExample(
        f.rgb,
        f.depth_m.astype(np.float32),
        (depth * scale).astype(np.float32),
        conf,
        ok,
        scale,
        ep.episode_id,
        frame,
    )


def depth_figure(ex: DepthExample, path: Path) -> Path:
    """RGB | simulator depth | emulated depth (x s0) | |error| | confidence | scatter."""
    top = float(np.percentile(ex.depth_m[ex.valid], 99)) if ex.valid.any() else 1.0
    err = np.abs(ex.pred_m - ex.depth_m)
    row = [
        panel(ex.rgb, f"RGB (episode {ex.episode_id}, frame {ex.frame})"),
        panel(colourize(ex.depth_m, ex.valid, vmax=top), f"simulator depth, 0-{top:.1f} m"),
        panel(colourize(ex.pred_m, ex.valid, vmax=top), f"emulated mono depth x s0={ex.s0:.2f}"),
        panel(colourize(err, ex.valid, vmax=max(top / 4, 1e-3)), f"|error|, 0-{top / 4:.2f} m"),
        panel(colourize(ex.confidence, ex.valid, vmax=1.0), "confidence, 0-1"),
        panel(_scatter(ex.pred_m, ex.depth_m, ex.valid), "pred vs true, y=x, delta<1.25 band"),
    ]
    return save_png(grid([row]), path)


# ---- trajectories -------------------------------------------------------------------------------


def topdown_px(house: HouseSpec, x: float, z: float, pixels_per_m: float) -> tuple[int, int]:
    """Pixel of world (x, z) on :func:`render_topdown`'s map of ``house`` (its margin and scale)."""
    x0, z0, _, _ = house.bounds_xz
    return (
        round((x - x0 + TOPDOWN_MARGIN_M) * pixels_per_m),
        round((z - z0 + TOPDOWN_MARGIN_M) * pixels_per_m),
    )


def run_colour(name: str) -> tuple[int, int, int]:
    """The trajectory colour of a run (black for runs of unknown agents)."""
    return next((c for prefix, c in RUN_COLOURS if name.startswith(prefix)), (0, 0, 0))


def trajectory_figure(
    episode: Episode | None,
    scene_id: str,
    paths: Mapping[str, Sequence[Sequence[float]]],
    path: Path,
    pixels_per_m: float = 56.0,
    houses_dir: Path | None = None,
) -> Path:
    """The house map with the reference path (red, green start, red goal; when the episode is
    known) and each agent's trajectory (one colour per agent, a legend in the corner). The house
    is the scene's spec file in ``houses_dir`` when there is one."""
    from evals.world.house import house_from_scene_id
    from evals.world.topdown import render_topdown

    house = house_from_scene_id(scene_id, houses_dir)
    ref = None if episode is None else np.asarray(episode.reference_path, np.float64)
    img = render_topdown(house, ref, pixels_per_m=pixels_per_m)
    legend = [(name, run_colour(name)) for name in paths]
    if ref is not None:
        legend.append(("reference path", (220, 30, 30)))
    for (_, colour), traj in zip(legend, paths.values(), strict=False):
        pts = np.array([topdown_px(house, float(p[0]), float(p[2]), pixels_per_m) for p in traj], np.int32)
        if len(pts):
            cv2.polylines(img, [pts], False, colour, 2, cv2.LINE_AA)
            cv2.circle(img, (int(pts[-1][0]), int(pts[-1][1])), 5, colour, -1)
            cv2.circle(img, (int(pts[-1][0]), int(pts[-1][1])), 5, (0, 0, 0), 1)
    strip = np.full((18 * len(legend) + 8, max(img.shape[1], 260), 3), 255, np.uint8)
    for k, (name, colour) in enumerate(legend):
        cv2.rectangle(strip, (8, 4 + 18 * k), (22, 16 + 18 * k), colour, -1)
        cv2.putText(strip, name, (28, 15 + 18 * k), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (0, 0, 0), 1, cv2.LINE_AA)
    canvas = np.full((img.shape[0] + strip.shape[0], strip.shape[1], 3), 255, np.uint8)
    canvas[: img.shape[0], : img.shape[1]] = img
    canvas[img.shape[0] :] = strip
    img = canvas
    return save_png(img, path)


# ---- all figures of a report --------------------------------------------------------------------


@dataclass(frozen=True)
class FigureOptions:
    """What the report's figures need: the report directory (figures go to ``out/figures``), the
    episodes when a run does not say (``--split/--houses/--per-house``), the steps of Fig. NAVI and
    how many episodes get a trajectory plot."""

    out: Path
    split: str = "val_unseen"
    houses: int = 2
    per_house: int = 3
    navi_steps: tuple[int, ...] = (20,)
    trajectory_episodes: int = 4


def _episodes_by_id(run: RunData | None, opts: FigureOptions) -> tuple[dict[int, Episode], Path | None]:
    """The episodes of a run and the directory of their scenes: from its ``run.json`` (written by
    ``lgvln eval nav``) or its graph threads' metadata when there is one, else the report's split
    (``--split/--houses/--per-house``)."""
    from evals.agent import RunSpec, load_run_episodes, run_houses_dir, spec_of_thread
    from graph.store import CheckpointStore

    spec = RunSpec(0, split=opts.split, houses=opts.houses, per_house=opts.per_house)
    ident = None if run is None else run.identity()
    db = None if run is None else run.db()
    thread = None if run is None else next((r.thread for r in run.records if r.thread), None)
    if ident is not None:
        spec = RunSpec(
            0,
            episodes=ident.get("episodes"),
            split=str(ident.get("run", {}).get("split", opts.split)),
            houses=int(ident.get("houses") or opts.houses),
            per_house=int(ident.get("per_house") or opts.per_house),
            episode_seed=int(ident.get("episode_seed") or 0),
        )
    elif db is not None and thread is not None:
        with CheckpointStore(db) as store:
            spec = spec_of_thread(store, thread)
    return {e.episode_id: e for e in load_run_episodes(spec)}, run_houses_dir(spec)


def navi_source(runs: Sequence[RunData], lg: RunData | None) -> tuple[RunData, EpisodeRecord] | None:
    """The episode Fig. NAVI shows: a successful episode of the mono graph run, else of another
    graph run with checkpoints (oracle, hybrid, an ablation), else the mono run's first episode."""
    graph_runs = [r for r in runs if r.run.agent == "lgvln" and r.db() is not None]
    ordered = [r for r in graph_runs if r is lg] + [r for r in graph_runs if r is not lg]
    for run in ordered:
        rec = next((x for x in run.records if x.thread and x.metrics.success > 0), None)
        if rec is not None:
            return run, rec
    for run in ordered:
        rec = next((x for x in run.records if x.thread), None)
        if rec is not None:
            return run, rec
    return None


def draw_report_figures(
    runs: Sequence[RunData], lg: RunData | None, opts: FigureOptions, log: Callable[[str], None]
) -> dict[str, Any]:
    """Fig. NAVI (when a graph run with checkpoints exists), a depth example and trajectory plots.
    Paths are relative to the report directory."""
    from evals.agent import trace_file

    fig_dir = opts.out / "figures"

    def rel(p: Path) -> str:
        return str(p.relative_to(opts.out))

    out: dict[str, Any] = {"navi": [], "depth": [], "trajectories": [], "notes": []}
    navi = navi_source(runs, lg)
    db = None if navi is None else navi[0].db()
    if navi is not None and db is not None:
        src, rec = navi
        if rec.thread is not None:
            last = max(0, len(rec.actions) - 1)
            steps = pick_steps(opts.navi_steps, perception_steps(trace_file(db, rec.thread)), last)
            log(f"Fig. NAVI: forking {rec.thread} of {src.name} at steps {steps} ...")
            name = f"navi_{src.name}_episode_{rec.episode_id}.png"
            try:
                captured = capture_steps(db, rec.thread, steps)
                out["navi"].append(rel(navi_figure(captured, fig_dir / name)))
            except FigureError as exc:
                out["notes"].append(f"Fig. NAVI not drawn: {exc}")
    else:
        out["notes"].append("Fig. NAVI needs a graph-agent run with checkpoints; none found")
    log("Fig. depth_examples ...")
    out["depth"].append(rel(depth_figure(depth_example(), fig_dir / "depth_example.png")))
    base = lg or (runs[0] if runs else None)
    if base is not None:
        episodes, houses_dir = _episodes_by_id(base, opts)
        for rec in base.records[: opts.trajectory_episodes]:
            paths = {
                r.name: next(x.trajectory for x in r.records if x.episode_id == rec.episode_id)
                for r in runs
                if rec.episode_id in r.episode_ids and r.run.variant == "default"
            }
            ep = episodes.get(rec.episode_id)
            if ep is not None and ep.scene_id != rec.scene_id:
                ep = None
            if ep is None:
                out["notes"].append(
                    f"episode {rec.episode_id}: reference path unknown (not in the episode set)"
                )
            f = trajectory_figure(
                ep,
                rec.scene_id,
                paths,
                fig_dir / f"trajectory_episode_{rec.episode_id}.png",
                houses_dir=houses_dir,
            )
            out["trajectories"].append(rel(f))
    return out
