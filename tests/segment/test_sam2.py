"""SAM2 segmenter: a tiny randomly initialised Sam2Model saved to checkpoints/<name> and loaded through the real code.

Random weights give meaningless masks, so the filters are set permissively (IoU / stability 0, NMS off) and the
tests check the generator's mechanics: shapes, ordering, one embedding per image, prompt placement, errors.
"""

import math
import time

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("transformers")

from tea.segment.base import Segmenter, segments_from_entry, segments_to_entry  # noqa: E402
from tea.segment.sam2 import (  # noqa: E402
    Sam2Segmenter,
    Sam2WeightsNotFound,
    checkpoint_name,
    crop_boxes,
    mask_boxes,
    point_grid,
    remove_small_regions,
    resolve_dtype,
    resolve_sam2_weights,
    save_tiny_random_sam2,
    stability_score,
)
from tests.segment import field_frame  # noqa: E402

MODEL_ID = "test-org/sam2-tiny-random"
PERMISSIVE = dict(pred_iou_thresh=0.0, stability_score_thresh=0.0, box_nms_thresh=1.0, device="cpu", dtype="float32")


@pytest.fixture(scope="module")
def ckpt_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("ck") / "checkpoints"
    save_tiny_random_sam2(root / checkpoint_name(MODEL_ID))
    return root


@pytest.fixture(scope="module")
def frame():
    return field_frame(360, 640)


def _seg(ckpt_dir, **kw):
    return Sam2Segmenter(model=MODEL_ID, checkpoints_dir=str(ckpt_dir), **{**PERMISSIVE, **kw})


@pytest.mark.slow
def test_masks_from_tiny_model(ckpt_dir, frame):
    t0 = time.perf_counter()
    seg = _seg(ckpt_dir, points_per_side=8, points_per_batch=32)
    assert seg._loaded is None  # lazy
    segs = seg.segment(frame)
    assert time.perf_counter() - t0 < 60
    assert seg.loaded.path == ckpt_dir / "sam2-tiny-random"
    assert isinstance(seg, Segmenter)
    assert len(segs) >= 1
    for s in segs:
        assert s.mask.dtype == bool and s.mask.shape == (360, 640) and s.mask.any()
        assert 0.0 <= s.score <= 1.0
    areas = [s.area for s in segs]
    assert areas == sorted(areas, reverse=True)
    # NMS off and no filters: every non-empty mask of every prompt survives (8 x 8 points x 3 masks at most)
    assert len(segs) <= 8 * 8 * 3
    # results survive the cache format
    back = segments_from_entry(segments_to_entry(segs))
    assert all(np.array_equal(a.mask, b.mask) for a, b in zip(segs, back))


@pytest.mark.slow
def test_one_embedding_per_image_and_prompt_placement(ckpt_dir, frame):
    seg = _seg(ckpt_dir, points_per_side=4, points_per_batch=5).load()
    net = seg.loaded.model
    calls = {"embed": 0, "points": []}
    orig_embed, orig_forward = net.get_image_embeddings, net.forward

    def embed(*a, **k):
        calls["embed"] += 1
        return orig_embed(*a, **k)

    def forward(*a, **k):
        assert k.get("pixel_values") is None  # the decoder reuses the embedding
        calls["points"].append(k["input_points"].clone())
        return orig_forward(*a, **k)

    net.get_image_embeddings, net.forward = embed, forward
    try:
        seg.segment(frame)
    finally:
        del net.get_image_embeddings, net.forward
    assert calls["embed"] == 1
    assert len(calls["points"]) == math.ceil(16 / 5)  # batches of points_per_batch
    pts = torch.cat([p.view(-1, 2) for p in calls["points"]])
    size = net.config.prompt_encoder_config.image_size
    # grid centres in image pixels, mapped to the model's square frame (the processor resizes w and h separately)
    expect = point_grid(4) * np.array([640, 360]) * np.array([size / 640, size / 360])
    assert np.allclose(pts.numpy(), expect, atol=1e-4)


