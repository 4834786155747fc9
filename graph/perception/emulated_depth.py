"""Emulated monocular depth: a documented, seeded error model applied to simulator depth.

This is NOT a learned model. It stands in for VGGT's depth when no weights are available, with
the failure modes the paper reports (Tables depth_metrics, depth_metrics_decomp and the text of
§depth_eval): an unknown scale, frame-to-frame scale variation that dominates the error, depth
that is smoother than the truth across object boundaries, and a confidence that is low at
depth edges and far away. The parameters (``EmulatedDepthConfig``) were calibrated on generated
episodes (val_seen first, the scale terms again on train after the houses changed) so that
``lgvln eval depth`` lands near the paper's tables.

For frame ``t`` of an episode with seed ``e``, with ``d`` the simulator depth in metres:

1. smoothing across discontinuities: ``d1 = G_sigma * d`` (normalised Gaussian over valid
   pixels, ``smoothing_px``), which mixes foreground and background near edges and leaves
   planes unchanged;
2. relative-structure error: ``d2 = d_ref (d1 / d_ref)^(1 + g_t) * exp(L_t)`` with ``d_ref = 2 m``,
   ``g_t ~ N(0, power_sigma)`` a depth-ordering-preserving non-linearity and ``L_t`` a smooth
   random field of std ``lowfreq_sigma``: attached to the scene (random plane waves over the
   simulator's world points, wavelengths 1.5-4 m) when the world points are given, else to the
   image (bicubic from a ``lowfreq_cells`` grid); both
   follow an AR(1) process over frames (``structure_rho``): consecutive, similar views get similar
   errors, as a feed-forward network's would;
3. pixel noise: ``d3 = d2 (1 + noise_sigma n)``, ``n ~ N(0, 1)``;
4. scale: ``d_hat = d3 exp(x_t) / S_e`` where ``S_e`` is log-uniform in
   ``[episode_scale_min, episode_scale_max]`` (the unknown unit) and ``x_t`` an AR(1) drift
   (``drift_rho``, stationary std ``drift_sigma``) plus, with probability ``spike_prob``, a severe
   jump ``N(spike_log_mean, spike_log_std)`` (the right-skewed tail of AbsRel_s0).

Confidence in [0, 1], from what a depth network's confidence head could know: its own predicted
depth ``d_hat`` and the image, never the simulator depth (VGGT-like edge artefacts: the mixed depths
step 1 leaves at an occluding edge get LOW confidence because the predicted depth has a
discontinuity there)::

    c = c_edge * c_image * c_range * n * frame

- ``c_edge = 1 / (1 + (e / conf_edge_rel)^2)`` with ``e = (|grad u| - min_7x7 |grad u|) / u`` and
  ``u = 1 / d_hat`` the predicted inverse depth: on a plane ``u`` is affine in the pixel
  coordinates, so its gradient is constant and ``e`` vanishes (floors at grazing angles keep their
  confidence); across a smoothed occluding edge the gradient peaks over a few pixels, so the band
  of mixed depths (and the pixels next to invalid ones) is low;
- ``c_image = 1 - conf_image_weight * min(1, |grad gray| / 32)``: a mild drop on strong image
  edges, where a network's depth is least sure;
- ``c_range = 1 / (1 + (d_hat / (conf_far_rel * median(d_hat)))^2)``: the range relative to the
  frame's median predicted depth (a network knows its depth only up to its unknown unit);
- ``n = exp(conf_noise_sigma z)``, ``z`` a smooth unit-variance field (bicubic from a 6 x 6 grid)
  drawn per frame: the miscalibration of a learned head;
- ``frame = min(1, std(gray) / 4)``: zero on a black or constant image (nothing to go on).

All terms are invariant to the scale of ``d_hat``. Invalid simulator depth (NaN, inf, <= 0)
gives invalid output pixels with zero confidence. Every draw comes from
``numpy.random.default_rng([e, t, k])``, so a frame is reproducible from (episode seed, index).
"""

