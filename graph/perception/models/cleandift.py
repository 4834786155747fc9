"""CleanDIFT dense descriptors: noise-free features of an SD-2.1 UNet (paper §slam_cleandift,
Appendix value_details).

The weight directory has the Stable Diffusion 2.1 layout of diffusers: the CleanDIFT fine-tuned
``UNet2DConditionModel`` in ``unet/`` and the SD-2.1 ``AutoencoderKL`` in ``vae/``. One pass per
batch of frames:

1. RGB uint8 -> [-1, 1], resized so that the longer side is ``image_px`` and both sides are
   multiples of the total down-sampling of VAE x UNet (64 for SD-2.1);
2. the VAE posterior mean times the VAE scaling factor is the clean latent (no noise is added:
   CleanDIFT's point);
3. the UNet runs at ``timestep`` with text-free conditioning, a single all-zero encoder token;
   forward hooks on the chosen ``up_blocks`` are the feature taps;
4. each tap is bilinearly interpolated at the pixel centres of the descriptor grid (``stride``
   pixels apart, the layout of :class:`graph.perception.types.DescriptorMap`), L2-normalised per
   pixel, and the taps concatenated with equal weight (unit norm overall).

The same map serves registration filtering (eq. app_semantic_similarity) and visual references.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as nnf
from numpy.typing import NDArray

from graph.perception.models.common import check_frames, chunks, diffusers_module, resolve_device, to_numpy
from graph.perception.types import DescriptorMap


def grid_size(length: int, stride: int) -> int:
    """Cells of a descriptor grid along a side of ``length`` pixels."""
    return -(-length // stride)


def grid_pixels(length: int, stride: int) -> NDArray[np.int64]:
    """Pixel index described by each grid cell along one side (DescriptorMap layout)."""
    return np.minimum(np.arange(grid_size(length, stride)) * stride + stride // 2, length - 1)


def input_size(height: int, width: int, image_px: int, multiple: int) -> tuple[int, int]:
    """(H, W) of the model input: longer side ``image_px``, both multiples of ``multiple`` (>= one)."""
    scale = image_px / max(height, width)
    h = max(multiple, round(height * scale / multiple) * multiple)
    w = max(multiple, round(width * scale / multiple) * multiple)
    return h, w


def sample_at_grid(features: torch.Tensor, image_hw: tuple[int, int], stride: int) -> torch.Tensor:
    """Bilinear samples (B, C, Hg, Wg) of feature maps (B, C, h, w) that cover an image of
    ``image_hw`` pixels, at the pixel centres of the descriptor grid."""
    h, w = image_hw
    rows = torch.as_tensor(grid_pixels(h, stride), dtype=torch.float32, device=features.device)
    cols = torch.as_tensor(grid_pixels(w, stride), dtype=torch.float32, device=features.device)
    # normalised coordinates of pixel centres (align_corners=False convention)
    gy = (2.0 * rows + 1.0) / h - 1.0
    gx = (2.0 * cols + 1.0) / w - 1.0
    yy, xx = torch.meshgrid(gy, gx, indexing="ij")
    grid = torch.stack([xx, yy], dim=-1)[None].expand(features.shape[0], -1, -1, -1)
    return nnf.grid_sample(
        features.float(), grid, mode="bilinear", padding_mode="border", align_corners=False
    )


def combine_taps(taps: Sequence[torch.Tensor]) -> torch.Tensor:
    """Per-pixel L2-normalised taps (B, C_i, Hg, Wg) concatenated with equal weight: (B, Hg, Wg, sum C_i)
    with unit norm at every pixel."""
    normed = [nnf.normalize(t, p=2.0, dim=1, eps=1e-12) for t in taps]
    out = torch.cat(normed, dim=1) / float(np.sqrt(len(normed)))
    return out.permute(0, 2, 3, 1).contiguous()


class CleanDiftDescriptor:
    """CleanDIFT features from a local SD-2.1-layout directory (``unet/`` + ``vae/``)."""

    name = "cleandift"

    def __init__(
        self,
        cleandift_dir: Path,
        device: str = "cpu",
        image_px: int = 768,
        up_blocks: Sequence[int] = (1,),
        timestep: int = 0,
        stride: int = 4,
        batch_size: int = 16,
    ) -> None:
        d = diffusers_module()
        self.device = resolve_device(device)
        self.stride = stride
        self.timestep = timestep
        self.image_px = image_px
        self.batch_size = batch_size
        load: dict[str, Any] = {"local_files_only": True, "low_cpu_mem_usage": False}
        self.vae = d.AutoencoderKL.from_pretrained(str(cleandift_dir), subfolder="vae", **load)
        self.unet = d.UNet2DConditionModel.from_pretrained(str(cleandift_dir), subfolder="unet", **load)
        self.vae.to(self.device).eval()
        self.unet.to(self.device).eval()
        n_up = len(self.unet.up_blocks)
        taps = tuple(int(i) for i in up_blocks)
        if not taps or any(i < 0 or i >= n_up for i in taps):
            raise ValueError(
                f"backends.cleandift_up_blocks {list(taps)} must index the UNet's {n_up} up-blocks"
            )
        self.taps = taps
        self.multiple = 2 ** (len(self.vae.config.block_out_channels) - 1) * 2 ** (
            len(self.unet.config.block_out_channels) - 1
        )
        self._captured: dict[int, torch.Tensor] = {}
        for i in taps:
            self.unet.up_blocks[i].register_forward_hook(self._hook(i))

    def _hook(self, index: int) -> Any:
        def capture(_module: Any, _inputs: Any, output: Any) -> None:
            self._captured[index] = output[0] if isinstance(output, tuple) else output

        return capture

    def describe(self, rgb: NDArray[np.uint8]) -> DescriptorMap:
        return self.describe_frames([rgb])[0]

    def describe_frames(self, rgbs: Sequence[NDArray[np.uint8]]) -> list[DescriptorMap]:
        """One L2-normalised descriptor map float32 (Hg, Wg, D) per frame, batched."""
        frames = check_frames(rgbs)
        h, w = frames[0].shape[:2]
        out: list[DescriptorMap] = []
        for sl in chunks(len(frames), self.batch_size):
            feats = to_numpy(self._features(frames[sl]))
            out.extend(DescriptorMap(f, self.stride, (h, w)) for f in feats)
        return out

    def preprocess(self, frames: Sequence[NDArray[np.uint8]]) -> torch.Tensor:
        """(B, 3, H', W') float in [-1, 1] at the model input size."""
        h, w = frames[0].shape[:2]
        x = torch.from_numpy(np.stack(frames)).to(self.device).permute(0, 3, 1, 2).float() / 127.5 - 1.0
        size = input_size(h, w, self.image_px, self.multiple)
        if size != (h, w):
            x = nnf.interpolate(x, size=size, mode="bilinear", align_corners=False, antialias=True)
        return x.clamp(-1.0, 1.0)

    def _features(self, frames: Sequence[NDArray[np.uint8]]) -> torch.Tensor:
        h, w = frames[0].shape[:2]
        x = self.preprocess(frames)
        self._captured.clear()
        with torch.inference_mode():
            latent = self.vae.encode(x).latent_dist.mean * float(self.vae.config.scaling_factor)
            cond = torch.zeros(
                (x.shape[0], 1, int(self.unet.config.cross_attention_dim)),
                device=self.device,
                dtype=latent.dtype,
            )
            self.unet(latent, self.timestep, encoder_hidden_states=cond)
            taps = [sample_at_grid(self._captured[i], (h, w), self.stride) for i in self.taps]
            return combine_taps(taps)
