"""The models profile's adapters on tiny randomly initialised models built here (no weights exist
on these machines): loading from local directories only, pre/post-processing, shapes, dtypes,
ranges, batching, devices, errors. The real checkpoints have the same layout and code path."""

from __future__ import annotations

import importlib.util
import logging
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from graph.config import AgentConfig
from graph.env import Observation
from graph.perception.errors import MissingWeightsError, ProfileUnavailableError
from graph.perception.models import common
from graph.perception.models.blip2 import (
    Blip2Matcher,
    Blip2Region,
    Blip2Relevance,
    Blip2Vqa,
    dense_from_grid,
    tile_grid,
    yes_probability,
)
from graph.perception.models.cleandift import CleanDiftDescriptor, grid_pixels, input_size, sample_at_grid
from graph.perception.models.grounded_sam2 import (
    GroundedSam2Detector,
    build_prompt,
    clean_phrases,
    cxcywh_to_xyxy,
    phrase_scores,
    select_boxes,
    token_phrase_index,
)
from graph.perception.models.vggt import (
    VggtGeometry,
    confidence_unit,
    geometry_from_depth,
    vggt_input_hw,
)
from graph.perception.profiles import build_stack

os.environ["HF_HUB_OFFLINE"] = "1"  # nothing may be fetched; every load also says local_files_only
os.environ["TRANSFORMERS_OFFLINE"] = "1"

tf = pytest.importorskip("transformers")
diffusers = pytest.importorskip("diffusers")
pytest.importorskip("torchvision")

H, W = 48, 64
WORDS = ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]", ".", "?", ":", "a", "the", "red", "chair", "sofa"]
WORDS += ["table", "door", "kitchen", "bedroom", "is", "this", "photo", "taken", "inside", "question"]
WORDS += ["answer", "yes", "no", "of", "in"]