from __future__ import annotations

import math

import cv2
import numpy as np
from numpy.typing import NDArray

from graph.config import EmulatedDepthConfig

#: depth around which the exponent error of step 2 pivots (metres); not in the paper
REFERENCE_DEPTH_M = 2.0


def valid_depth(depth_m: NDArray[np.floating]) -> NDArray[np.bool_]:
    """Finite, strictly positive entries."""
    d = np.asarray(depth_m)
    out: NDArray[np.bool_] = np.isfinite(d) & (d > 0.0)
    return out


def _normalised_blur(
    depth: NDArray[np.float32], valid: NDArray[np.bool_], sigma_px: float
) -> NDArray[np.float32]:
    if sigma_px <= 0.0:
        return np.where(valid, depth, 0.0).astype(np.float32)
    w = valid.astype(np.float32)
    num = cv2.GaussianBlur(np.where(valid, depth, 0.0).astype(np.float32), (0, 0), sigma_px)
    den = cv2.GaussianBlur(w, (0, 0), sigma_px)
    out = np.where(den > 1e-6, num / np.maximum(den, 1e-6), 0.0)
    return out.astype(np.float32)


class EmulatedMonoDepth:
    """The error model above; stateless apart from a cache of the drift sequence."""

    name = "emulated-mono-depth"

    def __init__(self, config: EmulatedDepthConfig, episode_seed: int = 0) -> None:
        if config.episode_scale_min > config.episode_scale_max:
            raise ValueError("episode_scale_min must not exceed episode_scale_max")
        self.config = config
        self.reset(episode_seed)

    def reset(self, episode_seed: int) -> None:
        """Starts a new episode: new unknown scale and drift sequence."""
        self.episode_seed = int(episode_seed) & 0x7FFF_FFFF_FFFF_FFFF
        c = self.config
        rng = np.random.default_rng([self.episode_seed, 0xE5CA1E])
        lo, hi = math.log(c.episode_scale_min), math.log(c.episode_scale_max)
        self.episode_scale = float(math.exp(rng.uniform(lo, hi)))
        self._drift: list[float] = []
        self._ar_state = 0.0
        self._structure: list[tuple[float, NDArray[np.float32]]] = []
        self._waves: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        self._theta: list[float] = []

    def log_scale_drift(self, frame_index: int) -> float:
        """``x_t`` of the module docs (AR(1) drift plus an occasional severe jump)."""
        if frame_index < 0:
            raise ValueError(f"frame_index must be >= 0, got {frame_index}")
        c = self.config
        while len(self._drift) <= frame_index:
            t = len(self._drift)
            rng = np.random.default_rng([self.episode_seed, t, 1])
            eps = float(rng.normal())
            if t == 0:
                ar = c.drift_sigma * eps
            else:
                prev = self._ar_state
                ar = c.drift_rho * prev + math.sqrt(1.0 - c.drift_rho**2) * c.drift_sigma * eps
            self._ar_state = ar
            spike = (
                float(rng.normal(c.spike_log_mean, c.spike_log_std)) if rng.random() < c.spike_prob else 0.0
            )
            self._drift.append(ar + spike)
        return self._drift[frame_index]

    def frame_scale(self, frame_index: int) -> float:
        """Predicted / true depth ratio of frame ``t`` before structure errors: ``exp(x_t) / S_e``."""
        return math.exp(self.log_scale_drift(frame_index)) / self.episode_scale

    def structure_error(self, frame_index: int) -> tuple[float, NDArray[np.float32]]:
        """``(g_t, L_t grid)``: AR(1) in time with ``structure_rho`` (errors of similar views agree)."""
        c = self.config
        n = c.lowfreq_cells + 1
        while len(self._structure) <= frame_index:
            t = len(self._structure)
            rng = np.random.default_rng([self.episode_seed, t, 3])
            g_new = float(rng.normal(0.0, c.power_sigma))
            f_new = rng.normal(0.0, c.lowfreq_sigma, size=(n, n)).astype(np.float32)
            if t == 0:
                self._structure.append((g_new, f_new))
            else:
                g_prev, f_prev = self._structure[-1]
                a, b = c.structure_rho, math.sqrt(1.0 - c.structure_rho**2)
                self._structure.append((a * g_prev + b * g_new, (a * f_prev + b * f_new).astype(np.float32)))
        return self._structure[frame_index]

    def scene_field(self, points_world: NDArray[np.floating], frame_index: int) -> NDArray[np.float32]:
        """``L_t`` attached to the scene: a sum of random plane waves over world points (H, W, 3),
        ``cos(th_t) F1(p) + sin(th_t) F2(p)`` with ``th_t`` a random walk (std 0.1 rad per frame),
        so a surface keeps its error when seen again from a nearby view, as a network's would."""
        c = self.config
        if self._waves is None:
            rng = np.random.default_rng([self.episode_seed, 0x5CE7E])
            k = 8
            dirs = rng.normal(size=(2, k, 3))
            dirs /= np.linalg.norm(dirs, axis=2, keepdims=True)
            wavelength = rng.uniform(1.5, 4.0, size=(2, k, 1))
            self._waves = (dirs * (2 * math.pi / wavelength), rng.uniform(0, 2 * math.pi, size=(2, k)))
        while len(self._theta) <= frame_index:
            t = len(self._theta)
            step = float(np.random.default_rng([self.episode_seed, t, 4]).normal(0.0, 0.1))
            self._theta.append(step if t == 0 else self._theta[-1] + step)
        omega, phase = self._waves
        p = np.asarray(points_world, dtype=np.float64).reshape(-1, 3)
        f = [np.sin(p @ omega[i].T + phase[i]).sum(axis=1) * math.sqrt(2.0 / omega.shape[1]) for i in (0, 1)]
        th = self._theta[frame_index]
        field = c.lowfreq_sigma * (math.cos(th) * f[0] + math.sin(th) * f[1])
        out: NDArray[np.float32] = field.reshape(points_world.shape[:-1]).astype(np.float32)
        return out

    def predict(
        self,
        depth_m: NDArray[np.floating],
        rgb: NDArray[np.uint8] | None,
        frame_index: int,
        points_world: NDArray[np.floating] | None = None,
    ) -> tuple[NDArray[np.float32], NDArray[np.float32], NDArray[np.bool_]]:
        """``(depth_hat, confidence, valid)`` for simulator depth ``depth_m`` (H, W) in metres.

        With ``points_world`` (H, W, 3), the simulator's world points of the pixels, the smooth
        error field is attached to the scene (:meth:`scene_field`); without, to the image."""
        d = np.asarray(depth_m, dtype=np.float32)
        if d.ndim != 2:
            raise ValueError(f"depth must have shape (H, W), got {d.shape}")
        c = self.config
        valid = valid_depth(d)
        h, w = d.shape
        if not valid.any():
            zeros = np.zeros((h, w), dtype=np.float32)
            return zeros, zeros.copy(), valid
        rng = np.random.default_rng([self.episode_seed, frame_index, 2])
        d1 = _normalised_blur(d, valid, c.smoothing_px)
        d1 = np.where(valid, np.maximum(d1, 1e-3), 1.0).astype(np.float32)
        d_ref = REFERENCE_DEPTH_M
        gamma, field = self.structure_error(frame_index)
        if points_world is not None:
            field_img = np.where(valid, self.scene_field(np.nan_to_num(points_world), frame_index), 0.0)
        else:
            field_img = cv2.resize(field, (w, h), interpolation=cv2.INTER_CUBIC)
        d2 = d_ref * np.power(d1 / d_ref, 1.0 + gamma) * np.exp(field_img)
        d3 = d2 * (1.0 + c.noise_sigma * rng.standard_normal((h, w)).astype(np.float32))
        depth_hat = (d3 * self.frame_scale(frame_index)).astype(np.float32)
        depth_hat = np.where(valid & (depth_hat > 0), depth_hat, 0.0).astype(np.float32)
        valid = valid & (depth_hat > 0)
        conf = self.confidence(depth_hat, valid, rgb, frame_index)
        return depth_hat, conf, valid

    def confidence(
        self,
        depth_hat: NDArray[np.floating],
        valid: NDArray[np.bool_],
        rgb: NDArray[np.uint8] | None,
        frame_index: int,
    ) -> NDArray[np.float32]:
        """The confidence of the module docs: a function of the predicted depth, the image and the
        frame's seeded noise only (scale-free in ``depth_hat``)."""
        c = self.config
        valid = valid & np.isfinite(depth_hat) & (depth_hat > 0)
        h, w = valid.shape
        if not valid.any():
            return np.zeros((h, w), np.float32)
        d = np.where(valid, depth_hat, 0.0).astype(np.float32)
        c_edge = _edge_confidence(d, valid, c.conf_edge_rel)
        med = float(np.median(d[valid]))
        c_range = 1.0 / (1.0 + (d / (c.conf_far_rel * med)) ** 2)
        frame, c_image = 1.0, np.ones((h, w), np.float32)
        if rgb is not None:
            gray = (
                np.asarray(rgb, dtype=np.float32).mean(axis=-1)
                if rgb.ndim == 3
                else np.asarray(rgb, np.float32)
            )
            frame = float(min(1.0, gray.std() / 4.0))
            gx = cv2.Sobel(gray, cv2.CV_32F, 1, 0, ksize=3) / 8.0
            gy = cv2.Sobel(gray, cv2.CV_32F, 0, 1, ksize=3) / 8.0
            grad = np.sqrt(gx * gx + gy * gy)
            c_image = 1.0 - c.conf_image_weight * np.minimum(1.0, grad / IMAGE_EDGE_GRAY)
        rng = np.random.default_rng([self.episode_seed, frame_index, 5])
        grid = rng.standard_normal((NOISE_CELLS, NOISE_CELLS)).astype(np.float32)
        z = cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC)
        noise = np.exp(c.conf_noise_sigma * z)
        conf = np.where(valid, c_edge * c_image * c_range * noise * frame, 0.0)
        out: NDArray[np.float32] = np.clip(
            np.nan_to_num(conf, nan=0.0, posinf=0.0, neginf=0.0), 0.0, 1.0
        ).astype(np.float32)
        return out


