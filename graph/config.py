"""One typed configuration object with the paper's defaults.

Every default cites the hyperparameter table (``tab:hyperparams``) or the equation it belongs to.
Values the paper leaves open are marked "not in the paper" with the reason for our choice.
Nodes read this object from the runtime context; they hold no magic numbers.
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError

if TYPE_CHECKING:
    from rust_tools import MapParams, PlanParams


class _Section(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class CameraConfig(_Section):
    """R2R-CE sensor settings (paper §Experimental Setup)."""

    width_px: int = Field(224, gt=0, description="RGB width, R2R-CE")
    height_px: int = Field(224, gt=0, description="RGB height, R2R-CE")
    hfov_deg: float = Field(90.0, gt=0.0, lt=180.0, description="horizontal field of view, R2R-CE")
    height_m: float = Field(
        1.25, gt=0.0, description="camera height above the floor h_cam (eq. height_scale)"
    )


class ActionConfig(_Section):
    """Discrete VLN-CE actions (paper §Experimental Setup)."""

    forward_m: float = Field(0.25, gt=0.0, description="FORWARD step")
    turn_deg: float = Field(30.0, gt=0.0, description="TURN_LEFT / TURN_RIGHT angle")
    max_actions: int = Field(150, gt=0, description="action budget after the initial scan")
    agent_radius_m: float = Field(0.1, gt=0.0, description="agent cylinder radius, R2R-CE")
    success_distance_m: float = Field(3.0, gt=0.0, description="success radius, R2R-CE")

    def budget_spent(self, steps_taken: int) -> bool:
        """No action is left. The episode then ends without STOP: as in VLN-CE, success needs a
        STOP the agent chose within its ``max_actions`` actions, so running out of budget near the
        goal is not a success (oracle success still counts it)."""
        return steps_taken >= self.max_actions


class RegistrationConfig(_Section):
    """Geometric reconstruction and registration (tab:hyperparams, Appendix slam_details)."""

    tau_sem: float = Field(
        0.65, gt=0.0, le=1.0, description="descriptor cosine threshold (eq. app_semantic_filtering)"
    )
    tau_geo: float = Field(
        0.10, ge=0.0, description="geometric confidence threshold (eq. app_semantic_filtering)"
    )
    confidence_percentile: float = Field(
        25.0, ge=0.0, lt=100.0, description="lowest-confidence share removed"
    )
    ransac_inlier_m: float = Field(0.10, gt=0.0, description="RANSAC inlier threshold")
    init_headings: int = Field(
        12, gt=0, description="T_init, headings of the initial scan (eq. initial_scale_app)"
    )
    min_valid_scale_frames: int = Field(
        3, gt=0, description="reliable scale estimates needed (Appendix slam_details)"
    )
    # not in the paper: bounds chosen so one step cannot change scale by more than ~10 %
    eps_scale: float = Field(
        0.10, gt=0.0, description="|log s| bound (eq. app_scale_constraint); not in the paper"
    )
    min_inliers: int = Field(30, gt=3, description="N_min^inlier; not in the paper")
    min_ground_inliers: int = Field(200, gt=3, description="N_min^gnd; not in the paper")
    ground_normal_max_deg: float = Field(
        15.0, gt=0.0, description="max tilt of the ground normal; not in the paper"
    )
    scale_min: float = Field(
        0.05, gt=0.0, description="s_min of the admissible scale interval; not in the paper"
    )
    scale_max: float = Field(
        20.0, gt=0.0, description="s_max of the admissible scale interval; not in the paper"
    )
    # not in the paper: the commanded action (a 30 deg turn, a 0.25 m step) as a motion prior that
    # pre-filters correspondences and validates the registered motion (graph.perception.registration)
    prior_rotation_gate_deg: float = Field(
        8.0,
        gt=0.0,
        description="registered rotation accepted within this of the commanded one; not in the paper",
    )
    prior_translation_gate_m: float = Field(
        0.15,
        gt=0.0,
        description="registered displacement accepted within this of the commanded one; not in the paper",
    )
    planar_motion: bool = Field(
        True,
        description="registered poses keep a level camera at the start height (one floor, camera mounted "
        "level as in VLN-CE); False for multi-floor scenes; not in the paper",
    )
    prior_step_ratio_max: float = Field(
        3.0,
        gt=1.0,
        description="registered step length accepted within [1/r, r] of the commanded one (the working "
        "unit is only as metric as s0); not in the paper",
    )
    prior_match_gate_m: float = Field(
        0.40,
        gt=0.0,
        description="candidate matches farther than this (plus 15 % of their depth) from where the commanded "
        "motion puts them are dropped before RANSAC; not in the paper",
    )
    # not in the paper: the registered and the commanded motion of a frame are combined by their
    # uncertainty (graph.perception.registration.fuse_planar); registration sigmas measured on
    # val_seen (issue 14) on expert paths (forward steps 0.16 deg / 0.013 m rms, 30 deg turns
    # 1.0 deg / 0.05 m rms) and on the agent's own (steps 0.24 deg, turns 1.6 deg rms, means +0.07
    # and -0.17 deg, in some episodes 0.3-0.5 deg per step of one sign: a bias a chain of 100 steps
    # turns into degrees). VLN-CE's actuation is noiseless (a turn is
    # exactly 30 deg, a step that did not collide exactly 0.25 m straight on): the command sigmas
    # are a tenth of a degree and a centimetre; a real base's actuation noise would go here
    registration_rotation_sigma_deg: float = Field(
        0.25, gt=0.0, description="heading std of a registered step; not in the paper"
    )
    registration_rotation_sigma_turn_deg: float = Field(
        1.35, ge=0.0, description="added to it for a registered 30 deg turn (in proportion); not in the paper"
    )
    registration_translation_sigma_m: float = Field(
        0.015, gt=0.0, description="displacement std of a registered step; not in the paper"
    )
    registration_translation_sigma_turn_m: float = Field(
        0.035,
        ge=0.0,
        description="added to it for a registered 30 deg turn (in proportion); not in the paper",
    )
    command_rotation_sigma_deg: float = Field(
        0.1, gt=0.0, description="heading std of one commanded action (actuation model); not in the paper"
    )
    command_translation_sigma_m: float = Field(
        0.01,
        gt=0.0,
        description="displacement std of one commanded action (actuation model); not in the paper",
    )
    # not in the paper: the ground plane of every frame as a measurement of the pose chain's scale
    # (graph.perception.registration.fuse_log_scale), a Kalman filter on log s
    ground_scale_sigma: float = Field(
        0.05, gt=0.0, description="log-scale std of one frame's ground-plane scale; not in the paper"
    )
    chain_scale_sigma: float = Field(
        0.02, gt=0.0, description="log-scale std added by one registration; not in the paper"
    )
    frame_scale_sigma: float = Field(
        0.10,
        gt=0.0,
        description="log-scale std added by a frame that did not register (its depth's own scale); ours",
    )
    scale_gate_sigmas: float = Field(
        3.0,
        gt=0.0,
        description="a ground scale farther than this many stds from the chain's is not the floor",
    )
    ground_below_share_max: float = Field(
        0.10,
        ge=0.0,
        le=1.0,
        description="a plane with more of the lower rows' points 10 % below it is a furniture top; ours",
    )


class PerceptionConfig(_Section):
    """Semantic perception and constraint evaluation (tab:hyperparams)."""

    detection_threshold: float = Field(0.25, ge=0.0, le=1.0, description="Grounding DINO threshold")
    r_obj_m: float = Field(2.0, gt=0.0, description="effective object range r_obj")
    k_obj: int = Field(5, gt=0, description="object temporal support K_obj")
    kappa_in: int = Field(3, gt=0, description="region debounce for entry")
    kappa_out: int = Field(3, gt=0, description="region debounce for exit")
    tau_p_m: float = Field(0.30, gt=0.0, description="semantic translation trigger tau_p")
    tau_psi_deg: float = Field(30.0, gt=0.0, description="semantic rotation trigger tau_psi")
    forward_boundary_deg: float = Field(
        15.0, gt=0.0, description="forward-motion angular boundary (eq. motion_angle_app)"
    )
    backward_boundary_deg: float = Field(120.0, gt=0.0, description="backward-motion angular boundary")
    beta_a: float = Field(
        1.0, ge=0.0, description="weight of the descriptor source (eq. semantic_evidence_fusion)"
    )
    beta_b: float = Field(
        1.0, ge=0.0, description="weight of the image-text source (eq. semantic_evidence_fusion)"
    )
    region_positive_p: float = Field(
        0.5, gt=0.0, lt=1.0, description="region answer counted as positive above this; not in the paper"
    )
    motion_window_steps: int = Field(
        4, gt=0, description="tau of eq. motion_angle_app (steps); not in the paper"
    )
    eps_disp_m: float = Field(0.5, gt=0.0, description="eps_disp of eq. motion_angle_app; not in the paper")
    move_away_m: float = Field(1.0, gt=0.0, description="distance gain that counts as moving away; ours")
    free_travel_m: float = Field(1.0, gt=0.0, description="travel completing a constraint-free step; ours")
    value_max_range_m: float = Field(
        6.0, gt=0.0, description="observation confidence reaches 0 at this range; not in the paper"
    )
    value_patch_px: int = Field(
        32, gt=0, description="local region size of image-text scoring (Appendix value_details); ours"
    )
    # not in the paper
    delta_x: float = Field(
        0.05, ge=0.0, description="minimum value range of a relevance map; not in the paper"
    )
    eta: float = Field(
        0.7, ge=0.0, le=1.0, description="history weight (eq. image_value_temporal); not in the paper"
    )
    near_m: float = Field(
        1.5, gt=0.0, description="qualifier 'near / by / next to': the two objects this close; ours"
    )
    room_m: float = Field(
        4.0, gt=0.0, description="qualifier 'with' (the room holds it): this close, about a room; ours"
    )


class EmulatedDepthConfig(_Section):
    """Error model of the emulated monocular depth (graph.perception.emulated_depth); not in the paper.

    Calibrated against the paper's Tables depth_metrics and depth_metrics_decomp (see ``lgvln eval
    depth``); it is a documented error model, not a learned one. The scale terms (drift and spikes)
    were re-fitted on 12 generated train-split episodes (720 frames) after the houses changed
    (issue 13): with the earlier values (0.25, 0.99, 0.05, 0.8, 0.4) AbsRel_s0 had fallen to median
    0.140 / mean 0.240 against the paper's 0.264 / 0.587; with these it is 0.266 / 0.558 (std 1.13
    vs 1.05, quartiles 0.118 / 0.564 vs 0.132 / 0.475). The structure terms were left alone
    (AbsRel_med median 0.035 vs 0.032).
    """

    episode_scale_min: float = Field(
        0.5, gt=0.0, description="log-uniform range of the unknown episode scale"
    )
    episode_scale_max: float = Field(
        2.0, gt=0.0, description="log-uniform range of the unknown episode scale"
    )
    drift_sigma: float = Field(0.37, ge=0.0, description="stationary std of the per-frame log-scale drift")
    drift_rho: float = Field(
        0.975, ge=0.0, lt=1.0, description="AR(1) coefficient of the log-scale drift per frame"
    )
    spike_prob: float = Field(0.07, ge=0.0, le=1.0, description="share of frames with a severe scale error")
    spike_log_mean: float = Field(1.2, description="mean log-scale jump of a severe frame")
    spike_log_std: float = Field(0.6, ge=0.0, description="std of that jump")
    smoothing_px: float = Field(1.5, ge=0.0, description="Gaussian smoothing across depth edges, pixels")
    lowfreq_sigma: float = Field(0.03, ge=0.0, description="std of the smooth log-depth error field")
    lowfreq_cells: int = Field(4, gt=0, description="grid cells per side of that field")
    power_sigma: float = Field(0.04, ge=0.0, description="std of the per-frame depth exponent error")
    structure_rho: float = Field(
        0.99, ge=0.0, lt=1.0, description="AR(1) coefficient over frames of the structure errors"
    )
    noise_sigma: float = Field(0.005, ge=0.0, description="per-pixel multiplicative noise std")
    conf_edge_rel: float = Field(
        0.03,
        gt=0.0,
        description="relative excess of the predicted inverse depth's gradient over its 7x7 minimum halving "
        "confidence",
    )
    conf_far_rel: float = Field(
        4.0, gt=0.0, description="range, in medians of the frame's predicted depth, halving confidence"
    )
    conf_image_weight: float = Field(0.2, ge=0.0, le=1.0, description="confidence drop on strong image edges")
    conf_noise_sigma: float = Field(
        0.25, ge=0.0, description="log-std of the smooth, per-frame miscalibration of the confidence"
    )


class BackendsConfig(_Section):
    """Which perception backends run (graph/README.md §5) and where real model weights live; not in
    the paper."""

    profile: Literal["oracle", "hybrid", "mono", "models"] = Field(
        "mono", description="perception profile (graph/README.md §5)"
    )
    emulated_depth: EmulatedDepthConfig = Field(default_factory=EmulatedDepthConfig)
    descriptor_stride: int = Field(2, gt=0, description="grid step of the embedded descriptor, pixels")
    descriptor_radius: int = Field(4, gt=0, description="fine-window half-size of the embedded descriptor")
    ground_rows_from: float = Field(
        0.55, ge=0.0, lt=1.0, description="ground candidates: image rows below this fraction (level camera)"
    )
    max_correspondences: int = Field(1500, gt=10, description="candidate matches per frame pair")
    min_instance_px: int = Field(
        30, gt=0, description="smallest instance (oracle label or SAM 2 mask) reported as a detection, pixels"
    )
    # the models profile (graph.perception.models): local weight directories, nothing is downloaded
    device: str = Field(
        "cpu",
        pattern=r"^(cpu|auto|cuda(:[0-9]+)?)$",
        description="torch device of the model adapters: cpu, cuda, cuda:N or auto (cuda when available)",
    )
    vggt_dir: str | None = Field(
        None, description="VGGT checkpoint directory (config.json + model.safetensors, or model.pt)"
    )
    cleandift_dir: str | None = Field(
        None,
        description="SD-2.1 layout (diffusers) directory: the CleanDIFT UNet in unet/, the VAE in vae/",
    )
    grounding_dino_dir: str | None = Field(
        None, description="Grounding DINO model + processor directory (transformers save_pretrained layout)"
    )
    sam2_dir: str | None = Field(None, description="SAM 2 model + processor directory (transformers)")
    blip2_dir: str | None = Field(
        None,
        description="BLIP-2 image-text matching model + processor directory (Blip2ForImageTextRetrieval)",
    )
    blip2_vqa_dir: str | None = Field(
        None,
        description="optional BLIP-2 generative model + processor directory for the region question "
        "(Blip2ForConditionalGeneration); without it region answers come from image-text matching",
    )
    model_batch_size: int = Field(16, gt=0, description="largest batch of one model forward pass; ours")
    vggt_width_px: int = Field(518, gt=13, description="VGGT input width (its training resolution); ours")
    cleandift_image_px: int = Field(
        768, gt=0, description="longer side of the CleanDIFT input (SD-2.1 native resolution); ours"
    )
    cleandift_up_blocks: tuple[int, ...] = Field(
        (1,),
        min_length=1,
        description="UNet up-blocks whose outputs are the CleanDIFT features (DIFT's tap); ours",
    )
    cleandift_timestep: int = Field(
        0, ge=0, description="UNet timestep of the noise-free CleanDIFT pass; ours"
    )
    cleandift_stride: int = Field(
        4, gt=0, description="grid step of the CleanDIFT descriptor map at image resolution, pixels; ours"
    )
    detection_nms_iou: float = Field(
        0.5, gt=0.0, le=1.0, description="IoU above which same-phrase Grounding DINO boxes are merged; ours"
    )
    max_detections: int = Field(20, gt=0, description="most boxes per frame handed to SAM 2; ours")
    itm_tile_px: int = Field(
        96,
        gt=0,
        description="side of the context crop BLIP-2 ITM scores around each local region "
        "(perception.value_patch_px grid); ours",
    )
    region_question: str = Field(
        "Question: is this photo taken inside a {region}? Answer:",
        description="BLIP-2 VQA wording of the region question; P('yes') is the answer; ours",
    )
    region_caption: str = Field(
        "a photo taken inside a {region}",
        description="caption BLIP-2 ITM matches when no VQA model is configured; ours",
    )


class MappingConfig(_Section):
    """Mapping and navigation (tab:hyperparams, Appendix map_planning_details)."""

    resolution_m: float = Field(0.05, gt=0.0, description="map resolution")
    d_wp_m: float = Field(0.25, gt=0.0, description="waypoint arrival threshold d_wp")
    d_safe_m: float = Field(0.25, gt=0.0, description="safe-traversal margin d_safe (eq. feasible_region)")
    final_target_m: float = Field(3.0, gt=0.0, description="final-target distance threshold before STOP")
    d_cyc_pos_m: float = Field(0.50, gt=0.0, description="cycle pose threshold d_cyc,pos")
    d_cyc_wp_m: float = Field(0.30, gt=0.0, description="cycle waypoint threshold d_cyc,wp")
    delta_psi_deg: float = Field(25.0, gt=0.0, description="yaw-oscillation threshold delta_psi")
    r_max: int = Field(3, gt=0, description="maximum recovery attempts R_max")
    # not in the paper
    local_window_cells: int = Field(
        480, gt=0, description="local window side (24 m at 0.05 m); not in the paper"
    )
    lambda_occ: float = Field(
        0.98, gt=0.0, le=1.0, description="occupancy decay (eq. log_odds_update); not in the paper"
    )
    slic_lambda1: float = Field(
        20.0, ge=0.0, description="value weight (eq. semantic_slic_app); not in the paper"
    )
    slic_lambda2: float = Field(
        10.0, ge=0.0, description="feature weight (eq. semantic_slic_app); not in the paper"
    )
    a_min_cells: int = Field(40, gt=0, description="A_min, smallest SLIC component; not in the paper")
    tile_cells: int = Field(64, gt=0, description="side of a global-map tile, cells; not in the paper")
    ground_tolerance_m: float = Field(
        0.10, ge=0.0, description="|y - floor| of ground-supported points; not in the paper"
    )
    obstacle_min_m: float = Field(
        0.15, gt=0.0, description="lowest height above the floor of an obstacle point; not in the paper"
    )
    obstacle_max_m: float = Field(
        1.60, gt=0.0, description="top of the obstacle band above the floor; not in the paper"
    )
    occ_hit_logodds: float = Field(
        0.85, gt=0.0, description="l_obs of an obstacle hit (eq. log_odds_update); not in the paper"
    )
    occ_threshold_logodds: float = Field(
        0.5,
        ge=0.0,
        description="a cell is occupied when its log-odds exceed this (the logistic transform of eq. "
        "log_odds_update above sigmoid(0.5) = 0.62): one confident hit (0.85) blocks, a weak one or a "
        "hit that free-space rays crossed twice does not; ours. At 0 (any evidence blocks) on 30 "
        "val_seen episodes mono SR was 26.7 % against 36.7 % (+10.0 [-6.7, +26.7]), phantom "
        "obstacles 12.1 % of occupied cells against 11.0 %; oracle 17/30 against 18/30 (3 gained, 2 lost)",
    )
    occ_miss_logodds: float = Field(
        0.4,
        ge=0.0,
        description="log-odds removed from a cell a ray crossed towards a farther hit (free-space evidence, "
        "rust_tools GlobalMap.integrate_pixels); ours: the paper keeps free space in traversability only",
    )
    occ_free_clamp: float = Field(
        2.0, gt=0.0, description="free-space log-odds saturate at -occ_free_clamp; ours"
    )
    free_margin_rel: float = Field(
        0.1,
        ge=0.0,
        lt=1.0,
        description="a ray clears up to (1 - free_margin_rel) of its range minus a cell (depth error); ours",
    )
    range_sigma_rel: float = Field(
        0.0,
        ge=0.0,
        le=0.3,
        description="relative standard deviation of predicted (scale-free) depth's range error after "
        "registration, sigma(r) = range_sigma_rel * r: each obstacle hit is evidence against a surface "
        "along its ray from 1.32 to 3 sigma on both sides (where the log-likelihood ratio of a normal "
        "range error against a uniform one over +-3 sigma is negative); a frame keeps its rays' largest "
        "share per cell (one correlated observation) and never clears its own hits (rust_tools "
        "GlobalMap.integrate_pixels); metric depth (oracle) is never spread. The paper is silent on l_obs "
        "(eq. log_odds_update); ours. Off by default (0 is main's model exactly): at 0.07 on the first "
        "val_seen mono episodes the walls became thin (occupied cells halved, lost free floor 8.6 -> 5.7 % "
        "on 9) but SR fell (5 of 15 lost, none gained), as it did with a positive band within 1.32 sigma, "
        "which thickened walls (issue 14 notes)",
    )
    fuse_dead_reckoned: bool = Field(
        True,
        description="fuse a frame our registration rejected (about half of the mono frames fail its "
        "per-step scale bound eps_scale) at the pose of the commanded motion once its own floor has "
        "checked its depth scale (graph.nodes.frames.floor_rescale), as hybrid frames are; the paper "
        "skips map fusion for them (Appendix slam_details); ours. On 30 val_seen mono episodes: frames "
        "fused 55 % -> 88 %, SR 36.7 -> 40.0 % (+3.3 [-10.0, +16.7]), phantom obstacles 11.3 -> 9.2 % "
        "of occupied cells, lost free floor 8.4 -> 7.8 %; oracle and hybrid never use it",
    )
    free_max_height_m: float = Field(
        0.6,
        ge=0.0,
        description="a ray clears a cell only where it runs at most this high above the floor (below a "
        "solid object's top it would have hit it; a ray over a bed proves nothing); ours",
    )
    depth_jump_rel: float | None = Field(
        None,
        gt=0.0,
        description="pixels whose inverse-depth gradient exceeds its 7x7 minimum by this share of the "
        "inverse depth sit on a depth discontinuity (mixed, flying depths) and are not fused; ours. "
        "Off (None) by default: at 0.06 it cut oracle SR on 6 val_seen episodes from 5/6 to 4/6 "
        "(NE 1.96 -> 3.87 m) and its gain for predicted depth is unmeasured",
    )
    blind_zone_m: float = Field(
        1.3,
        ge=0.0,
        description="floor under the camera it cannot see (h_cam / tan(vfov/2)) taken as traversable around "
        "the agent unless observed occupied; ours",
    )
    blocked_motion_logodds: float = Field(
        2.0, gt=0.0, description="occupancy evidence of a forward command that did not move; not in the paper"
    )
    blocked_motion_near_m: float = Field(
        0.1, ge=0.0, description="the blocked-motion strip starts this far ahead of the agent; ours"
    )
    blocked_motion_far_m: float = Field(
        0.35, gt=0.0, description="the blocked-motion strip ends this far ahead of the agent; ours"
    )
    blocked_motion_half_width_m: float = Field(
        0.1, gt=0.0, description="half-width of the blocked-motion strip; ours"
    )
    semantic_attenuation: float = Field(
        0.5, ge=0.0, le=1.0, description="semantic decay on a new sub-instruction; not in the paper"
    )
    slic_step_cells: int = Field(20, gt=0, description="SLIC grid step S, cells (1 m); not in the paper")
    slic_iterations: int = Field(
        4, gt=0, le=100, description="SLIC assignment/update rounds (rust_tools caps them); not in the paper"
    )
    hysteresis_margin: float = Field(
        0.05, ge=0.0, description="keep the old waypoint while J_old >= J_best - margin; not in the paper"
    )
    snap_radius_m: float = Field(
        0.5, ge=0.0, description="region seed may move this far off an unsafe agent cell; not in the paper"
    )
    planning_horizon_m: float = Field(
        1.0, gt=0.0, description="length of the descent path to the short-term goal; not in the paper"
    )
    turn_tolerance_deg: float = Field(
        20.0,
        gt=0.0,
        description="controller heading tolerance for FORWARD: more than half a turn, so that of the two "
        "headings either side of a goal one is within it even when the short-term goal shifts a few "
        "degrees as the map grows (at exactly half a turn the agent turned left, right, left... in place "
        "until the budget ended); not in the paper",
    )

    def plan_params(self) -> PlanParams:
        """This section's ``rust_tools.PlanParams``, the one parameter object of ``plan_step`` and
        ``GlobalMap.plan`` (the agent and the benchmarks alike, so a setting cannot be forgotten at
        one call site); built once per configuration."""
        return _plan_params(self)

    def map_params(self, feature_dim: int = 0) -> MapParams:
        """This section's ``rust_tools.MapParams`` (resolution, tiles, decay, height bands, ray
        evidence), the one parameter object of ``GlobalMap``, with ``feature_dim`` dense feature
        channels per cell (the agent keeps none); built once per configuration."""
        return _map_params(self, feature_dim)


@functools.lru_cache(maxsize=32)
def _plan_params(m: MappingConfig) -> PlanParams:
    import rust_tools  # here, so that importing the configuration loads no extension

    return rust_tools.PlanParams(
        window_cells=m.local_window_cells,
        d_safe_m=m.d_safe_m,
        snap_radius_m=m.snap_radius_m,
        slic_step_cells=m.slic_step_cells,
        slic_lambda1=m.slic_lambda1,
        slic_lambda2=m.slic_lambda2,
        slic_iterations=m.slic_iterations,
        a_min_cells=m.a_min_cells,
        d_wp_m=m.d_wp_m,
        d_cyc_pos_m=m.d_cyc_pos_m,
        d_cyc_wp_m=m.d_cyc_wp_m,
        hysteresis_margin=m.hysteresis_margin,
        horizon_m=m.planning_horizon_m,
        turn_tolerance_deg=m.turn_tolerance_deg,
    )


@functools.lru_cache(maxsize=32)
def _map_params(m: MappingConfig, feature_dim: int) -> MapParams:
    import rust_tools  # here, so that importing the configuration loads no extension

    return rust_tools.MapParams(
        resolution_m=m.resolution_m,
        tile_size=m.tile_cells,
        feature_dim=feature_dim,
        lambda_occ=m.lambda_occ,
        ground_tolerance_m=m.ground_tolerance_m,
        obstacle_min_m=m.obstacle_min_m,
        obstacle_max_m=m.obstacle_max_m,
        occ_hit_logodds=m.occ_hit_logodds,
        occ_miss_logodds=m.occ_miss_logodds,
        occ_free_clamp=m.occ_free_clamp,
        free_margin_rel=m.free_margin_rel,
        free_max_height_m=m.free_max_height_m,
        occ_threshold_logodds=m.occ_threshold_logodds,
    )


class FailureConfig(_Section):
    """Failure detection over windows (paper Appendix perception_failure); the paper gives only
    delta_psi (in MappingConfig), the window sizes and thresholds are ours."""

    window_steps: int = Field(8, gt=1, description="length of the monitoring window; not in the paper")
    min_forward_ratio: float = Field(
        0.3, ge=0.0, le=1.0, description="forward moves below this share of the step are ineffective; ours"
    )
    ineffective_forward_count: int = Field(3, gt=0, description="ineffective forwards in a window; ours")
    recurrence_min_gap_steps: int = Field(12, gt=0, description="a revisit must be this many steps old; ours")
    oscillation_count: int = Field(4, gt=0, description="large alternating turns in a window; ours")
    min_translation_m: float = Field(0.25, ge=0.0, description="translation that counts as progress; ours")
    min_waypoint_progress_m: float = Field(0.2, ge=0.0, description="geodesic progress per window; ours")
    stagnation_threshold: int = Field(6, gt=0, description="counter value that triggers recovery; ours")
    recovery_progress_m: float = Field(
        1.0,
        gt=0.0,
        description="commanded-path distance from where a recovery succeeded that ends the count of "
        "consecutive attempts toward R_max; ours",
    )


class FollowingConfig(_Section):
    """How the agent moves through the sub-instructions and finds what it has not seen
    (graph.following, graph.explore); none of it is in the paper, every value is ours."""

    lookahead: int = Field(
        1, ge=0, description="later sub-instructions (besides the destination) whose landmarks are watched"
    )
    stall_steps: int = Field(
        20,
        gt=0,
        description="steps without progress before a sub-instruction is re-grounded (twice: skipped)",
    )
    progress_m: float = Field(
        0.5, gt=0.0, description="a closer approach to the target by this counts as progress"
    )
    spin_steps: int = Field(
        12, gt=1, description="turns in a row without moving that end pending explicit turns"
    )
    stop_m: float = Field(
        1.0, gt=0.0, description="the final approach walks this close to a localised destination object"
    )
    approach_steps: int = Field(
        12, gt=0, description="at most this many actions of final approach, then STOP"
    )
    evidence_min: float = Field(
        0.5,
        gt=0.0,
        le=1.0,
        description="raw relevance the value query's target must reach somewhere in view to count as seen "
        "(min-max normalisation alone makes the best of anything look like it)",
    )
    explore_value_min: float = Field(
        0.15, ge=0.0, description="best waypoint score below which the value map says nothing: explore"
    )
    explore_heading_weight: float = Field(
        1.0, ge=0.0, description="frontier score per unit cosine to the preferred heading"
    )
    explore_distance_m: float = Field(
        4.0, gt=0.0, description="frontier score falls by one per this many geodesic metres"
    )
    explore_commit_steps: int = Field(
        30, gt=0, description="an exploration target is kept at most this many steps"
    )


class InstructionConfig(_Section):
    """Instruction decomposition and direction-constraint intervals (paper §Instruction Decomposition).

    Heading changes are signed, + = left (counter-clockwise about world +y). The paper evaluates a
    turn against "the angular interval associated with the requested turn" (Appendix, turn
    constraints) without giving numbers; the intervals below are ours, chosen around the 30 deg
    TURN action so a plain turn needs 2-4 actions, a slight one 1-2 and a turn around 5-7.
    """

    turn_min_deg: float = Field(
        60.0, gt=0.0, description="plain turn, |delta psi| lower bound; not in the paper"
    )
    turn_max_deg: float = Field(
        120.0, gt=0.0, description="plain turn, |delta psi| upper bound; not in the paper"
    )
    turn_slight_min_deg: float = Field(15.0, gt=0.0, description="slight turn lower bound; not in the paper")
    turn_slight_max_deg: float = Field(60.0, gt=0.0, description="slight turn upper bound; not in the paper")
    turn_sharp_min_deg: float = Field(90.0, gt=0.0, description="sharp turn lower bound; not in the paper")
    turn_sharp_max_deg: float = Field(150.0, gt=0.0, description="sharp turn upper bound; not in the paper")
    turn_around_min_deg: float = Field(
        150.0, gt=0.0, description="turn around, |delta psi| lower bound; not in the paper"
    )
    turn_around_max_deg: float = Field(
        210.0, gt=0.0, description="turn around, |delta psi| upper bound; not in the paper"
    )
    turn_numeric_tolerance_deg: float = Field(
        30.0, ge=0.0, description="half-width around an explicit angle ('turn 45 degrees'); not in the paper"
    )
    max_instruction_chars: int = Field(
        100_000, gt=0, description="longest instruction accepted (R2R's longest is ~800); not in the paper"
    )
    llm_max_attempts: int = Field(
        3, gt=0, description="LLM calls per instruction before giving up; not in the paper"
    )


class AgentConfig(_Section):
    """Everything the agent reads, with the paper's defaults."""

    camera: CameraConfig = Field(default_factory=CameraConfig)
    actions: ActionConfig = Field(default_factory=ActionConfig)
    registration: RegistrationConfig = Field(default_factory=RegistrationConfig)
    perception: PerceptionConfig = Field(default_factory=PerceptionConfig)
    mapping: MappingConfig = Field(default_factory=MappingConfig)
    failure: FailureConfig = Field(default_factory=FailureConfig)
    instructions: InstructionConfig = Field(default_factory=InstructionConfig)
    following: FollowingConfig = Field(default_factory=FollowingConfig)
    backends: BackendsConfig = Field(default_factory=BackendsConfig)

    def focal_px(self) -> float:
        """Pinhole focal length in pixels from the HFOV and image width."""
        return 0.5 * self.camera.width_px / math.tan(math.radians(self.camera.hfov_deg) / 2.0)