@pytest.mark.slow
def test_strict_filters_drop_random_masks(ckpt_dir, frame):
    # a random IoU head predicts ~0.5; SAM's defaults (0.8 / 0.95) should leave nothing, without errors
    segs = _seg(ckpt_dir, points_per_side=4, pred_iou_thresh=0.99).segment(frame)
    assert segs == []


@pytest.mark.slow
def test_crops_small_regions_and_max_masks(ckpt_dir, frame):
    seg = _seg(ckpt_dir, points_per_side=4, crop_n_layers=1, min_mask_region_area=500, box_nms_thresh=0.7, max_masks=3)
    segs = seg.segment(frame)
    assert 1 <= len(segs) <= 3
    assert all(s.mask.shape == (360, 640) for s in segs)


def test_missing_weights_error_names_path(tmp_path):
    seg = Sam2Segmenter(model="facebook/sam2.1-hiera-large", checkpoints_dir=str(tmp_path / "checkpoints"))
    with pytest.raises(Sam2WeightsNotFound) as e:
        seg.segment(np.zeros((36, 64, 3), np.uint8))
    msg = str(e.value)
    assert str((tmp_path / "checkpoints" / "sam2.1-hiera-large").resolve()) in msg
    assert "Hugging Face cache" in msg
    assert isinstance(e.value, FileNotFoundError)


def test_incomplete_checkpoint_folder(tmp_path):
    d = tmp_path / "sam2.1-hiera-tiny"
    d.mkdir()
    (d / "config.json").write_text("{}")  # config without weights
    with pytest.raises(Sam2WeightsNotFound, match="incomplete"):
        resolve_sam2_weights("facebook/sam2.1-hiera-tiny", tmp_path)


def test_model_as_folder(ckpt_dir):
    d = ckpt_dir / "sam2-tiny-random"
    assert resolve_sam2_weights(str(d), checkpoints_dir=None) == d


def test_config_key_without_loading(tmp_path):
    a = Sam2Segmenter(checkpoints_dir=str(tmp_path), device="cpu")
    assert a.config_key() == Sam2Segmenter(checkpoints_dir="elsewhere", device="cpu").config_key()
    assert a.config_key() != Sam2Segmenter(device="cpu", points_per_side=16).config_key()
    assert a.config_key() != Sam2Segmenter(device="cpu", dtype="bfloat16").config_key()
    assert a._loaded is None
    assert checkpoint_name("facebook/sam2.1-hiera-base-plus") == "sam2.1-hiera-base-plus"
    assert resolve_dtype("auto", "cpu") == "float32" and resolve_dtype("auto", "cuda:0") == "bfloat16"
    with pytest.raises(ValueError):
        resolve_dtype("int8")


# --------------------------------------------------------------------------- generator helpers


def test_point_grid():
    g = point_grid(4)
    assert g.shape == (16, 2)
    assert np.allclose(g[0], [0.125, 0.125]) and np.allclose(g[1], [0.375, 0.125]) and np.allclose(g[-1], [0.875] * 2)


def test_crop_boxes_cover_image():
    boxes = crop_boxes(360, 640, 2, 512 / 1500)
    assert boxes[0] == ((0, 0, 640, 360), 0)
    assert [layer for _, layer in boxes].count(1) == 4 and [layer for _, layer in boxes].count(2) == 16
    for layer in (1, 2):
        cover = np.zeros((360, 640), bool)
        for (x0, y0, x1, y1), lay in boxes:
            if lay == layer:
                assert 0 <= x0 < x1 <= 640 and 0 <= y0 < y1 <= 360
                cover[y0:y1, x0:x1] = True
        assert cover.all()


def test_stability_score():
    logits = torch.tensor([[[3.0, 0.5], [-0.5, -3.0]], [[-5.0, -5.0], [-5.0, -5.0]]])
    s = stability_score(logits, 0.0, 1.0)
    # first: >1 -> 1 px, >-1 -> 3 px; second: empty at both thresholds counts as stable
    assert torch.allclose(s, torch.tensor([1 / 3, 1.0]))