#: image gradient (gray levels per pixel, Sobel / 8) at which ``c_image`` reaches its floor
IMAGE_EDGE_GRAY = 32.0
#: grid cells per side of the smooth confidence noise field
NOISE_CELLS = 6


def _edge_confidence(
    d: NDArray[np.float32], valid: NDArray[np.bool_], edge_rel: float
) -> NDArray[np.float32]:
    """``c_edge`` of the module docs from the predicted depth ``d`` (0 where invalid)."""
    u = np.where(valid, 1.0 / np.maximum(d, 1e-6), 0.0).astype(np.float32)
    gx = cv2.Sobel(u, cv2.CV_32F, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE) / 8.0
    gy = cv2.Sobel(u, cv2.CV_32F, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE) / 8.0
    g = np.sqrt(gx * gx + gy * gy)
    g_min = cv2.erode(g, np.ones((7, 7), np.uint8), borderType=cv2.BORDER_REPLICATE)
    e = (g - g_min) / np.maximum(u, 1e-6)
    # pixels next to invalid ones are edges too
    near_invalid = cv2.dilate((~valid).astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    c_edge = 1.0 / (1.0 + (e / edge_rel) ** 2)
    out: NDArray[np.float32] = np.where(near_invalid | ~valid, 0.0, c_edge).astype(np.float32)
    return out
