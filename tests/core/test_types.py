"""Frame: one image per step, decoded once, hashed once, encoded once per (format, quality); original bytes kept."""

import hashlib
import threading

import cv2
import numpy as np
import pytest

import tea.core.types as T
from tea.core.types import Frame


@pytest.fixture
def jpeg_file(tmp_path):
    img = np.random.default_rng(0).integers(0, 255, (36, 64, 3), dtype=np.uint8)
    p = tmp_path / "frame_0'0.jpg"
    cv2.imwrite(str(p), img)
    return p


def test_file_frame_keeps_original_bytes_and_decodes_lazily_once(jpeg_file, monkeypatch):
    f = Frame.from_file(jpeg_file, tick=0)
    raw = jpeg_file.read_bytes()
    assert f.source == raw and f.source_format == "jpeg" and not f.decoded
    assert f.encoded("jpeg", 95) == (raw, "jpeg")  # unmodified A2A frame: its own bytes, unchanged
    assert not f.decoded  # ... without decoding it
    assert f.digest == hashlib.sha256(b"encoded:" + raw).hexdigest()  # the bytes' hash, no pixels needed
    calls = []
    real = T.decode_frame_bytes
    monkeypatch.setattr(T, "decode_frame_bytes", lambda d, p: calls.append(1) or real(d, p))
    a1, a2 = f.array, f.array
    assert a1 is a2 and len(calls) == 1 and a1.shape == (36, 64, 3)
    assert np.array_equal(a1, cv2.imread(str(jpeg_file)))
    with pytest.raises(ValueError):
        a1[0, 0, 0] = 1  # read-only: no consumer can change what another one sees


def test_encodings_are_made_once_per_format_and_quality(jpeg_file, monkeypatch):
    f = Frame.from_file(jpeg_file)
    n = []
    real = T.encode_array
    monkeypatch.setattr(T, "encode_array", lambda *a, **k: n.append(a[1:]) or real(*a, **k))
    png1, png2 = f.encoded("png"), f.encoded("png")
    assert png1 is png2 and png1[1] == "png" and len(n) == 1
    assert np.array_equal(cv2.imdecode(np.frombuffer(png1[0], np.uint8), cv2.IMREAD_COLOR), f.array)  # lossless
    f.encoded("jpeg", 80, original=False)
    f.encoded("jpeg", 80, original=False)
    f.encoded("jpeg", 60, original=False)
    assert len(n) == 3  # png, jpeg q80, jpeg q60
    assert f.existing_encoding("jpeg")[0] == jpeg_file.read_bytes()  # the source first


def test_array_and_lazy_frames():
    img = np.full((8, 8, 3), 7, np.uint8)
    f = Frame.of(img)
    assert Frame.of(f) is f and f.digest == T.array_digest(img)
    img[0, 0] = 0  # the caller's array stays writable; the frame holds a read-only view
    made = []
    lazy = Frame.lazy(lambda: made.append(1) or np.zeros((4, 4, 3), np.uint8), digest="d")
    assert lazy.digest == "d" and not made  # derived digest: no drawing needed for cache keys
    assert lazy.array.shape == (4, 4, 3) and lazy.array.shape == (4, 4, 3) and made == [1]
    with pytest.raises(ValueError):
        Frame()
    with pytest.raises(ValueError, match="png or jpeg"):
        f.encoded("gif")


def test_concurrent_consumers_decode_once(jpeg_file, monkeypatch):
    f = Frame.from_file(jpeg_file)
    calls = []
    real = T.decode_frame_bytes
    monkeypatch.setattr(T, "decode_frame_bytes", lambda d, p: calls.append(1) or real(d, p))
    ts = [threading.Thread(target=lambda: f.array) for _ in range(8)]
    for t in ts:
        t.start()
    for t in ts:
        t.join()
    assert len(calls) == 1


