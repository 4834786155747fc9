"""Grounding DINO boxes refined into SAM 2 masks (paper Appendix constraint_details, object constraints).

Grounding DINO (``transformers.GroundingDinoForObjectDetection``) reads one prompt with every
phrase ("chair. red sofa.") and scores each of its queries against each prompt token. A query's
score for a phrase is the highest sigmoid score over that phrase's tokens; the query answers the
phrase it scores highest and is kept at or above the detection threshold (tab:hyperparams, 0.25).
Same-phrase boxes overlapping more than ``detection_nms_iou`` are merged (the best kept), and the
best ``max_detections`` boxes of a frame go to SAM 2 (``transformers.Sam2Model``) as box prompts,
one mask per box. Masks smaller than ``min_instance_px`` are dropped.

Frames: boxes are pixel ``(x0, y0, x1, y1)`` of the input image (x = column, y = row), masks
bool (H, W) of the input image.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from numpy.typing import NDArray

from graph.env import Observation
from graph.perception.models.common import check_frames, chunks, resolve_device, transformers_module
from graph.perception.types import Instance


@dataclass(frozen=True)
class PhrasePrompt:
    """One Grounding DINO prompt: the text and, per phrase, its [start, end) character span."""

    text: str
    phrases: tuple[str, ...]
    spans: tuple[tuple[int, int], ...]


@dataclass(frozen=True)
class Box:
    """A detection before segmentation: pixel box (x0, y0, x1, y1), score in [0, 1], phrase."""

    xyxy: tuple[float, float, float, float]
    score: float
    phrase: str


def clean_phrases(phrases: Sequence[str]) -> list[str]:
    """Lower-cased, stripped, without Grounding DINO's separator '.', empties and duplicates dropped."""
    out: list[str] = []
    for p in phrases:
        c = " ".join(str(p).replace(".", " ").lower().split())
        if c and c not in out:
            out.append(c)
    return out


def build_prompt(phrases: Sequence[str]) -> PhrasePrompt:
    """'chair. red sofa.' with the character span of each phrase (Grounding DINO's prompt format)."""
    text, spans = "", []
    for p in phrases:
        start = len(text)
        text += p
        spans.append((start, len(text)))
        text += ". "
    return PhrasePrompt(text.strip(), tuple(phrases), tuple(spans))


def token_phrase_index(offsets: NDArray[np.int64], spans: Sequence[tuple[int, int]]) -> NDArray[np.int64]:
    """Phrase index of every token from its (start, end) character offsets; -1 for special and '.' tokens."""
    out = np.full(len(offsets), -1, dtype=np.int64)
    for t, (a, b) in enumerate(offsets):
        if b <= a:
            continue
        for k, (s, e) in enumerate(spans):
            if a >= s and b <= e:
                out[t] = k
                break
    return out


def phrase_scores(
    token_scores: NDArray[np.float32], token_phrase: NDArray[np.int64], n_phrases: int
) -> NDArray[np.float32]:
    """(Q, n_phrases) best token score of each phrase per query from (Q, T) token scores."""
    q = token_scores.shape[0]
    out = np.zeros((q, n_phrases), dtype=np.float32)
    t = min(token_scores.shape[1], len(token_phrase))
    for k in range(n_phrases):
        cols = np.nonzero(token_phrase[:t] == k)[0]
        if cols.size:
            out[:, k] = token_scores[:, cols].max(axis=1)
    return out


def cxcywh_to_xyxy(boxes: NDArray[np.float32], height: int, width: int) -> NDArray[np.float32]:
    """Normalised (cx, cy, w, h) boxes (N, 4) -> pixel (x0, y0, x1, y1) clipped to the image."""
    b = np.asarray(boxes, dtype=np.float32).reshape(-1, 4)
    cx, cy, w, h = b[:, 0] * width, b[:, 1] * height, b[:, 2] * width, b[:, 3] * height
    xyxy = np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=1)
    xyxy[:, [0, 2]] = np.clip(xyxy[:, [0, 2]], 0.0, float(width))
    xyxy[:, [1, 3]] = np.clip(xyxy[:, [1, 3]], 0.0, float(height))
    return xyxy.astype(np.float32)


def select_boxes(
    scores: NDArray[np.float32],
    xyxy: NDArray[np.float32],
    phrases: Sequence[str],
    threshold: float,
    nms_iou: float,
    max_boxes: int,
) -> list[Box]:
    """Queries (Q, n_phrases) scores and (Q, 4) boxes -> kept boxes, best first.

    Each query answers its best phrase; kept at ``score >= threshold`` with a non-empty box; then
    per-phrase non-maximum suppression at ``nms_iou`` and the best ``max_boxes``."""
    from torchvision.ops import batched_nms  # the models extra; imported with the adapters

    if scores.size == 0:
        return []
    best = scores.argmax(axis=1)
    score = scores[np.arange(len(best)), best]
    area = (xyxy[:, 2] - xyxy[:, 0]) * (xyxy[:, 3] - xyxy[:, 1])
    keep = np.nonzero((score >= threshold) & (area > 0.0))[0]
    if keep.size == 0:
        return []
    order = batched_nms(
        torch.from_numpy(xyxy[keep]).float(),
        torch.from_numpy(score[keep]).float(),
        torch.from_numpy(best[keep]),
        nms_iou,
    ).numpy()
    kept = keep[order[:max_boxes]]
    return [
        Box(tuple(float(v) for v in xyxy[i]), float(score[i]), phrases[int(best[i])])  # type: ignore[arg-type]
        for i in kept
    ]