class ConfigOverrideError(ValueError):
    """A ``section.key=value`` override that does not apply: unknown section or key, bad value."""


def _override_value(text: str) -> Any:
    """A JSON value (``0.5``, ``true``, ``"mono"``), else the plain string."""
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def apply_overrides(config: AgentConfig, overrides: Iterable[str]) -> AgentConfig:
    """``config`` with ``section.key=value`` overrides (``--set``, variants, the server's
    settings), validated as a whole.

    Values are JSON (``0.5``, ``true``, ``"mono"``) or plain strings; dotted paths reach nested
    sections (``backends.emulated_depth.drift_sigma=0.1``). An unknown section or key, or a value the
    field rejects, is a :class:`ConfigOverrideError` naming what is allowed.
    """
    data: dict[str, Any] = config.model_dump()
    for item in overrides:
        path, sep, raw = item.partition("=")
        keys = [k for k in path.strip().split(".") if k]
        if not sep or len(keys) < 2:
            raise ConfigOverrideError(
                f"bad override {item!r}: expected section.key=value, e.g. perception.beta_a=0"
            )
        node: dict[str, Any] = data
        for depth, key in enumerate(keys[:-1]):
            child = node.get(key)
            if not isinstance(child, dict):
                where = ".".join(keys[:depth]) or "the configuration"
                known = ", ".join(k for k, v in node.items() if isinstance(v, dict))
                raise ConfigOverrideError(
                    f"bad override {item!r}: {where} has no section {key!r} (sections: {known})"
                )
            node = child
        if keys[-1] not in node or isinstance(node[keys[-1]], dict):
            known = ", ".join(k for k, v in node.items() if not isinstance(v, dict))
            raise ConfigOverrideError(
                f"bad override {item!r}: section {'.'.join(keys[:-1])} has no key {keys[-1]!r} "
                f"(keys: {known})"
            )
        node[keys[-1]] = _override_value(raw.strip())
    try:
        return AgentConfig.model_validate(data)
    except ValidationError as exc:
        first = exc.errors()[0]
        loc = ".".join(str(p) for p in first["loc"])
        raise ConfigOverrideError(f"bad override: {loc}: {first['msg']}") from None
