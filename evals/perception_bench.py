"""``lgvln bench perception``: time per call of every perception backend available (Table runtime).

Each of our components runs beside a reference implementation of the same job on the same input,
in this process, and the ratio is printed (reference time / ours, > 1 means ours is faster):

- embedded descriptor (rust_tools.dense_descriptor, stride 2) vs scikit-image's dense DAISY
  descriptor on the same stride-2 grid;
- ground-plane fit (rust_tools.fit_ground_plane) vs Open3D's RANSAC ``segment_plane``;
- Sim(3) registration (rust_tools.ransac_sim3) vs Open3D's correspondence RANSAC with scaling;
- label grounding with its embedding cache vs encoding with sentence-transformers on every call;
- the emulated monocular depth and the oracle detection have no outside equivalent: their time is
  printed next to the paper's runtime of the model they stand in for (VGGT 178 ms, Grounding DINO +
  SAM 2 602 ms, on an RTX 5090), which is context, not a same-process reference.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import cv2
import numpy as np

import rust_tools
from evals.perception_eval import rendered_episodes
from graph.config import AgentConfig
from graph.env import Observation
from graph.perception.camera import backproject
from graph.perception.descriptor import EmbeddedDescriptor
from graph.perception.emulated_depth import EmulatedMonoDepth
from graph.perception.grounding import LabelGrounder, default_embedder
from graph.perception.oracle import OracleSemantics

PAPER_MS = {"VGGT": 178.0, "CleanDIFT": 179.0, "Grounding DINO + SAM 2": 602.0, "BLIP-2 ITM": 62.0}


def _time_ms(fn: Callable[[], object], repeat: int) -> float:
    fn()  # warm-up
    best = float("inf")
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(repeat):
            fn()
        best = min(best, (time.perf_counter() - t0) * 1e3 / repeat)
    return best


def run_perception_bench(repeat: int = 10, seed: int = 0) -> dict[str, Any]:
    # load torch / transformers before Open3D and the renderer's GL libraries: the reverse import
    # order crashes triton's import in this environment
    embedder = default_embedder()
    import open3d as o3d

    config = AgentConfig()
    ep = next(rendered_episodes("val_seen", 1, config, max_frames=20, seed=seed))
    f0, f1 = ep.frames[12], ep.frames[13]
    out: dict[str, Any] = {}

    desc = EmbeddedDescriptor(config.backends.descriptor_stride, config.backends.descriptor_radius)
    ours = _time_ms(lambda: desc.describe(f0.rgb), repeat)
    from skimage.feature import daisy

    gray = cv2.cvtColor(f0.rgb, cv2.COLOR_RGB2GRAY).astype(np.float64) / 255.0
    ref = _time_ms(lambda: daisy(gray, step=2, radius=8, rings=2, histograms=6, orientations=8), 1)  # type: ignore[no-untyped-call]
    out["descriptor_ms"] = ours
    out["descriptor_ref_skimage_daisy_ms"] = ref
    out["descriptor_ratio"] = ref / ours
    out["descriptor_paper_cleandift_ms"] = PAPER_MS["CleanDIFT"]

    model = EmulatedMonoDepth(config.backends.emulated_depth, 1)
    out["emulated_depth_ms"] = _time_ms(lambda: model.predict(f0.depth_m, f0.rgb, 0), repeat)
    out["emulated_depth_paper_vggt_ms"] = PAPER_MS["VGGT"]

    depth, conf, valid = model.predict(f0.depth_m, f0.rgb, 0)
    pts = backproject(depth, valid, config.camera.hfov_deg)
    ground = pts[112:][valid[112:]].astype(np.float64)
    w = conf[112:][valid[112:]].astype(np.float64)
    out["ground_plane_ms"] = _time_ms(lambda: rust_tools.fit_ground_plane(ground, w), repeat)
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(ground))
    thr = 0.02 * float(np.median(np.linalg.norm(ground, axis=1)))
    out["ground_plane_ref_open3d_ms"] = _time_ms(lambda: pcd.segment_plane(thr, 3, 1000), repeat)
    out["ground_plane_ratio"] = out["ground_plane_ref_open3d_ms"] / out["ground_plane_ms"]

    rng = np.random.default_rng(seed)
    src = rng.uniform(-3, 3, (500, 3))
    truth = rust_tools.Sim3(1.05, [0.0, 0.259, 0.0, 0.966], [0.1, 0.0, -0.25])
    dst = truth.apply(src) + rng.normal(0, 0.02, src.shape)
    dst[:150] += rng.normal(0, 1.0, (150, 3))
    out["sim3_ransac_ms"] = _time_ms(lambda: rust_tools.ransac_sim3(src, dst, min_inliers=30), repeat)
    reg = o3d.pipelines.registration
    ps = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(src))
    pd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(dst))
    corr = o3d.utility.Vector2iVector(np.stack([np.arange(500), np.arange(500)], 1).astype(np.int32))
    est = reg.TransformationEstimationPointToPoint(with_scaling=True)
    crit = reg.RANSACConvergenceCriteria(10000, 0.999)
    out["sim3_ransac_ref_open3d_ms"] = _time_ms(
        lambda: reg.registration_ransac_based_on_correspondence(ps, pd, corr, 0.1, est, 3, [], crit), repeat
    )
    out["sim3_ransac_ratio"] = out["sim3_ransac_ref_open3d_ms"] / out["sim3_ransac_ms"]

    grounder = LabelGrounder(embedder)
    labels = ["sofa", "chair", "table", "bed", "lamp", "plant", "tv", "cabinet"]
    out["grounding_ms"] = _time_ms(lambda: grounder.scores("the grey couch", labels), repeat)
    st = embedder._model
    out["grounding_ref_uncached_ms"] = _time_ms(
        lambda: st.encode(["the grey couch", *labels], normalize_embeddings=True), max(1, repeat // 5)
    )
    out["grounding_ratio"] = out["grounding_ref_uncached_ms"] / out["grounding_ms"]

    with_sem = _semantic_observation(ep, config)
    if with_sem is not None:
        sem = OracleSemantics(grounder, config.perception.detection_threshold)
        out["oracle_detect_ms"] = _time_ms(lambda: sem.detect(with_sem, ["the couch", "a lamp"]), repeat)
        out["oracle_detect_paper_gdino_sam2_ms"] = PAPER_MS["Grounding DINO + SAM 2"]
        out["oracle_relevance_ms"] = _time_ms(lambda: sem.relevance(with_sem, "the kitchen"), repeat)
        out["oracle_relevance_paper_blip2_ms"] = PAPER_MS["BLIP-2 ITM"]
    out["model_adapters"] = "not benchmarked: no local weights configured (BackendsConfig.*_dir)"
    _ = f1
    return out


def _semantic_observation(ep: Any, config: AgentConfig) -> Observation | None:
    from evals.world.house import house_from_scene_id
    from evals.world.render import HouseRenderer

    cam = config.camera
    house = house_from_scene_id(ep.scene_id)
    with HouseRenderer(house, cam.width_px, cam.height_px, cam.hfov_deg, cam.height_m) as r:
        T = ep.frames[12].T_cam_to_world
        yaw = float(np.arctan2(T[0, 2], T[2, 2]))
        frame = r.render((T[0, 3], 0.0, T[2, 3]), yaw, depth=True, semantic=True)
        if frame.semantic is None:
            return None
        instances = {i.id: {"category": i.category, "room": i.room_name} for i in r.instances}
    ids = frame.semantic.astype(np.int32) - 0
    ids[ids == 0] = -1
    return Observation(rgb=frame.rgb, depth_m=frame.depth, instance_ids=ids, instances=instances)
