"""Error levels of the emulated depth for the tests of registration mechanics.

The default scale terms of ``EmulatedDepthConfig`` follow the paper's depth table (re-fitted on
train after the houses changed, graph/config.py). At that level about half the frames of an
agent's trajectory fail the per-step scale bound ``registration.eps_scale``, which
``lgvln eval pose --agent-trajectories`` reports. The tests of the mechanics (no turn lost in the
scan, panorama loop closure) are about what the pipeline does with the frames it can register, so
they pin the milder scale drift they were written for instead of following the calibration.
"""

from __future__ import annotations

from graph.config import AgentConfig

#: the scale terms before the re-calibration (AbsRel_s0 median 0.14 on val_seen)
MODERATE_SCALE_DRIFT = {
    "drift_sigma": 0.25,
    "drift_rho": 0.99,
    "spike_prob": 0.05,
    "spike_log_mean": 0.8,
    "spike_log_std": 0.4,
}


def with_moderate_scale_drift(cfg: AgentConfig) -> AgentConfig:
    """``cfg`` with the emulated depth's scale terms at :data:`MODERATE_SCALE_DRIFT`."""
    ed = cfg.backends.emulated_depth.model_copy(update=MODERATE_SCALE_DRIFT)
    return cfg.model_copy(update={"backends": cfg.backends.model_copy(update={"emulated_depth": ed})})
