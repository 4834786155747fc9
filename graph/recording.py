"""Rerun recordings of an episode (``--rerun FILE.rrd``), viewable offline with the rerun viewer.

Per decision step: the RGB frame, depth, the world point cloud of the frame, the camera pose,
map layers of the local window (traversable, occupied, value), the SLIC regions, the candidate
waypoints, the chosen waypoint and the trajectory so far.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

import rust_tools

MAX_POINTS = 8000


class RerunRecorder:
    """Writes one ``.rrd`` file; ``log_step`` is called by the navigation subgraph after planning."""

    def __init__(self, path: str | Path, application_id: str = "lgvln") -> None:
        import rerun as rr

        self.rr = rr
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.stream = rr.RecordingStream(application_id)
        self.stream.save(str(self.path))
        self.trajectory: list[list[float]] = []

    def log_step(
        self, step: int, fp: Any, plan: rust_tools.PlanOutcome | None, window: Any, height_m: float
    ) -> None:
        rr, s = self.rr, self.stream
        rr.set_time("step", sequence=step, recording=s)
        obs, frame, T = fp.obs, fp.frame, fp.T_cam_to_world
        rr.log("camera/rgb", rr.Image(obs.rgb), recording=s)
        rr.log("camera/depth", rr.DepthImage(np.nan_to_num(frame.depth), meter=1.0), recording=s)
        pts = fp.points_world[fp.select]
        if len(pts) > MAX_POINTS:
            pts = pts[:: len(pts) // MAX_POINTS + 1]
        colours = obs.rgb[fp.select][: len(pts)] if len(pts) == int(fp.select.sum()) else None
        rr.log("world/points", rr.Points3D(pts, colors=colours, radii=0.01), recording=s)
        rr.log("world/camera", rr.Transform3D(translation=T.translation, mat3x3=T.rotation), recording=s)
        t = T.translation
        self.trajectory.append([float(t[0]), float(t[1]) - height_m, float(t[2])])
        rr.log("world/trajectory", rr.LineStrips3D([self.trajectory], radii=0.02), recording=s)
        if window is not None:
            layers = np.zeros((*window.navigable.shape, 3), np.uint8)
            layers[window.navigable] = (40, 160, 40)
            layers[window.occupied] = (200, 40, 40)
            rr.log("map/layers", rr.Image(layers), recording=s)
            rr.log(
                "map/value",
                rr.Image((np.clip(np.nan_to_num(window.value), 0, 1) * 255).astype(np.uint8)),
                recording=s,
            )
        if plan is not None:
            if plan.labels is not None:
                rr.log("map/slic", rr.SegmentationImage(plan.labels + 1), recording=s)
            cands = [[c[0][0], 0.05, c[0][1]] for c in plan.candidates]
            if cands:
                rr.log("world/candidates", rr.Points3D(cands, radii=0.08), recording=s)
            wp = plan.selection.xz
            if wp is not None:
                rr.log(
                    "world/waypoint",
                    rr.Points3D([[wp[0], 0.1, wp[1]]], radii=0.15, colors=[[255, 200, 0]]),
                    recording=s,
                )

    def close(self) -> None:
        """Flushes everything to the file and closes it."""
        self.stream.flush()
        self.stream.disconnect()