def test_mask_boxes():
    m = torch.zeros(3, 5, 7, dtype=torch.bool)
    m[0, 1:3, 2:6] = True
    m[1, 4, 0] = True
    b = mask_boxes(m)
    assert b.tolist() == [[2, 1, 5, 2], [0, 4, 0, 4], [0, 0, 0, 0]]


def test_remove_small_regions():
    m = np.zeros((20, 20), bool)
    m[2:12, 2:12] = True
    m[5, 5] = False  # 1-px hole
    m[16:18, 16:18] = True  # 4-px island
    filled, changed = remove_small_regions(m, 10, "holes")
    assert changed and filled[5, 5]
    cleaned, changed = remove_small_regions(filled, 10, "islands")
    assert changed and not cleaned[16:18, 16:18].any() and cleaned[2:12, 2:12].all()
    same, changed = remove_small_regions(cleaned, 10, "islands")
    assert not changed and np.array_equal(same, cleaned)


def test_missing_processor_config_is_clear(ckpt_dir, tmp_path):
    import shutil

    d = tmp_path / "sam2-tiny-random"
    shutil.copytree(ckpt_dir / "sam2-tiny-random", d)
    for f in ("processor_config.json", "preprocessor_config.json"):
        (d / f).unlink(missing_ok=True)
    with pytest.raises(Sam2WeightsNotFound, match="processor"):
        Sam2Segmenter(model=MODEL_ID, checkpoints_dir=str(tmp_path), device="cpu").load()


@pytest.mark.slow
def test_loads_video_format_checkpoint(ckpt_dir, tmp_path, frame):
    # hub SAM 2.1 repos may ship the video model's config/weights; the image model is a subset of it
    import json
    import shutil

    from transformers import Sam2VideoConfig, Sam2VideoModel

    src = ckpt_dir / "sam2-tiny-random"
    cfg = json.loads((src / "config.json").read_text())
    sub = {k: cfg[k] for k in ("vision_config", "prompt_encoder_config", "mask_decoder_config")}
    d = tmp_path / "sam2-tiny-video"
    Sam2VideoModel(Sam2VideoConfig(**sub)).save_pretrained(d)
    shutil.copy(src / "processor_config.json", d)
    seg = Sam2Segmenter(model="test-org/sam2-tiny-video", checkpoints_dir=str(tmp_path), **PERMISSIVE, points_per_side=2)
    segs = seg.segment(frame)
    assert len(segs) >= 1 and segs[0].mask.shape == (360, 640)


@pytest.mark.slow
def test_encoder_batched_across_threads_gives_the_same_masks(ckpt_dir):
    """Three episodes segmenting at once share one image-encoder call; masks equal encoding one by one."""
    import threading
    from concurrent.futures import ThreadPoolExecutor

    from tea.core.batching import EPISODES

    frames = [field_frame(360, 640, seed=s) for s in range(3)]
    alone = _seg(ckpt_dir, points_per_side=3, encoder_batch_size=1)
    ref = [alone.segment(f) for f in frames]
    seg = _seg(ckpt_dir, points_per_side=3, encoder_batch_size=8, encoder_max_wait_ms=30_000).load()
    barrier = threading.Barrier(3)

    def episode(f):
        with EPISODES.track():
            barrier.wait()  # all three in flight: the encoder batch goes as soon as all three crops are queued
            return seg.segment(f)

    with ThreadPoolExecutor(3) as pool:
        got = list(pool.map(episode, frames))
    stats = seg.encoder_scheduler().stats
    assert stats.batches == 1 and stats.sizes == {3: 1}
    for a, b in zip(ref, got):
        assert len(a) == len(b) > 0
        for sa, sb in zip(a, b):
            assert (sa.mask != sb.mask).mean() < 1e-3 and abs(sa.score - sb.score) < 1e-3
    assert seg._key_params() == alone._key_params()  # batching is not part of the segment cache key