def pixel_box(xyxy: tuple[float, float, float, float], height: int, width: int) -> tuple[int, int, int, int]:
    """Integer (x0, y0, x1, y1) covering a float box, inside the image, at least one pixel wide."""
    x0 = int(np.clip(np.floor(xyxy[0]), 0, width - 1))
    y0 = int(np.clip(np.floor(xyxy[1]), 0, height - 1))
    x1 = int(np.clip(np.ceil(xyxy[2]), x0 + 1, width))
    y1 = int(np.clip(np.ceil(xyxy[3]), y0 + 1, height))
    return x0, y0, x1, y1


class GroundedSam2Detector:
    """Open-vocabulary instances: Grounding DINO boxes + SAM 2 masks, from local weights."""

    name = "grounding-dino+sam2"

    def __init__(
        self,
        grounding_dino_dir: Path,
        sam2_dir: Path,
        device: str = "cpu",
        threshold: float = 0.25,
        nms_iou: float = 0.5,
        max_detections: int = 20,
        min_instance_px: int = 30,
        batch_size: int = 16,
    ) -> None:
        tf = transformers_module()
        self.device = resolve_device(device)
        self.threshold = threshold
        self.nms_iou = nms_iou
        self.max_detections = max_detections
        self.min_instance_px = min_instance_px
        self.batch_size = batch_size
        self.gd_processor = tf.AutoProcessor.from_pretrained(str(grounding_dino_dir), local_files_only=True)
        self.gd_model = tf.GroundingDinoForObjectDetection.from_pretrained(
            str(grounding_dino_dir), local_files_only=True
        )
        self.gd_model.to(self.device).eval()
        self.sam_processor = tf.Sam2Processor.from_pretrained(str(sam2_dir), local_files_only=True)
        self.sam_model = tf.Sam2Model.from_pretrained(str(sam2_dir), local_files_only=True)
        self.sam_model.to(self.device).eval()

    def detect(self, obs: Observation, phrases: Sequence[str]) -> list[Instance]:
        return self.detect_frames([obs.rgb], phrases)[0]

    def detect_frames(
        self, rgbs: Sequence[NDArray[np.uint8]], phrases: Sequence[str]
    ) -> list[list[Instance]]:
        """Instances of every frame (a list per frame, best first) for the same phrases."""
        frames = check_frames(rgbs)
        cleaned = clean_phrases(phrases)
        if not cleaned:
            return [[] for _ in frames]
        boxes = self.boxes(frames, build_prompt(cleaned))
        return [self._segment(rgb, bs) for rgb, bs in zip(frames, boxes, strict=True)]

    def boxes(self, frames: list[NDArray[np.uint8]], prompt: PhrasePrompt) -> list[list[Box]]:
        """Grounding DINO boxes per frame (batched over frames)."""
        h, w = frames[0].shape[:2]
        enc = self.gd_processor.tokenizer(prompt.text, return_offsets_mapping=True)
        token_phrase = token_phrase_index(np.asarray(enc["offset_mapping"], dtype=np.int64), prompt.spans)
        out: list[list[Box]] = []
        for sl in chunks(len(frames), self.batch_size):
            batch = frames[sl]
            inputs = self.gd_processor(images=batch, text=[prompt.text] * len(batch), return_tensors="pt")
            with torch.inference_mode():
                res = self.gd_model(**inputs.to(self.device))
            token_scores = torch.sigmoid(res.logits.float()).cpu().numpy()
            pred = res.pred_boxes.float().cpu().numpy()
            for i in range(len(batch)):
                scores = phrase_scores(token_scores[i], token_phrase, len(prompt.phrases))
                xyxy = cxcywh_to_xyxy(pred[i], h, w)
                out.append(
                    select_boxes(
                        scores, xyxy, prompt.phrases, self.threshold, self.nms_iou, self.max_detections
                    )
                )
        return out

    def masks(self, rgb: NDArray[np.uint8], boxes: Sequence[Box]) -> NDArray[np.bool_]:
        """SAM 2 masks bool (N, H, W), one per box prompt."""
        h, w = rgb.shape[:2]
        if not boxes:
            return np.zeros((0, h, w), dtype=bool)
        prompts = [[list(b.xyxy) for b in boxes]]
        inputs = self.sam_processor(images=[rgb], input_boxes=prompts, return_tensors="pt")
        with torch.inference_mode():
            res = self.sam_model(
                pixel_values=inputs["pixel_values"].to(self.device),
                input_boxes=inputs["input_boxes"].to(self.device),
                multimask_output=False,
            )
        masks = self.sam_processor.post_process_masks(
            res.pred_masks.float().cpu(), inputs["original_sizes"], binarize=True
        )[0]
        out: NDArray[np.bool_] = masks[:, 0].numpy().astype(bool)
        return out

    def _segment(self, rgb: NDArray[np.uint8], boxes: list[Box]) -> list[Instance]:
        h, w = rgb.shape[:2]
        masks = self.masks(rgb, boxes)
        out = []
        for box, mask in zip(boxes, masks, strict=True):
            if int(mask.sum()) < self.min_instance_px:
                continue
            out.append(
                Instance(
                    mask=mask,
                    score=float(np.clip(box.score, 0.0, 1.0)),
                    phrase=box.phrase,
                    label=box.phrase,
                    box_xyxy=pixel_box(box.xyxy, h, w),
                )
            )
        return out