def test_promised_encoding_is_used(jpeg_file):
    from tea.core.types import DataURL, data_url_ascii, make_data_url

    class P:
        def result(self):
            return data_url_ascii(b"from-the-pool", "jpeg")  # what a worker sends: the data URL's ASCII bytes

    f = Frame.lazy(lambda: np.zeros((2, 2, 3), np.uint8), "x")
    f.promise("jpeg", 90, P())
    assert f.encoded("jpeg", 90) == (b"from-the-pool", "jpeg") and not f.decoded
    assert f.data_url("jpeg", 90).ascii == P().result()  # the bytes as they came

    class U:
        def result(self):
            return str(make_data_url(b"url-from-the-pool", "jpeg"))

    g = Frame.lazy(lambda: np.zeros((2, 2, 3), np.uint8), "y")
    g.promise("jpeg", 90, U())
    url = g.data_url("jpeg", 90)
    assert type(url) is DataURL and url is g.data_url("jpeg", 90)  # made once, kept
    assert url.as_bytes() == url.encode("ascii")  # the bytes a request sends
    assert g.encoded("jpeg", 90) == (b"url-from-the-pool", "jpeg") and not g.decoded
    assert g.existing_encoding("jpeg") == (b"url-from-the-pool", "jpeg")


def test_a_segment_is_its_mask_or_its_rle_area_shape_and_pixels_alike():
    import numpy as np

    from tea.core import masks
    from tea.core.types import Segment

    rng = np.random.default_rng(3)
    for h, w in ((37, 61), (360, 640), (5, 3), (1, 1)):
        m = rng.random((h, w)) < 0.3
        seg = Segment(m, score=0.5, label="x")
        r = Segment(rle=seg.rle, score=0.5, label="x")
        assert seg.rle["size"] == [h, w] and isinstance(seg.rle["counts"], bytes)
        assert r.area == seg.area == int(m.sum()) and r.shape == seg.shape == (h, w) and not r.decoded
        assert np.array_equal(r.mask, m) and r.mask.flags.writeable and r.mask.flags.c_contiguous and r.decoded
        assert np.array_equal(masks.decode(masks.from_json(masks.to_json(r.rle))), m)  # COCO's JSON form
    with pytest.raises(ValueError):
        Segment()
    with pytest.raises(ValueError):
        Segment(np.zeros((2, 2, 2), bool))
    with pytest.raises(ValueError):
        Segment(np.zeros((2, 2), bool), rle=masks.encode(np.zeros((2, 2), bool)))


def test_data_url_is_the_data_url_of_the_source_or_of_the_encoding(jpeg_file):
    import base64

    f = Frame.from_file(jpeg_file)
    src = f.data_url("jpeg", 80)
    assert src.as_bytes() == b"data:image/jpeg;base64," + base64.b64encode(jpeg_file.read_bytes())  # the file's own
    assert f.data_url("jpeg", 80) is src and src.as_bytes() is src.as_bytes()  # made once, its bytes kept
    re = f.data_url("jpeg", 80, original=False)  # re-encoded at quality 80
    assert re.as_bytes() == re.encode("ascii") and re != src
    assert base64.b64decode(re.as_bytes().split(b",", 1)[1]) == f.encoded("jpeg", 80, original=False)[0]
    assert f.data_url("png").startswith("data:image/png;base64,")


def test_union_of_rle_segments_is_the_union_of_their_masks():
    from tea.segment.base import segments_from_entry, segments_to_entry
    from tea.core.types import Segment, TraversabilityMap

    rng = np.random.default_rng(8)
    for h, w in ((37, 53), (16, 24)):
        segs = [Segment(rng.random((h, w)) < p) for p in (0.3, 0.05, 0.6)]
        stored = segments_from_entry(segments_to_entry(segs))
        tm = TraversabilityMap(stored, [1, 3], [2])
        for numbers in ([1, 3], [2], [1, 2, 3], []):
            want = np.logical_or.reduce([segs[n - 1].mask for n in numbers] or [np.zeros((h, w), bool)])
            got = tm.union(numbers, (h, w))
            assert got.dtype == bool and got.flags.c_contiguous and np.array_equal(got, want), (h, w, numbers)
        assert not any(s.decoded for s in stored)  # merged as runs: no mask decoded
        with pytest.raises(ValueError, match="size"):
            tm.union([1], (h + 1, w))  # pycocotools alone would give an empty mask
