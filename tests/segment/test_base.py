import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tea.segment.base import (
    Segmenter,
    SegmenterBase,
    check_image,
    make_config_key,
    pack_segments,
    sort_segments,
    unpack_segments,
)
from tea.types import Segment

ROOT = Path(__file__).resolve().parents[2]


def _segs(h=37, w=53, n=4, seed=0):
    rng = np.random.default_rng(seed)
    return [
        Segment(mask=rng.random((h, w)) < 0.3, score=float(rng.random()), label=(None if i % 2 else f"c{i}"))
        for i in range(n)
    ]


def test_pack_roundtrip_odd_shape():
    segs = _segs()
    data = pack_segments(segs)
    assert isinstance(data, bytes)
    back = unpack_segments(data)
    assert len(back) == len(segs)
    for a, b in zip(segs, back):
        assert b.mask.dtype == bool and b.mask.shape == a.mask.shape
        assert np.array_equal(a.mask, b.mask)
        assert b.score == a.score and b.label == a.label
    back[0].mask[0, 0] = not back[0].mask[0, 0]  # writable


def test_pack_empty_and_compact():
    assert unpack_segments(pack_segments([])) == []
    big = [Segment(mask=np.zeros((360, 640), bool)) for _ in range(20)]
    big[0].mask[100:200, 100:300] = True
    assert len(pack_segments(big)) < 20_000  # bit-packed and compressed, not 20 x 230 kB


def test_pack_rejects_mixed_shapes():
    with pytest.raises(ValueError):
        pack_segments([Segment(np.zeros((4, 4), bool)), Segment(np.zeros((4, 5), bool))])


def test_config_key_stable():
    a = make_config_key("x", 1, {"b": 0.1, "a": [1, 2], "c": None})
    b = make_config_key("x", 1, {"c": None, "a": [1, 2], "b": 0.1})
    assert a == b and a.startswith("x/v1:")
    assert make_config_key("x", 2, {"b": 0.1, "a": [1, 2], "c": None}) != a


def test_check_image():
    check_image(np.zeros((2, 3, 3), np.uint8))
    for bad in (np.zeros((2, 3), np.uint8), np.zeros((2, 3, 4), np.uint8), np.zeros((2, 3, 3), np.float32)):
        with pytest.raises(ValueError):
            check_image(bad)


def test_sort_and_default_batch():
    class Two(SegmenterBase):
        name = "two"

        def _segment(self, image):
            h, w = image.shape[:2]
            small = np.zeros((h, w), bool)
            small[0, 0] = True
            return sort_segments([Segment(small, 0.9), Segment(~small, 0.1)])

        def _key_params(self):
            return {}

    seg = Two()
    assert isinstance(seg, Segmenter)
    out = seg.segment_batch([np.zeros((4, 4, 3), np.uint8)] * 3)
    assert len(out) == 3 and [s.area for s in out[0]] == [15, 1]


def test_import_is_light():
    code = (
        "import sys, tea.segment.base, tea.segment.sam2, tea.segment.superpixel, tea.segment.zone\n"
        "heavy = [m for m in ('torch', 'transformers', 'cv2', 'torchvision') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


@pytest.mark.parametrize("name", ["sam2", "superpixel", "zone"])
def test_yaml_instantiates(name, monkeypatch, tmp_path):
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    monkeypatch.setenv("TEA_CHECKPOINTS", str(tmp_path))
    raw = OmegaConf.load(ROOT / "conf" / "segmenter" / f"{name}.yaml")
    # the zone segmenter reads the alarming zone of the main config (${tea.t_z} ...): give it one
    cfg = OmegaConf.merge({"tea": {"t_z": 0.32, "b_z": 0.4, "h_z": 0.1}}, {"segmenter": raw}).segmenter
    seg = instantiate(cfg)  # sam2 does not load weights here: loading is lazy
    assert seg.name == name
    assert isinstance(seg, Segmenter)
    assert isinstance(seg.config_key(), str)
    if name == "sam2":
        assert seg.checkpoints_dir == str(tmp_path) and seg._loaded is None
    # every constructor parameter is spelled out in the YAML
    import inspect

    params = set(inspect.signature(type(seg).__init__).parameters) - {"self"}
    assert params == set(k for k in cfg if k != "_target_")


def test_format_2_reads_areas_and_zone_rows_without_inflating_masks_and_rejects_damage():
    import zlib

    from tea.draw_pool import overlay_job
    from tea.segment.base import StoredSegment, stream_mask

    rng = np.random.default_rng(8)
    segs = [Segment(rng.random((45, 70)) < p, score=p, label=str(p)) for p in (0.1, 0.5, 0.9)]
    data = pack_segments(segs)
    assert data[:8] == b"TEASEG2\0"
    back = unpack_segments(data)
    assert all(isinstance(s, StoredSegment) for s in back)
    for a, s in zip(back, segs):
        assert a.area == s.area and (a.score, a.label) == (s.score, s.label)
        assert a.shape == s.shape == (45, 70)
        for y0, y1 in ((40, 45), (0, 45), (10, 11), (44, 50)):
            assert np.array_equal(a.rows(y0, y1), s.mask[y0:y1])
        assert a._mask is None  # areas and rows never inflated a whole mask
        assert np.array_equal(a.mask, s.mask) and a.mask.flags.writeable
        assert np.array_equal(stream_mask(a.stream, (45, 70)).view(bool), s.mask)
    # the pool draws the same overlays from the streams as from packed bits
    img = rng.integers(0, 256, (45, 70, 3), dtype=np.uint8)
    packed = np.stack([np.packbits(s.mask.ravel()) for s in segs])
    assert overlay_job(img, [a.stream for a in back], (45, 70), (1, 2, 3), 0.5, "png", 95)[0] == \
        overlay_job(img, packed, (45, 70), (1, 2, 3), 0.5, "png", 95)[0]
    # damage: a flipped byte in a stream, a cut entry
    bad = bytearray(data)
    bad[-3] ^= 0xFF
    with pytest.raises(ValueError, match="CRC"):
        unpack_segments(bytes(bad))
    with pytest.raises(ValueError, match="bytes"):
        unpack_segments(data[:-5])
    assert zlib.crc32(data) == zlib.crc32(pack_segments(segs))  # deterministic bytes
