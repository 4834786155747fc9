"""Oracle backends: simulator depth and pose, and semantics from simulator instance labels.

Semantics are "oracle" only in what they see (the simulator's instance ids and their category,
room and attributes); the link from labels to the instruction's open-vocabulary phrases is made
by a real sentence embedder (:mod:`graph.perception.grounding`), with the detection-style score
and the Grounding DINO threshold (tab:hyperparams, 0.25).
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from graph.env import Observation
from graph.perception.camera import backproject
from graph.perception.emulated_depth import valid_depth
from graph.perception.grounding import LabelGrounder
from graph.perception.relevance import normalise_relevance
from graph.perception.types import GeometryResult, Instance, RelevanceMap

_TRAILING_NUMBER = re.compile(r"[\s_#-]*\d+$")


def clean_label(text: str) -> str:
    """'bedroom 2' -> 'bedroom', 'dining_table' -> 'dining table'."""
    return _TRAILING_NUMBER.sub("", str(text).replace("_", " ")).strip().lower()


def instance_label(info: Mapping[str, Any]) -> str:
    """The text a detector would be prompted with for an instance: its category."""
    return clean_label(str(info.get("category", "")))


def instance_room(info: Mapping[str, Any]) -> str:
    room = info.get("room", info.get("room_kind", ""))
    return clean_label(str(room)) if room is not None else ""


#: score factor of an instance none of whose attributes matches the colour or material a phrase
#: names ("the green painting" seen on a red one): below the detection threshold, as a detector
#: that reads colour would score it; an instance without attributes is not penalised
ATTRIBUTE_MISMATCH = 0.2


def attribute_words(instances: Mapping[int, Mapping[str, Any]]) -> frozenset[str]:
    """Every word of every instance attribute in the scene ("dark brown" -> dark, brown)."""
    out: set[str] = set()
    for info in instances.values():
        for a in info.get("attributes", ()) or ():
            out.update(str(a).lower().split())
    return frozenset(out)


def category_words(phrase: str, vocabulary: frozenset[str]) -> str:
    """The phrase without the attribute words of the scene ("white ceramic toilet" -> "toilet"):
    what is compared with the category labels. Colour and material are scored on their own by
    :func:`attribute_agreement`; left in, they pull the phrase's embedding away from its category
    (measured: 0.22 for "white ceramic toilet" against "toilet", below the 0.25 threshold)."""
    words = [w for w in phrase.split() if w.lower() not in vocabulary]
    return " ".join(words) if words else phrase


def attribute_agreement(phrase: str, info: Mapping[str, Any], vocabulary: frozenset[str]) -> float:
    """1 when the phrase names no known attribute word, the instance has none, or it has every
    word named; ATTRIBUTE_MISMATCH when it lacks one of them. A colour named that the instance does
    not have contradicts it even when a material named agrees ("the purple fabric bed" is not the
    blue fabric one), as it would for a person reading the phrase."""
    named = [w for w in phrase.lower().split() if w in vocabulary]
    have = {w for a in (info.get("attributes", ()) or ()) for w in str(a).lower().split()}
    if not named or not have:
        return 1.0
    return 1.0 if all(w in have for w in named) else ATTRIBUTE_MISMATCH


class OracleGeometry:
    """Simulator depth (metric), confidence 1 on valid pixels, simulator pose."""

    name = "oracle-geometry"

    def __init__(self, hfov_deg: float) -> None:
        self.hfov_deg = hfov_deg

    def reconstruct(self, obs: Observation, frame_index: int) -> GeometryResult:
        if obs.depth_m is None:
            raise ValueError("the oracle geometry backend needs simulator depth (Observation.depth_m)")
        depth = np.asarray(obs.depth_m, dtype=np.float32)
        valid = valid_depth(depth)
        depth = np.where(valid, depth, 0.0).astype(np.float32)
        points = backproject(depth, valid, self.hfov_deg)
        return GeometryResult(
            depth=depth,
            confidence=valid.astype(np.float32),
            points_cam=points,
            valid=valid,
            metric=True,
            T_cam_to_world=None if obs.T_cam_to_world is None else np.asarray(obs.T_cam_to_world, np.float64),
        )


class OracleSemantics:
    """Detection, image-text relevance and region answers from grounded simulator labels."""

    name = "oracle-semantics"

    def __init__(
        self,
        grounder: LabelGrounder,
        detection_threshold: float = 0.25,
        min_instance_px: int = 30,
        delta_x: float = 0.05,
    ) -> None:
        self.grounder = grounder
        self.detection_threshold = detection_threshold
        self.min_instance_px = min_instance_px
        self.delta_x = delta_x

    @staticmethod
    def _require(obs: Observation) -> NDArray[np.int32]:
        if obs.instance_ids is None:
            raise ValueError("oracle semantics need the simulator segmentation (Observation.instance_ids)")
        return np.asarray(obs.instance_ids)

    def detect(self, obs: Observation, phrases: Sequence[str]) -> list[Instance]:
        ids = self._require(obs)
        present, counts = np.unique(ids[ids >= 0], return_counts=True)
        big = [int(i) for i, n in zip(present, counts, strict=True) if n >= self.min_instance_px]
        labels = {i: instance_label(obs.instances.get(i, {})) for i in big}
        labels = {i: lab for i, lab in labels.items() if lab}
        if not labels or not phrases:
            return []
        best: dict[int, tuple[float, str]] = {}
        words = attribute_words(obs.instances)
        for phrase in phrases:
            scores = self.grounder.scores(category_words(phrase, words), labels.values())
            for i, lab in labels.items():
                s = scores.get(lab, 0.0) * attribute_agreement(phrase, obs.instances.get(i, {}), words)
                if s >= self.detection_threshold and s > best.get(i, (-1.0, ""))[0]:
                    best[i] = (s, phrase)
        out = []
        for i, (score, phrase) in sorted(best.items(), key=lambda kv: -kv[1][0]):
            mask = ids == i
            rows, cols = np.nonzero(mask)
            box = (int(cols.min()), int(rows.min()), int(cols.max()) + 1, int(rows.max()) + 1)
            out.append(Instance(mask=mask, score=float(score), phrase=phrase, label=labels[i], box_xyxy=box))
        return out

    def _pixel_scores(self, obs: Observation, text: str) -> NDArray[np.float64]:
        """Per-pixel max of the grounded score of the pixel's category and of its room."""
        ids = self._require(obs)
        present = [int(i) for i in np.unique(ids[ids >= 0])]
        cats = {i: instance_label(obs.instances.get(i, {})) for i in present}
        rooms = {i: instance_room(obs.instances.get(i, {})) for i in present}
        words = attribute_words(obs.instances)
        cat_scores = self.grounder.scores(category_words(text, words), [c for c in cats.values() if c])
        room_scores = self.grounder.scores(text, [r for r in rooms.values() if r])
        lut = np.zeros(int(ids.max()) + 2 if ids.size else 1, dtype=np.float64)
        for i in present:
            agree = attribute_agreement(text, obs.instances.get(i, {}), words)
            lut[i] = max(cat_scores.get(cats[i], 0.0) * agree, room_scores.get(rooms[i], 0.0))
        per_pixel: NDArray[np.float64] = np.where(ids >= 0, lut[np.clip(ids, 0, None)], 0.0)
        return per_pixel

    def relevance(self, obs: Observation, text: str, valid: NDArray[np.bool_] | None = None) -> RelevanceMap:
        return normalise_relevance(self._pixel_scores(obs, text), valid, self.delta_x)

    def region_probability(self, obs: Observation, region: str) -> float:
        """Grounded score of the rooms the labelled pixels belong to, averaged over the whole image
        with weights growing towards its bottom rows (nearer surfaces): the walls, floor and
        furniture around the agent decide, a doorway onto another room seen ahead does not."""
        ids = self._require(obs)
        h = ids.shape[0]
        labelled = ids >= 0
        if not labelled.any():
            return 0.0
        present = [int(i) for i in np.unique(ids[labelled])]
        rooms = {i: instance_room(obs.instances.get(i, {})) for i in present}
        scores = self.grounder.scores(region, [r for r in rooms.values() if r])
        lut = np.zeros(max(present) + 1, dtype=np.float64)
        for i in present:
            lut[i] = scores.get(rooms[i], 0.0)
        row_w = 0.25 + np.arange(h, dtype=np.float64) / max(1, h - 1)
        w = np.where(labelled, row_w[:, None], 0.0)
        p = float((lut[np.clip(ids, 0, None)] * w).sum() / w.sum())
        return float(np.clip(p, 0.0, 1.0))
