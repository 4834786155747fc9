"""VGGT monocular geometry (paper §slam_sim3: "for each RGB observation, VGGT predicts dense relative
depth, a 3D point map, and geometric confidence").

VGGT is not on PyPI; install it from its upstream repository (facebookresearch/vggt) into the
project's environment. It is imported only when the first frame is reconstructed, so the rest of
the models profile builds and runs without it; a missing package is a clear
:class:`~graph.perception.errors.ProfileUnavailableError`. The weight directory is what
``VGGT.from_pretrained`` reads (``config.json`` + ``model.safetensors``) or a ``model.pt`` state dict.

Per frame (each frame its own one-view sequence, so a batch equals the frames one by one):

- input: RGB in [0, 1], resized (bicubic, antialiased) to width ``width_px`` (518, VGGT's training
  width) and a height that keeps the aspect ratio, rounded to a multiple of the 14 px patch;
- outputs used: ``depth`` (B, S, H', W', 1) along the optical axis in VGGT's normalised,
  scale-free unit, and ``depth_conf`` (B, S, H', W') >= 1 (VGGT's 1 + exp activation);
- back to the input image: bilinear resize to (H, W); confidence mapped to [0, 1) by
  ``1 - 1 / depth_conf`` (monotone, so thresholds keep their order); points back-projected with
  the known pinhole camera (``hfov_deg``) in the camera frame of graph/README.md §6 (-z forward, y up).
  The depth is scale-free (``metric=False``): the ground-plane scale s0 and our Sim(3)
  registration give metres and the pose.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as nnf
from numpy.typing import NDArray

from graph.env import Observation
from graph.perception.camera import backproject
from graph.perception.models.common import check_frames, chunks, optional_module, resolve_device, to_numpy
from graph.perception.types import GeometryResult

#: VGGT's patch size: input sides are multiples of it
VGGT_PATCH_PX = 14

VGGT_INSTALL_HINT = (
    "VGGT is not on PyPI; install it from its upstream repository (facebookresearch/vggt) into .venv, "
    "e.g. pip install --no-deps <a clone of that repository>"
)


def vggt_input_hw(
    height: int, width: int, width_px: int = 518, patch_px: int = VGGT_PATCH_PX
) -> tuple[int, int]:
    """(H', W') of the VGGT input: width ``width_px``, height keeping the aspect, multiples of the patch."""
    if height < 1 or width < 1:
        raise ValueError(f"image size must be positive, got {height}x{width}")
    w = max(patch_px, round(width_px / patch_px) * patch_px)
    h = max(patch_px, round(height * w / width / patch_px) * patch_px)
    return h, w


def preprocess_frames(
    frames: Sequence[NDArray[np.uint8]], width_px: int, device: torch.device
) -> torch.Tensor:
    """uint8 (H, W, 3) frames -> float32 (B, 1, 3, H', W') in [0, 1]: B one-view sequences."""
    x = torch.from_numpy(np.stack(frames)).to(device).permute(0, 3, 1, 2).float() / 255.0
    size = vggt_input_hw(x.shape[2], x.shape[3], width_px)
    if size != (x.shape[2], x.shape[3]):
        x = nnf.interpolate(x, size=size, mode="bicubic", align_corners=False, antialias=True)
    return x.clamp(0.0, 1.0)[:, None]


def confidence_unit(depth_conf: NDArray[np.floating]) -> NDArray[np.float32]:
    """VGGT confidence (>= 1, the 1 + exp activation) -> [0, 1): ``1 - 1 / c``; NaN/below 1 -> 0."""
    c = np.asarray(depth_conf, dtype=np.float64)
    out = np.where(np.isfinite(c) & (c > 1.0), 1.0 - 1.0 / np.maximum(c, 1.0), 0.0)
    return out.astype(np.float32)


def resize_maps(maps: torch.Tensor, height: int, width: int) -> torch.Tensor:
    """(B, H', W') -> (B, H, W) bilinear (align_corners=False)."""
    if maps.shape[-2:] == (height, width):
        return maps.float()
    return nnf.interpolate(maps[:, None].float(), size=(height, width), mode="bilinear", align_corners=False)[
        :, 0
    ]


def geometry_from_depth(
    depth: NDArray[np.floating], depth_conf: NDArray[np.floating], hfov_deg: float
) -> GeometryResult:
    """One frame's scale-free geometry from VGGT depth and raw confidence at image resolution."""
    d = np.asarray(depth, dtype=np.float32)
    if d.ndim != 2 or np.shape(depth_conf) != d.shape:
        raise ValueError(
            f"depth and confidence must be matching (H, W) maps, got {d.shape}, {np.shape(depth_conf)}"
        )
    valid = np.isfinite(d) & (d > 0.0)
    d = np.where(valid, d, 0.0).astype(np.float32)
    conf = np.where(valid, confidence_unit(depth_conf), 0.0).astype(np.float32)
    points = backproject(d, valid, hfov_deg)
    return GeometryResult(depth=d, confidence=conf, points_cam=points, valid=valid, metric=False)


def load_vggt(vggt_dir: Path) -> Any:
    """The VGGT model of a local directory (``model.pt`` state dict, else ``from_pretrained``)."""
    mod = optional_module("vggt.models.vggt", VGGT_INSTALL_HINT)
    state = vggt_dir / "model.pt"
    if state.is_file():
        model = mod.VGGT()
        model.load_state_dict(torch.load(state, map_location="cpu", weights_only=True))
        return model
    return mod.VGGT.from_pretrained(str(vggt_dir), local_files_only=True)


class VggtGeometry:
    """rgb -> scale-free depth, confidence and camera-frame points from VGGT (local weights).

    ``loader`` builds the model on first use (default :func:`load_vggt`); any callable module
    with VGGT's input and output contract can stand in for it."""

    name = "vggt"

    def __init__(
        self,
        vggt_dir: Path,
        hfov_deg: float,
        device: str = "cpu",
        width_px: int = 518,
        batch_size: int = 16,
        loader: Callable[[Path], Any] = load_vggt,
    ) -> None:
        self.vggt_dir = vggt_dir
        self.hfov_deg = hfov_deg
        self.device = resolve_device(device)
        self.width_px = width_px
        self.batch_size = batch_size
        self._loader = loader
        self._model: Any = None

    @property
    def model(self) -> Any:
        if self._model is None:
            model = self._loader(self.vggt_dir)
            model.to(self.device).eval()
            self._model = model
        return self._model

    def reconstruct(self, obs: Observation, frame_index: int) -> GeometryResult:
        return self.reconstruct_frames([obs.rgb])[0]

    def reconstruct_frames(self, rgbs: Sequence[NDArray[np.uint8]]) -> list[GeometryResult]:
        """One GeometryResult per frame (each frame reconstructed on its own), batched."""
        frames = check_frames(rgbs)
        h, w = frames[0].shape[:2]
        out: list[GeometryResult] = []
        for sl in chunks(len(frames), self.batch_size):
            x = preprocess_frames(frames[sl], self.width_px, self.device)
            with torch.inference_mode():
                pred = self.model(x)
            depth = resize_maps(pred["depth"][:, 0, ..., 0], h, w)
            conf = resize_maps(pred["depth_conf"][:, 0], h, w)
            for d, c in zip(to_numpy(depth), to_numpy(conf), strict=True):
                out.append(geometry_from_depth(d, c, self.hfov_deg))
        return out
