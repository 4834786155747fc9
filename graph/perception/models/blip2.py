"""BLIP-2 image-text relevance (ITM) and the region question (VQA) (paper Appendix value_details,
constraint_details).

Relevance B_t: the image is cut into a grid of local regions ``region_px`` (perception.value_patch_px)
wide; each region is scored independently by BLIP-2's image-text matching head,
P(match) = softmax(itm_logits)[1], on a context crop ``tile_px`` wide centred on it; the grid of
scores is bilinearly interpolated to the image and normalised to [0, 1] over valid pixels with the
range check delta_x (:func:`graph.perception.relevance.normalise_relevance`).

Region question: with a generative BLIP-2 (``Blip2ForConditionalGeneration``) the question is asked
about the whole frame and the answer is P(yes) = softmax over the next-token logits of " yes" and
" no". Without one, the fallback the paper names: ITM of a region caption with the whole frame.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch
from numpy.typing import NDArray

from graph.env import Observation
from graph.perception.models.common import check_frames, chunks, resolve_device, transformers_module
from graph.perception.relevance import normalise_relevance
from graph.perception.types import RelevanceMap


@dataclass(frozen=True)
class TileGrid:
    """Local regions of an image: ``grid_shape`` (rows, cols) and, per region in row-major order,
    the pixel crop ``(y0, y1, x0, x1)`` scored for it."""

    grid_shape: tuple[int, int]
    crops: tuple[tuple[int, int, int, int], ...]


def tile_grid(height: int, width: int, region_px: int, tile_px: int) -> TileGrid:
    """Regions ``region_px`` wide (the last row/column may be narrower), each with a ``tile_px``
    crop centred on it and shifted inside the image (never larger than the image)."""
    if region_px < 1 or tile_px < 1:
        raise ValueError(f"region_px and tile_px must be >= 1, got {region_px}, {tile_px}")
    rows = -(-height // region_px)
    cols = -(-width // region_px)
    th, tw = min(tile_px, height), min(tile_px, width)
    crops = []
    for i in range(rows):
        cy = (i * region_px + min((i + 1) * region_px, height)) / 2.0
        y0 = int(np.clip(round(cy - th / 2.0), 0, height - th))
        for j in range(cols):
            cx = (j * region_px + min((j + 1) * region_px, width)) / 2.0
            x0 = int(np.clip(round(cx - tw / 2.0), 0, width - tw))
            crops.append((y0, y0 + th, x0, x0 + tw))
    return TileGrid((rows, cols), tuple(crops))


def dense_from_grid(grid: NDArray[np.floating], height: int, width: int) -> NDArray[np.float32]:
    """Bilinear interpolation of a (rows, cols) grid of region scores to (height, width); each score
    sits at its region centre, values beyond the outer centres are held constant."""
    g = np.asarray(grid, dtype=np.float32)
    if g.ndim != 2 or g.size == 0:
        raise ValueError(f"grid must be a non-empty (rows, cols) array, got {g.shape}")
    out = np.asarray(cv2.resize(g, (width, height), interpolation=cv2.INTER_LINEAR), dtype=np.float32)
    return out.reshape(height, width)


def yes_probability(logits_yes_no: NDArray[np.floating]) -> NDArray[np.float64]:
    """(N, 2) next-token logits of (yes, no) -> P(yes) (N,), the two-way softmax."""
    z = np.asarray(logits_yes_no, dtype=np.float64)
    z = z - z.max(axis=1, keepdims=True)
    e = np.exp(z)
    out: NDArray[np.float64] = e[:, 0] / e.sum(axis=1)
    return out


def first_token_id(tokenizer: Any, word: str) -> int:
    """The id of the first token of ``word`` as it follows 'Answer:' (with a leading space)."""
    ids = tokenizer(" " + word, add_special_tokens=False)["input_ids"]
    if not ids:
        raise ValueError(f"the tokenizer gives no token for {word!r}")
    return int(ids[0])


class Blip2Matcher:
    """BLIP-2 image-text matching (``Blip2ForImageTextRetrieval``) from a local directory."""

    def __init__(self, blip2_dir: Path, device: str = "cpu", batch_size: int = 16) -> None:
        tf = transformers_module()
        self.device = resolve_device(device)
        self.batch_size = batch_size
        self.processor = tf.AutoProcessor.from_pretrained(str(blip2_dir), local_files_only=True)
        self.model = tf.Blip2ForImageTextRetrieval.from_pretrained(str(blip2_dir), local_files_only=True)
        self.model.to(self.device).eval()

    def match_probability(self, images: Sequence[NDArray[np.uint8]], text: str) -> NDArray[np.float64]:
        """P(image matches text) in [0, 1] for each image (N,), batched."""
        if not text.strip():
            raise ValueError("the text to match is empty")
        out = np.zeros(len(images), dtype=np.float64)
        for sl in chunks(len(images), self.batch_size):
            batch = list(images[sl])
            inputs = self.processor(images=batch, text=[text] * len(batch), return_tensors="pt", padding=True)
            with torch.inference_mode():
                res = self.model(**inputs.to(self.device), use_image_text_matching_head=True)
            out[sl] = torch.softmax(res.logits_per_image.float(), dim=-1)[:, 1].cpu().numpy()
        return out


class Blip2Relevance:
    """Dense image-text relevance B_t from BLIP-2 ITM over local regions."""

    name = "blip2-itm"

    def __init__(self, matcher: Blip2Matcher, region_px: int, tile_px: int, delta_x: float) -> None:
        self.matcher = matcher
        self.region_px = region_px
        self.tile_px = tile_px
        self.delta_x = delta_x

    def relevance(self, obs: Observation, text: str, valid: NDArray[np.bool_] | None = None) -> RelevanceMap:
        return self.relevance_frames([obs.rgb], text, [valid])[0]

    def raw_relevance_frames(self, rgbs: Sequence[NDArray[np.uint8]], text: str) -> list[NDArray[np.float32]]:
        """Dense P(match) maps float32 (H, W) in [0, 1] before normalisation, one per frame."""
        frames = check_frames(rgbs)
        h, w = frames[0].shape[:2]
        grid = tile_grid(h, w, self.region_px, self.tile_px)
        crops = [rgb[y0:y1, x0:x1] for rgb in frames for (y0, y1, x0, x1) in grid.crops]
        probs = self.matcher.match_probability(crops, text).reshape(len(frames), *grid.grid_shape)
        return [dense_from_grid(p, h, w) for p in probs]

    def relevance_frames(
        self,
        rgbs: Sequence[NDArray[np.uint8]],
        text: str,
        valids: Sequence[NDArray[np.bool_] | None] | None = None,
    ) -> list[RelevanceMap]:
        """Normalised relevance maps, one per frame (``valids``: one mask or None per frame)."""
        masks = list(valids) if valids is not None else [None] * len(rgbs)
        if len(masks) != len(rgbs):
            raise ValueError(f"{len(masks)} valid masks for {len(rgbs)} frames")
        if not text.strip():
            return [RelevanceMap(np.zeros(np.asarray(r).shape[:2], np.float32), 0.0, 0.0) for r in rgbs]
        raws = self.raw_relevance_frames(rgbs, text)
        return [normalise_relevance(r, m, self.delta_x) for r, m in zip(raws, masks, strict=True)]


class Blip2Vqa:
    """BLIP-2 yes/no answers (``Blip2ForConditionalGeneration``) from a local directory."""

    def __init__(self, blip2_vqa_dir: Path, device: str = "cpu", batch_size: int = 16) -> None:
        tf = transformers_module()
        self.device = resolve_device(device)
        self.batch_size = batch_size
        self.processor = tf.AutoProcessor.from_pretrained(str(blip2_vqa_dir), local_files_only=True)
        self.model = tf.Blip2ForConditionalGeneration.from_pretrained(
            str(blip2_vqa_dir), local_files_only=True
        )
        self.model.to(self.device).eval()
        tok = self.processor.tokenizer
        self.answer_ids = (first_token_id(tok, "yes"), first_token_id(tok, "no"))
        if self.answer_ids[0] == self.answer_ids[1]:
            raise ValueError("the tokenizer does not tell 'yes' from 'no'")
        text_cfg = self.model.config.text_config
        self.encoder_decoder = bool(getattr(text_cfg, "is_encoder_decoder", False))
        self.decoder_start = getattr(text_cfg, "decoder_start_token_id", None)

    def yes_probability(self, images: Sequence[NDArray[np.uint8]], question: str) -> NDArray[np.float64]:
        """P('yes') (N,) for the same question about each image, batched."""
        out = np.zeros(len(images), dtype=np.float64)
        for sl in chunks(len(images), self.batch_size):
            batch = list(images[sl])
            inputs = self.processor(images=batch, text=[question] * len(batch), return_tensors="pt").to(
                self.device
            )
            kwargs: dict[str, Any] = {}
            if self.encoder_decoder:
                start = 0 if self.decoder_start is None else int(self.decoder_start)
                kwargs["decoder_input_ids"] = torch.full((len(batch), 1), start, device=self.device)
            with torch.inference_mode():
                res = self.model(**inputs, **kwargs)
            # same question for every image: no padding, the answer follows the last position
            last = res.logits[:, -1, list(self.answer_ids)].float().cpu().numpy()
            out[sl] = yes_probability(last)
        return out


class Blip2Region:
    """P(the agent is inside ``region``): BLIP-2 VQA when configured, else ITM of a region caption."""

    def __init__(self, matcher: Blip2Matcher, vqa: Blip2Vqa | None, question: str, caption: str) -> None:
        for template, key in ((question, "region_question"), (caption, "region_caption")):
            if "{region}" not in template:
                raise ValueError(f"backends.{key} must contain '{{region}}', got {template!r}")
        self.matcher = matcher
        self.vqa = vqa
        self.question = question
        self.caption = caption
        self.name = "blip2-vqa" if vqa is not None else "blip2-itm-region"

    def region_probability(self, obs: Observation, region: str) -> float:
        return self.region_probability_frames([obs.rgb], region)[0]

    def region_probability_frames(self, rgbs: Sequence[NDArray[np.uint8]], region: str) -> list[float]:
        frames = check_frames(rgbs)
        r = " ".join(region.split())
        if not r:
            return [0.0] * len(frames)
        if self.vqa is not None:
            p = self.vqa.yes_probability(frames, self.question.format(region=r))
        else:
            p = self.matcher.match_probability(frames, self.caption.format(region=r))
        return [float(np.clip(v, 0.0, 1.0)) for v in p]