def _frame(seed: int) -> np.ndarray:
    """A structured test frame: a colour gradient with two rectangles."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:H, 0:W]
    img = np.stack([xx * 255 // W, yy * 255 // H, np.full((H, W), 90)], axis=-1).astype(np.uint8)
    img[8:30, 5:25] = rng.integers(0, 255, 3)
    img[20:44, 35:60] = rng.integers(0, 255, 3)
    return img


def _tokenizer(tmp: Path) -> Any:
    tmp.mkdir(parents=True, exist_ok=True)
    vocab = tmp / "vocab.txt"
    vocab.write_text("\n".join(WORDS) + "\n")
    return tf.BertTokenizer(str(vocab))


def _bert(vocab: int) -> Any:
    return tf.BertConfig(
        vocab_size=vocab,
        hidden_size=32,
        num_hidden_layers=1,
        num_attention_heads=2,
        intermediate_size=37,
        max_position_embeddings=64,
    )


def _make_grounding_dino(path: Path) -> None:
    backbone = tf.SwinConfig(
        window_size=7,
        embed_dim=8,
        depths=[1, 1, 1, 1],
        num_heads=[1, 1, 1, 1],
        image_size=64,
        out_features=["stage2", "stage3", "stage4"],
        out_indices=[2, 3, 4],
    )
    cfg = tf.GroundingDinoConfig(
        backbone_config=backbone,
        text_config=_bert(len(WORDS)),
        d_model=32,
        num_queries=12,
        encoder_layers=1,
        decoder_layers=2,
        encoder_ffn_dim=32,
        decoder_ffn_dim=32,
        encoder_attention_heads=2,
        decoder_attention_heads=2,
        encoder_n_points=2,
        decoder_n_points=2,
        max_text_len=32,
    )
    torch.manual_seed(0)
    tf.GroundingDinoForObjectDetection(cfg).save_pretrained(path)
    image_processor = tf.GroundingDinoImageProcessor(size={"shortest_edge": 96, "longest_edge": 128})
    tf.GroundingDinoProcessor(
        image_processor=image_processor, tokenizer=_tokenizer(path / "tok")
    ).save_pretrained(path)


def _make_sam2(path: Path) -> None:
    hiera = tf.Sam2HieraDetConfig(
        hidden_size=8,
        image_size=[64, 64],
        blocks_per_stage=[1, 1, 2, 1],
        embed_dim_per_stage=[8, 16, 32, 64],
        num_attention_heads_per_stage=[1, 1, 1, 1],
        window_size_per_stage=[4, 4, 2, 2],
        global_attention_blocks=[3],
        window_positional_embedding_background_size=[2, 2],
    )
    vision = tf.Sam2VisionConfig(
        backbone_config=hiera,
        backbone_channel_list=[64, 32, 16, 8],
        backbone_feature_sizes=[[16, 16], [8, 8], [4, 4]],
        fpn_hidden_size=32,
    )
    cfg = tf.Sam2Config(
        vision_config=vision,
        prompt_encoder_config=tf.Sam2PromptEncoderConfig(
            hidden_size=32, image_size=64, patch_size=16, mask_input_channels=4
        ),
        mask_decoder_config=tf.Sam2MaskDecoderConfig(
            hidden_size=32, mlp_dim=64, num_attention_heads=2, iou_head_hidden_dim=32
        ),
    )
    torch.manual_seed(0)
    tf.Sam2Model(cfg).save_pretrained(path)
    image_processor = tf.Sam2ImageProcessor(
        size={"height": 64, "width": 64}, mask_size={"height": 16, "width": 16}
    )
    tf.Sam2Processor(image_processor=image_processor).save_pretrained(path)


def _text_config(kind: str) -> Any:
    if kind == "t5":  # encoder-decoder language model (the flan-t5 BLIP-2 checkpoints)
        return tf.T5Config(
            vocab_size=len(WORDS) + 1,
            d_model=32,
            d_kv=8,
            d_ff=37,
            num_layers=1,
            num_decoder_layers=1,
            num_heads=2,
            decoder_start_token_id=0,
            pad_token_id=0,
        )
    return tf.OPTConfig(  # decoder-only language model (the opt BLIP-2 checkpoints)
        vocab_size=len(WORDS) + 1,
        hidden_size=32,
        num_hidden_layers=1,
        ffn_dim=37,
        num_attention_heads=2,
        max_position_embeddings=64,
        word_embed_proj_dim=32,
    )


def _blip2_config(image_token_index: int | None, text: str = "opt") -> Any:
    return tf.Blip2Config(
        vision_config=tf.Blip2VisionConfig(
            hidden_size=32,
            intermediate_size=37,
            num_hidden_layers=1,
            num_attention_heads=2,
            image_size=32,
            patch_size=8,
        ),
        qformer_config=tf.Blip2QFormerConfig(
            vocab_size=len(WORDS) + 1,
            hidden_size=32,
            num_hidden_layers=2,
            num_attention_heads=2,
            intermediate_size=37,
            encoder_hidden_size=32,
            max_position_embeddings=64,
            use_qformer_text_input=True,
        ),
        text_config=_text_config(text),
        num_query_tokens=4,
        image_text_hidden_size=16,
        image_token_index=image_token_index,
    )


def _make_blip2_itm(path: Path) -> None:
    torch.manual_seed(0)
    tf.Blip2ForImageTextRetrieval(_blip2_config(None)).save_pretrained(path)
    image_processor = tf.BlipImageProcessor(size={"height": 32, "width": 32})
    tf.Blip2Processor(image_processor=image_processor, tokenizer=_tokenizer(path / "tok")).save_pretrained(
        path
    )


def _make_blip2_vqa(path: Path, text: str = "opt") -> None:
    tok = _tokenizer(path / "tok")
    image_processor = tf.BlipImageProcessor(size={"height": 32, "width": 32})
    processor = tf.Blip2Processor(image_processor=image_processor, tokenizer=tok, num_query_tokens=4)
    torch.manual_seed(0)
    model = tf.Blip2ForConditionalGeneration(_blip2_config(tok.convert_tokens_to_ids("<image>"), text))
    model.save_pretrained(path)
    processor.save_pretrained(path)


def _make_cleandift(path: Path) -> None:
    torch.manual_seed(0)
    diffusers.UNet2DConditionModel(
        sample_size=8,
        block_out_channels=(8, 16),
        layers_per_block=1,
        down_block_types=("CrossAttnDownBlock2D", "DownBlock2D"),
        up_block_types=("UpBlock2D", "CrossAttnUpBlock2D"),
        cross_attention_dim=8,
        attention_head_dim=2,
        norm_num_groups=4,
        use_linear_projection=True,
    ).save_pretrained(path / "unet")
    diffusers.AutoencoderKL(
        block_out_channels=(8, 8),
        latent_channels=4,
        norm_num_groups=4,
        layers_per_block=1,
        down_block_types=("DownEncoderBlock2D", "DownEncoderBlock2D"),
        up_block_types=("UpDecoderBlock2D", "UpDecoderBlock2D"),
        sample_size=16,
    ).save_pretrained(path / "vae")


@pytest.fixture(scope="module")
def dirs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("tiny_models")
    makers = {
        "grounding_dino_dir": _make_grounding_dino,
        "sam2_dir": _make_sam2,
        "blip2_dir": _make_blip2_itm,
        "blip2_vqa_dir": _make_blip2_vqa,
        "blip2_vqa_t5_dir": lambda p: _make_blip2_vqa(p, "t5"),
        "cleandift_dir": _make_cleandift,
    }
    out = {}
    for key, make in makers.items():
        out[key] = root / key
        make(out[key])
    out["vggt_dir"] = root / "vggt_dir"
    out["vggt_dir"].mkdir()
    return out


@pytest.fixture(scope="module")
def detector(dirs: dict[str, Path]) -> GroundedSam2Detector:
    # threshold 0: a random model's scores are arbitrary; the real default is 0.25
    return GroundedSam2Detector(
        dirs["grounding_dino_dir"], dirs["sam2_dir"], threshold=0.0, min_instance_px=1
    )


@pytest.fixture(scope="module")
def matcher(dirs: dict[str, Path]) -> Blip2Matcher:
    return Blip2Matcher(dirs["blip2_dir"], batch_size=7)


# ---- common -----------------------------------------------------------------------------------


def test_weight_dir_errors_name_the_key_and_path(tmp_path: Path) -> None:
    with pytest.raises(MissingWeightsError, match=r"backends\.sam2_dir is not set"):
        common.weight_dir(None, "sam2_dir")
    with pytest.raises(MissingWeightsError, match=r"backends\.vggt_dir") as err:
        common.weight_dir(tmp_path / "absent", "vggt_dir")
    assert str(tmp_path / "absent") in str(err.value)
    assert common.weight_dir(tmp_path, "vggt_dir") == tmp_path


def test_devices() -> None:
    assert common.resolve_device("cpu").type == "cpu"
    assert common.resolve_device("auto").type == ("cuda" if torch.cuda.is_available() else "cpu")
    if not torch.cuda.is_available():
        with pytest.raises(ProfileUnavailableError, match="CUDA is not available"):
            common.resolve_device("cuda:0")
    with pytest.raises(ProfileUnavailableError):
        common.resolve_device("tpu")
    with pytest.raises(ValueError):
        AgentConfig.model_validate({"backends": {"device": "gpu"}})


def test_frame_checks() -> None:
    with pytest.raises(ValueError, match="at least one"):
        common.check_frames([])
    with pytest.raises(ValueError, match="uint8"):
        common.check_frames([np.zeros((4, 4, 3), np.float32)])
    with pytest.raises(ValueError, match="one size"):
        common.check_frames([np.zeros((4, 4, 3), np.uint8), np.zeros((4, 5, 3), np.uint8)])
    assert [(s.start, s.stop) for s in common.chunks(5, 2)] == [(0, 2), (2, 4), (4, 5)]


# ---- Grounding DINO + SAM 2 -------------------------------------------------------------------


def test_prompt_and_token_mapping() -> None:
    assert clean_phrases(["Red Sofa", "chair.", "", "red  sofa"]) == ["red sofa", "chair"]
    prompt = build_prompt(["red sofa", "chair"])
    assert prompt.text == "red sofa. chair."
    assert [prompt.text[a:b] for a, b in prompt.spans] == ["red sofa", "chair"]
    # [CLS] red sofa . chair . [SEP]
    offsets = np.array([[0, 0], [0, 3], [4, 8], [8, 9], [10, 15], [15, 16], [0, 0]])
    idx = token_phrase_index(offsets, prompt.spans)
    assert idx.tolist() == [-1, 0, 0, -1, 1, -1, -1]
    tokens = np.array([[0.1, 0.2, 0.9, 0.5, 0.3, 0.8, 0.7]], np.float32)
    np.testing.assert_allclose(phrase_scores(tokens, idx, 2), [[0.9, 0.3]])


def test_box_conversion_and_selection() -> None:
    xyxy = cxcywh_to_xyxy(np.array([[0.5, 0.5, 0.5, 0.5], [0.0, 0.0, 0.4, 0.4]], np.float32), 40, 80)
    np.testing.assert_allclose(xyxy, [[20, 10, 60, 30], [0, 0, 16, 8]])
    boxes = np.array(
        [[0, 0, 10, 10], [1, 1, 10, 10], [0, 0, 10, 10], [20, 20, 30, 30], [5, 5, 5, 9]], np.float32
    )
    scores = np.array([[0.9, 0.1], [0.8, 0.0], [0.2, 0.7], [0.1, 0.2], [0.95, 0.0]], np.float32)
    kept = select_boxes(scores, boxes, ["sofa", "chair"], 0.25, 0.5, 10)
    # query 1 is suppressed by query 0 (same phrase, IoU 0.81), 3 is below threshold, 4 has no area
    assert [(b.phrase, round(b.score, 2)) for b in kept] == [("sofa", 0.9), ("chair", 0.7)]
    assert len(select_boxes(scores, boxes, ["sofa", "chair"], 0.25, 0.5, 1)) == 1


def test_detector_prompt_tokens_match_the_processor(detector: GroundedSam2Detector) -> None:
    prompt = build_prompt(["red sofa", "chair"])
    ids = detector.gd_processor(images=[_frame(0)], text=[prompt.text], return_tensors="pt")["input_ids"][0]
    assert ids.tolist() == detector.gd_processor.tokenizer(prompt.text)["input_ids"]


def test_box_conversion_matches_the_library_post_processing(detector: GroundedSam2Detector) -> None:
    prompt = build_prompt(["red sofa", "chair"])
    inputs = detector.gd_processor(images=[_frame(0)], text=[prompt.text], return_tensors="pt")
    with torch.inference_mode():
        out = detector.gd_model(**inputs)
    ref = detector.gd_processor.post_process_grounded_object_detection(
        out, inputs["input_ids"], threshold=0.0, text_threshold=0.0, target_sizes=[(H, W)]
    )[0]
    ours = cxcywh_to_xyxy(out.pred_boxes[0].numpy(), H, W)
    # the library does not clip to the image; compare where its boxes are inside
    lib = ref["boxes"].numpy()
    inside = (lib[:, 0] >= 0) & (lib[:, 1] >= 0) & (lib[:, 2] <= W) & (lib[:, 3] <= H)
    assert inside.any()
    np.testing.assert_allclose(ours[inside], lib[inside], atol=1e-3)
    np.testing.assert_allclose(ours, np.clip(lib, 0, [W, H, W, H]), atol=1e-3)


def test_detector_instances(detector: GroundedSam2Detector, monkeypatch: pytest.MonkeyPatch) -> None:
    frames = [_frame(1), _frame(2)]
    phrases = ["red sofa", "chair"]
    batched = detector.detect_frames(frames, phrases)
    assert len(batched) == 2
    assert any(batched), "threshold 0 must keep boxes"
    for frame_instances, frame in zip(batched, frames, strict=True):
        single = detector.detect(Observation(rgb=frame), phrases)
        assert [(i.phrase, i.box_xyxy) for i in single] == [(i.phrase, i.box_xyxy) for i in frame_instances]
        assert len(frame_instances) <= detector.max_detections
        for inst, one in zip(frame_instances, single, strict=True):
            assert inst.mask.dtype == np.bool_ and inst.mask.shape == (H, W) and inst.mask.any()
            assert 0.0 <= inst.score <= 1.0 and inst.score == pytest.approx(one.score, abs=1e-4)
            assert np.array_equal(inst.mask, one.mask)
            assert inst.phrase in phrases
            x0, y0, x1, y1 = inst.box_xyxy
            assert 0 <= x0 < x1 <= W and 0 <= y0 < y1 <= H
        scores = [i.score for i in frame_instances]
        assert scores == sorted(scores, reverse=True)
    assert detector.detect_frames(frames, []) == [[], []]
    monkeypatch.setattr(detector, "threshold", 1.01)  # no sigmoid score reaches it
    assert detector.detect_frames(frames, phrases) == [[], []]


# ---- BLIP-2 -----------------------------------------------------------------------------------


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 90), st.integers(1, 90), st.integers(1, 40), st.integers(1, 100))
def test_tile_grid_covers_the_image(h: int, w: int, region: int, tile: int) -> None:
    g = tile_grid(h, w, region, tile)
    rows, cols = g.grid_shape
    assert rows == -(-h // region) and cols == -(-w // region) and len(g.crops) == rows * cols
    for k, (y0, y1, x0, x1) in enumerate(g.crops):
        assert 0 <= y0 < y1 <= h and 0 <= x0 < x1 <= w
        assert (y1 - y0, x1 - x0) == (min(tile, h), min(tile, w))
        i, j = divmod(k, cols)
        # the crop contains its region's centre
        assert y0 <= (i * region + min((i + 1) * region, h)) / 2 <= y1
        assert x0 <= (j * region + min((j + 1) * region, w)) / 2 <= x1


def test_dense_grid_interpolation_and_yes_probability() -> None:
    grid = np.arange(12, dtype=np.float32).reshape(3, 4)
    dense = dense_from_grid(grid, 30, 40)  # regions of 10 px: centres at pixel coordinate 4.5 + 10 k
    assert dense.shape == (30, 40) and dense.dtype == np.float32
    # around the centre of region (1, 1), and halfway between regions (1, 0) and (1, 1)
    assert dense[14:16, 14:16].mean() == pytest.approx(5.0, abs=1e-5)
    assert dense[14:16, 9:11].mean() == pytest.approx(4.5, abs=1e-5)
    assert dense[0, 0] == pytest.approx(0.0) and dense[-1, -1] == pytest.approx(11.0)
    assert np.all(np.diff(dense, axis=1) >= -1e-6)
    np.testing.assert_allclose(dense_from_grid(np.full((2, 2), 0.3), 7, 9), 0.3, atol=1e-6)
    p = yes_probability(np.array([[0.0, 0.0], [2.0, 0.0], [-1000.0, 1000.0]]))
    np.testing.assert_allclose(p, [0.5, 1 / (1 + np.exp(-2.0)), 0.0], atol=1e-12)


def test_blip2_relevance(matcher: Blip2Matcher) -> None:
    rel = Blip2Relevance(matcher, region_px=16, tile_px=24, delta_x=0.0)
    frames = [_frame(3), _frame(4)]
    raws = rel.raw_relevance_frames(frames, "a red chair")
    assert len(raws) == 2
    for raw in raws:
        assert raw.shape == (H, W) and raw.dtype == np.float32
        assert raw.min() >= 0.0 and raw.max() <= 1.0 and raw.std() > 0.0
    valid = np.ones((H, W), bool)
    valid[:, :8] = False
    maps = rel.relevance_frames(frames, "a red chair", [valid, None])
    single = rel.relevance(Observation(rgb=frames[0]), "a red chair", valid)
    np.testing.assert_allclose(maps[0].values, single.values, atol=1e-4)
    m = maps[0]
    assert m.values.dtype == np.float32 and m.reliability == 1.0
    assert m.values[valid].min() == pytest.approx(0.0) and m.values[valid].max() == pytest.approx(1.0)
    assert not m.values[~valid].any()
    # the range check zeroes a map whose range is below delta_x
    flat = Blip2Relevance(matcher, region_px=16, tile_px=24, delta_x=1.0).relevance(
        Observation(rgb=frames[0]), "a"
    )
    assert flat.reliability == 0.0 and not flat.values.any()
    assert rel.relevance(Observation(rgb=frames[0]), "  ").reliability == 0.0


def test_blip2_region_answers(dirs: dict[str, Path], matcher: Blip2Matcher) -> None:
    vqa = Blip2Vqa(dirs["blip2_vqa_dir"])
    vqa_t5 = Blip2Vqa(dirs["blip2_vqa_t5_dir"])
    assert not vqa.encoder_decoder and vqa_t5.encoder_decoder
    assert vqa.answer_ids == vqa_t5.answer_ids == (WORDS.index("yes"), WORDS.index("no"))
    frames = [_frame(5), _frame(6), _frame(7)]
    question = "Question: is this photo taken inside a {region}? Answer:"
    for region in (
        Blip2Region(matcher, vqa, question, "{region}"),
        Blip2Region(matcher, vqa_t5, question, "{region}"),
        Blip2Region(matcher, None, "{region}?", "a photo taken inside a {region}"),
    ):
        batched = region.region_probability_frames(frames, "kitchen")
        singles = [region.region_probability(Observation(rgb=f), "kitchen") for f in frames]
        np.testing.assert_allclose(batched, singles, atol=1e-5)
        assert all(0.0 <= p <= 1.0 for p in batched)
        assert region.region_probability(Observation(rgb=frames[0]), " ") == 0.0
    with pytest.raises(ValueError, match="region_question"):
        Blip2Region(matcher, vqa, "no placeholder", "{region}")


# ---- CleanDIFT --------------------------------------------------------------------------------


def test_grid_sampling_hits_pixel_centres() -> None:
    # a feature map that is a linear ramp in image coordinates: value = pixel column (+0.5 centre)
    h, w, stride = 20, 36, 4
    fh, fw = 5, 9  # each feature cell covers 4x4 pixels
    cols_centre = (np.arange(fw) + 0.5) * (w / fw) - 0.5
    ramp = torch.tensor(np.tile(cols_centre, (fh, 1)), dtype=torch.float32)[None, None]
    out = sample_at_grid(ramp, (h, w), stride)[0, 0].numpy()
    pix = grid_pixels(w, stride)
    inner = (pix >= cols_centre[0]) & (pix <= cols_centre[-1])
    np.testing.assert_allclose(out[0, inner], pix[inner], atol=1e-4)
    assert out.shape == (-(-h // stride), -(-w // stride))
    assert input_size(224, 224, 768, 64) == (768, 768)
    assert input_size(480, 640, 512, 64) == (384, 512)


def test_cleandift_descriptor(dirs: dict[str, Path]) -> None:
    desc = CleanDiftDescriptor(dirs["cleandift_dir"], image_px=64, up_blocks=(0, 1), stride=4, batch_size=1)
    frames = [_frame(8), _frame(9)]
    maps = desc.describe_frames(frames)
    single = desc.describe(frames[1])
    for m in maps:
        assert m.features.shape == (H // 4, W // 4, 16 + 8) and m.features.dtype == np.float32
        np.testing.assert_allclose(np.linalg.norm(m.features, axis=-1), 1.0, atol=1e-5)
        assert m.stride == 4 and m.image_shape == (H, W)
    np.testing.assert_allclose(maps[1].features, single.features, atol=1e-5)
    assert not np.allclose(maps[0].features, maps[1].features, atol=1e-3)
    # the descriptors feed registration filtering: at_pixels reads them at pixel coordinates
    assert maps[0].at_pixels(np.array([[0.0, 0.0], [W - 1.0, H - 1.0]])).shape == (2, 24)
    with pytest.raises(ValueError, match="up-blocks"):
        CleanDiftDescriptor(dirs["cleandift_dir"], up_blocks=(5,))


# ---- VGGT -------------------------------------------------------------------------------------


class _VggtContract(torch.nn.Module):
    """Stands in for VGGT (not installable here) with its input/output contract: images (B, S, 3, H, W)
    in [0, 1] -> depth (B, S, H, W, 1) and depth_conf (B, S, H, W) >= 1. Depth is 1 + 2 * red."""

    def forward(self, images: torch.Tensor) -> dict[str, torch.Tensor]:
        assert images.ndim == 5 and images.shape[-1] == 518 and images.shape[-2] % 14 == 0
        depth = 1.0 + 2.0 * images[:, :, 0]
        return {"depth": depth[..., None], "depth_conf": 1.0 + torch.exp(images[:, :, 1] * 0.0)}


def test_vggt_pre_and_post_processing() -> None:
    assert vggt_input_hw(224, 224) == (518, 518)
    assert vggt_input_hw(480, 640) == (392, 518)
    np.testing.assert_allclose(confidence_unit(np.array([1.0, 2.0, 4.0, np.nan, 0.5])), [0, 0.5, 0.75, 0, 0])
    depth = np.full((4, 6), 2.0, np.float32)
    depth[0, 0] = 0.0
    geo = geometry_from_depth(depth, np.full((4, 6), 2.0), hfov_deg=90.0)
    assert not geo.metric and geo.T_cam_to_world is None
    assert not geo.valid[0, 0] and geo.valid.sum() == 23 and geo.confidence[0, 0] == 0.0
    np.testing.assert_allclose(geo.points_cam[geo.valid][:, 2], -2.0, atol=1e-6)  # camera looks along -z
    x = geo.points_cam[1, :, 0]
    assert np.all(np.diff(x) > 0)  # x grows to the right
    y = geo.points_cam[:, 1, 1]
    assert np.all(np.diff(y) < 0)  # y up: rows further down are lower


def test_vggt_adapter_contract(dirs: dict[str, Path]) -> None:
    geo = VggtGeometry(dirs["vggt_dir"], hfov_deg=90.0, loader=lambda _p: _VggtContract())
    a, b = _frame(10), _frame(11)
    out = geo.reconstruct_frames([a, b])
    one = geo.reconstruct(Observation(rgb=b), 0)
    np.testing.assert_allclose(out[1].depth, one.depth, atol=1e-5)
    for g, frame in zip(out, (a, b), strict=True):
        assert g.depth.shape == (H, W) and g.points_cam.shape == (H, W, 3) and g.valid.all()
        np.testing.assert_allclose(g.confidence, 0.5, atol=1e-6)
        # the depth follows the red channel after resizing there and back (smooth areas)
        expect = 1.0 + 2.0 * frame[..., 0].astype(np.float32) / 255.0
        assert np.median(np.abs(g.depth - expect)) < 0.02


def test_vggt_and_cleandift_feed_our_geometry_pipeline(dirs: dict[str, Path]) -> None:
    from graph.perception.pipeline import GeometryPipeline

    cfg = AgentConfig()
    geo = VggtGeometry(dirs["vggt_dir"], cfg.camera.hfov_deg, loader=lambda _p: _VggtContract())
    desc = CleanDiftDescriptor(dirs["cleandift_dir"], image_px=64, stride=4)
    pipe = GeometryPipeline(cfg, geo, desc)
    for t, seed in enumerate((13, 14)):
        frame = pipe.process(Observation(rgb=_frame(seed)), t)
        # scale-free depth in the working unit, CleanDIFT descriptors for the registration filter;
        # the stand-in's geometry is not a real scene, so registration may fail, as a flag, not a crash
        assert frame.error is None, frame.error
        assert frame.descriptors is not None and frame.descriptors.features.shape[:2] == (H // 4, W // 4)
        assert frame.depth.shape == (H, W) and frame.valid.all() and frame.scale > 0.0
        assert t == 0 or frame.registration is not None


def test_vggt_missing_package_is_a_clear_error(dirs: dict[str, Path]) -> None:
    if importlib.util.find_spec("vggt") is not None:
        pytest.skip("vggt is installed here")
    geo = VggtGeometry(dirs["vggt_dir"], hfov_deg=90.0)
    with pytest.raises(ProfileUnavailableError, match="not on PyPI"):
        geo.reconstruct(Observation(rgb=_frame(0)), 0)


# ---- the profile ------------------------------------------------------------------------------


def test_build_stack_models_profile(dirs: dict[str, Path], caplog: pytest.LogCaptureFixture) -> None:
    base = AgentConfig()
    weights = {k: str(v) for k, v in dirs.items() if k in type(base.backends).model_fields}
    backends = type(base.backends).model_validate(
        {**base.backends.model_dump(), "profile": "models", "cleandift_image_px": 64, **weights}
    )
    perception = base.perception.model_copy(update={"detection_threshold": 0.0, "delta_x": 0.0})
    cfg = base.model_copy(update={"backends": backends, "perception": perception})
    with caplog.at_level(logging.WARNING, logger="graph.perception.models"):
        stack = build_stack(cfg)
    vggt_missing = importlib.util.find_spec("vggt") is None
    assert ("vggt package is missing" in caplog.text) == vggt_missing
    assert stack.profile == "models" and not stack.needs_segmentation and stack.uses_odometry
    obs = Observation(rgb=_frame(12))
    instances = stack.detect(obs, ["chair", "red sofa"])
    assert all(i.mask.shape == (H, W) and i.mask.dtype == np.bool_ for i in instances)
    rel = stack.relevance(obs, "walk to the red sofa")
    assert rel.values.shape == (H, W) and 0.0 <= rel.values.min() <= rel.values.max() <= 1.0
    p = stack.region_probability(obs, "kitchen")
    assert 0.0 <= p <= 1.0 and stack.region.name == "blip2-vqa"
    assert stack.descriptor.describe(obs.rgb).features.shape[:2] == (H // 4, W // 4)
    if vggt_missing:
        frame = stack.geometry.process(obs, 0)  # VGGT is not installed here: a failed frame, no crash
        assert frame.error is not None and "vggt" in frame.error.lower() and not frame.fusion_ok
    missing = cfg.model_copy(
        update={"backends": backends.model_copy(update={"sam2_dir": str(dirs["vggt_dir"] / "x")})}
    )
    with pytest.raises(MissingWeightsError, match="sam2_dir"):
        build_stack(missing)
