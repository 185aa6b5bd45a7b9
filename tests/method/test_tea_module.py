"""Every equation of the TEA module with hand-made masks (paper section "TEA Module")."""

import numpy as np
import pytest

from tea.runtime.tea_executor import ExecutionConfig, TEAExecutor
from tea.method.draw import draw_overlay, tint, tint_all, traversability_image
from tea.core.digest import source_version
from tea.core.geometry import zone_mask
from tea.method.tea_module import (
    TEAConfig,
    TEAModule,
    classifier_messages,
    filter_segments,
    parse_classification,
    zone_scores,
)
from tea.core.types import Segment, TraversabilityMap
from tea.method.alarm import AlarmInput, Bidirectional, ForwardOnly, Never, StopOnly
from tea.vlm.standins.scripted import ScriptedChatModel

H, W = 360, 640


def rect(y0, y1, x0, x1):
    m = np.zeros((H, W), bool)
    m[y0:y1, x0:x1] = True
    return m


def test_paper_defaults():
    c = TEAConfig()
    assert (c.tau_a, c.t_z, c.b_z, c.h_z) == (0.02, 0.32, 0.4, 0.1)
    assert (Bidirectional().tau_plus, Bidirectional().tau_minus) == (0.5, 0.1)
    assert c.c_u == (210, 210, 255) and c.c_plus == (185, 225, 255) and c.c_minus == (210, 210, 255)
    assert c.robot_identity == "This is a four-leg robotic dog."


def test_area_filter_keeps_equal_drops_less():
    thr = int(0.02 * H * W)  # 4608
    a = np.zeros((H, W), bool)
    a.flat[:thr] = True
    b = np.zeros((H, W), bool)
    b.flat[: thr - 1] = True
    c = np.zeros((H, W), bool)
    c.flat[: thr + 1] = True
    kept = filter_segments([Segment(a), Segment(b), Segment(c)], H, W, 0.02, order="segmenter", iou_threshold=None)
    assert [s.area for s in kept] == [thr, thr + 1]


@pytest.mark.parametrize("action,s_plus,s_minus,expected", [
    ("[FORWARD]", 0.0, 0.10, False),   # S- > tau_-: strict
    ("[FORWARD]", 0.0, 0.1001, True),
    ("[FORWARD]", 0.9, 0.0999, False),
    ("[FORWARD]", 0.0, 1.0, True),
    ("[STOP]", 0.50, 0.0, False),      # S+ > tau_+: strict
    ("[STOP]", 0.5001, 0.0, True),
    ("[STOP]", 0.9, 0.0999, True),     # S- < tau_-: strict
    ("[STOP]", 0.9, 0.10, False),
    ("[STOP]", 0.4999, 0.0, False),
    ("[LEFT ROTATE]", 1.0, 1.0, False),
    ("[RIGHT ROTATE]", 0.0, 1.0, False),
    (None, 1.0, 0.0, False),
])
def test_bidirectional_alarm_at_and_around_thresholds(action, s_plus, s_minus, expected):
    assert Bidirectional(0.5, 0.1)(AlarmInput(action, s_plus, s_minus)) is expected


def test_other_alarm_rules():
    fwd, stop = AlarmInput("[FORWARD]", 0, 1), AlarmInput("[STOP]", 1, 0)
    assert ForwardOnly()(fwd) and not ForwardOnly()(stop)
    assert StopOnly()(stop) and not StopOnly()(fwd)
    assert not Never()(fwd) and not Never()(stop)
    assert not Bidirectional(tau_minus=1.0)(fwd)  # thresholds are the rule's fields


def test_zone_scores_with_overlapping_masks_use_the_union():
    zone = zone_mask(H, W)
    nz = zone.sum()
    left = rect(0, H, 0, 320)
    left_again = rect(0, H, 100, 320)  # overlaps `left`: the union must not double count
    right = rect(0, H, 320, W)
    tm = TraversabilityMap([Segment(left), Segment(left_again), Segment(right)], positive=[1, 2], negative=[3])
    s_plus, s_minus = zone_scores(tm, zone)
    assert s_plus == pytest.approx((zone & left).sum() / nz)
    assert s_minus == pytest.approx((zone & right).sum() / nz)
    assert s_plus + s_minus == pytest.approx(1.0)
    assert s_plus == pytest.approx(0.5, abs=0.01)


def test_zone_scores_outside_zone_do_not_count():
    zone = zone_mask(H, W)
    sky = rect(0, 100, 0, W)
    tm = TraversabilityMap([Segment(sky)], positive=[], negative=[1])
    assert zone_scores(tm, zone) == (0.0, 0.0)


def test_partial_zone_cover_gives_fraction():
    zone = zone_mask(H, W)
    bottom = rect(H - 18, H, 0, W)  # lower half of the zone's 36 rows
    tm = TraversabilityMap([Segment(bottom)], positive=[], negative=[1])
    s_plus, s_minus = zone_scores(tm, zone)
    assert s_plus == 0.0
    assert s_minus == pytest.approx((zone & bottom).sum() / zone.sum())
    assert 0.5 < s_minus < 0.56  # the wider lower half of the trapezoid holds a bit more than half


def test_parse_classification_clean_partition():
    c = parse_classification("<thought_summary>ok</thought_summary><traversable_seg>1, 3</traversable_seg>"
                             "<non-traversable_seg>2</non-traversable_seg>", 3)
    assert (c.thought, c.positive, c.negative, c.problems) == ("ok", [1, 3], [2], [])


def test_parse_classification_policies():
    text = "<traversable_seg>1, 2, 2, 9</traversable_seg><non-traversable_seg>2, 0</non-traversable_seg>"
    c = parse_classification(text, 4)
    assert c.positive == [1] and c.negative == [2]  # 2 in both -> non-traversable; 9 and 0 dropped; 3, 4 unknown
    assert any("out of range" in p for p in c.problems)
    assert any("both" in p for p in c.problems)
    assert any("not listed: [3, 4]" in p for p in c.problems)
    c2 = parse_classification(text, 4, unlisted="non_traversable", in_both="traversable")
    assert c2.positive == [1, 2] and c2.negative == [3, 4]
    c3 = parse_classification("<traversable_seg>none</traversable_seg><non-traversable_seg>1,2</non-traversable_seg>", 2)
    assert c3.positive == [] and c3.negative == [1, 2] and c3.problems == []


def segment_overlays(image, segments, c_u, alpha=0.5):
    """O_1..O_m': each mask tinted in c_u on I, numbered from 1 (one blend of I serves them all)."""
    blended = tint_all(image, c_u, alpha)
    return [draw_overlay(image, blended, s.mask, i, c_u) for i, s in enumerate(segments, start=1)]


def test_overlays_tint_the_mask_and_number_the_corner():
    img = np.full((H, W, 3), 100, np.uint8)
    m = rect(200, 300, 300, 400)
    (o1, o2) = segment_overlays(img, [Segment(m), Segment(rect(10, 20, 500, 600))], (210, 210, 255), 0.5)
    assert o1[250, 350].tolist() == [155, 155, 178]  # (100 + 210)/2, (100 + 255)/2 = 177.5 rounded to even
    assert o1[100, 100].tolist() == [100, 100, 100]  # outside the mask and the label: untouched
    assert (o1[8:30, 8:40] == 255).any() and (o1[8:30, 8:40] == 0).any()  # white box, black digit
    assert not np.array_equal(o1[:40, :60], o2[:40, :60])  # different numbers


def test_traversability_map_colours():
    img = np.zeros((H, W, 3), np.uint8)
    a, b = rect(0, 100, 0, 100), rect(50, 150, 50, 150)
    out = traversability_image(img, [Segment(a), Segment(b)], [1], [2], (185, 225, 255), (210, 210, 255), 0.5)
    assert out[10, 10].tolist() == [92, 112, 128]   # c+ only (halves round to even)
    assert out[120, 120].tolist() == [105, 105, 128]  # c- only
    assert out[75, 75].tolist() == [105, 105, 128]  # overlap: G- is drawn last
    assert out[300, 300].tolist() == [0, 0, 0]


def test_classifier_messages_carry_identity_and_every_overlay():
    img = np.zeros((H, W, 3), np.uint8)
    ovs = [img + 1, img + 2]
    msgs = classifier_messages(img, ovs, "This is a four-leg robotic dog.")
    assert msgs[0].role == "system" and "traversable or non-traversable for this robot" in msgs[0].joined_text()
    user = msgs[1]
    assert "<robot_identity> This is a four-leg robotic dog. </robot_identity>" in user.joined_text()
    assert len(user.images) == 3 and user.images[1] is ovs[0]
    no_id = classifier_messages(img, ovs, "")
    assert "<robot_identity>  </robot_identity>" in no_id[1].joined_text()


class FixedSegmenter:
    name = "fixed"

    def __init__(self, masks):
        self.masks = masks
        self.calls = 0

    def segment(self, image):
        self.calls += 1
        return [Segment(m) for m in self.masks]

    def config_key(self):
        return "fixed-v1"


def test_module_end_to_end_and_caches(tmp_path):
    img = np.random.default_rng(0).integers(0, 255, (H, W, 3), dtype=np.uint8)
    ground = rect(250, H, 0, W)
    pot = rect(300, H, 280, 360)  # sits in the zone
    tiny = rect(0, 10, 0, 10)  # dropped by the area filter
    seg = FixedSegmenter([ground, pot, tiny])
    reply = ("<thought_summary>floor fine, pot not</thought_summary><traversable_seg>1</traversable_seg>"
             "<non-traversable_seg>2</non-traversable_seg>")
    model = ScriptedChatModel([reply], name="scripted-cls")
    tea = TEAExecutor(seg, model, TEAConfig(), cache_dir=str(tmp_path))
    r = tea.check(img, "[FORWARD]")
    assert len(r.tmap.segments) == 2 and r.tmap.positive == [1] and r.tmap.negative == [2]
    assert r.s_minus > 0.1 and r.alarm is True
    assert len(model.calls) == 1 and len(model.calls[0].messages[1].images) == 3
    # second time: both stages from the disk cache; no model call, no segmenter call
    tea2 = TEAExecutor(seg, model, TEAConfig(), cache_dir=str(tmp_path))
    r2 = tea2.check(img, "[STOP]")
    assert seg.calls == 1 and len(model.calls) == 1
    assert r2.cached == {"segments": True, "classification": True}
    assert r2.s_minus == r.s_minus and r2.alarm is False  # STOP with S- > tau_-: no alarm
    assert r.classifier_calls == r2.classifier_calls == 1  # logical calls count the same from the cache
    # another robot identity is another classifier config: not served from the cache
    other = TEAExecutor(seg, ScriptedChatModel([reply]), TEAConfig(robot_identity=""), cache_dir=str(tmp_path))
    assert other.check(img, "[FORWARD]").cached["classification"] is False


def test_segment_cache_entries_are_coco_rle_and_a_damaged_one_is_recomputed(tmp_path):
    from tea.core.cache import key_of
    from tea.runtime.tea_executor import SEGMENT_CACHE_VERSION
    from tea.core.types import Frame

    img = np.random.default_rng(1).integers(0, 255, (H, W, 3), dtype=np.uint8)
    seg = FixedSegmenter([rect(250, H, 0, W), rect(300, H, 280, 360)])
    reply = "<traversable_seg>1</traversable_seg><non-traversable_seg>2</non-traversable_seg>"
    tea = TEAExecutor(seg, ScriptedChatModel([reply] * 3), TEAConfig(), cache_dir=str(tmp_path))
    frame = Frame.from_array(img)
    r = tea.check(frame, "[FORWARD]")
    key = key_of("seg", str(SEGMENT_CACHE_VERSION), frame.digest, seg.config_key())
    entry = tea.seg_cache.get_json(key)
    assert entry["format"] == "coco_rle/1" and len(entry["masks"]) == 2
    assert entry["masks"][0]["segmentation"]["size"] == [H, W] and isinstance(entry["masks"][0]["segmentation"]["counts"], str)
    tea.seg_cache.put_json(key, {"format": "coco_rle/1", "masks": [{"segmentation": {"size": [H, W]}}]})  # damaged
    tea2 = TEAExecutor(seg, ScriptedChatModel([reply] * 3), TEAConfig(), cache_dir=str(tmp_path))
    r2 = tea2.check(Frame.from_array(img), "[FORWARD]")
    assert r2.cached["segments"] is False and seg.calls == 2  # recomputed, not an error
    assert (r2.s_plus, r2.s_minus) == (r.s_plus, r.s_minus)
    assert tea2.seg_cache.get_json(key) == entry  # and rewritten


def test_the_segment_cache_key_changes_with_the_code_that_writes_or_reads_an_entry(tmp_path):
    import importlib.util

    from tea.runtime import tea_executor as ex

    def load(name, body):
        (tmp_path / f"{name}.py").write_text(body)
        spec = importlib.util.spec_from_file_location(name, tmp_path / f"{name}.py")
        mod = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(mod)
        return mod.to_entry

    old = load("old_entry", "def to_entry(segs):\n    return {'masks': segs}\n")
    new = load("new_entry", "def to_entry(segs):\n    return {'masks': segs[::-1]}\n")
    assert ex.SEGMENT_CACHE_VERSION.endswith(source_version(*ex.ENTRY_CODE))  # computed at import, from the code
    assert source_version(*ex.ENTRY_CODE) == source_version(*ex.ENTRY_CODE)
    edited = (new, *ex.ENTRY_CODE[1:])  # segments_to_entry edited: another key, old entries are never read
    assert source_version(old, *ex.ENTRY_CODE[1:]) != source_version(*edited)
    assert source_version(*ex.ENTRY_CODE) != source_version(*edited)


def test_module_repairs_a_reply_without_list_tags(tmp_path):
    img = np.zeros((H, W, 3), np.uint8)
    seg = FixedSegmenter([rect(200, H, 0, W)])
    model = ScriptedChatModel(["I think it is fine.", "<traversable_seg>1</traversable_seg><non-traversable_seg></non-traversable_seg>"])
    r = TEAModule(seg, model, TEAConfig()).check(img, "[STOP]")
    assert len(model.calls) == 2 and r.tmap.positive == [1] and r.alarm is True and r.classifier_calls == 2


def test_released_tags_repair_only_a_reply_with_neither_list_tag():
    img = np.zeros((H, W, 3), np.uint8)
    seg = FixedSegmenter([rect(200, H, 0, W)])
    model = ScriptedChatModel(["no tags", "<non_traversable_segments>segment #1</non_traversable_segments>", "unused"])
    r = TEAModule(seg, model, TEAConfig(classifier_tags="released", max_attempts=3)).check(img, "[FORWARD]")
    assert len(model.calls) == 2 and r.tmap.negative == [1] and r.classifier_calls == 2  # one list tag is enough


def test_tint_blends():
    img = np.full((2, 2, 3), 0, np.uint8)
    m = np.array([[True, False], [False, False]])
    out = tint(img, m, (200, 100, 50), 0.5)
    assert out[0, 0].tolist() == [100, 50, 25] and out[1, 1].tolist() == [0, 0, 0]


def test_area_threshold_change_is_not_served_stale_from_the_cache(tmp_path):
    img = np.zeros((H, W, 3), np.uint8)
    big, small = rect(200, H, 0, W), rect(0, 60, 0, 100)  # 6000 px: kept at tau_a 0.02, dropped at 0.05
    seg = FixedSegmenter([big, small])
    reply = "<traversable_seg>1</traversable_seg><non-traversable_seg>2</non-traversable_seg>"
    a = TEAExecutor(seg, ScriptedChatModel([reply], cycle=True), TEAConfig(tau_a=0.02), cache_dir=str(tmp_path))
    assert len(a.check(img, "[FORWARD]").tmap.segments) == 2
    b = TEAExecutor(seg, ScriptedChatModel([reply], cycle=True), TEAConfig(tau_a=0.05), cache_dir=str(tmp_path))
    r = b.check(img, "[FORWARD]")
    assert len(r.tmap.segments) == 1 and r.cached["segments"] is True and seg.calls == 1


def test_map_and_overlays_are_lazy(tmp_path):
    img = np.random.default_rng(0).integers(0, 255, (H, W, 3), dtype=np.uint8)
    seg = FixedSegmenter([rect(250, H, 0, W), rect(300, H, 280, 360)])
    reply = "<traversable_seg>1</traversable_seg><non-traversable_seg>2</non-traversable_seg>"
    model = ScriptedChatModel([reply], cycle=True)
    r = TEAExecutor(seg, model, TEAConfig(), cache_dir=str(tmp_path)).check(img, "[FORWARD]")
    assert not r.map_image.decoded  # no rethink, no evidence yet: the map O was never drawn
    assert not any(o.decoded for o in r.overlays)  # a model that never reads their pixels: never drawn either
    expected = traversability_image(img, r.tmap.segments, [1], [2], (185, 225, 255), (210, 210, 255), 0.5,
                                    TEAConfig().style)
    assert np.array_equal(r.map_image.array, expected)  # drawn on demand, the same pixels
    # warm classification cache: the overlays are not drawn at all
    r2 = TEAExecutor(seg, model, TEAConfig(), cache_dir=str(tmp_path)).check(img, "[FORWARD]")
    assert r2.cached["classification"] and not any(o.decoded for o in r2.overlays)
    assert r2.overlays[0].digest == r.overlays[0].digest  # derived digests: stable without pixels
    assert np.array_equal(r2.overlays[0].array, r.overlays[0].array)


def test_overlay_and_map_digests_change_with_what_they_show(tmp_path):
    img = np.zeros((H, W, 3), np.uint8)
    seg = FixedSegmenter([rect(250, H, 0, W), rect(300, H, 280, 360)])
    reply = "<traversable_seg>1</traversable_seg><non-traversable_seg>2</non-traversable_seg>"
    a = TEAModule(seg, ScriptedChatModel([reply], cycle=True), TEAConfig()).check(img, "[STOP]")
    b = TEAModule(seg, ScriptedChatModel([reply], cycle=True), TEAConfig(c_u=(0, 0, 255))).check(img, "[STOP]")
    c = TEAModule(seg, ScriptedChatModel([reply], cycle=True), TEAConfig()).check(img + 1, "[STOP]")
    assert a.overlays[0].digest != b.overlays[0].digest and a.map_image.digest == b.map_image.digest
    assert a.overlays[0].digest != c.overlays[0].digest and a.map_image.digest != c.map_image.digest
    assert a.overlays[0].digest != a.overlays[1].digest


def test_tint_is_the_float_formula_rounded_to_nearest():
    from tea.method.draw import tint_all

    rng = np.random.default_rng(3)
    for shape in ((60, 80, 3), (33, 17, 3)):
        img = rng.integers(0, 256, shape, dtype=np.uint8)
        m = rng.random(shape[:2]) < 0.4
        for alpha in (0.5, 0.3, 0.7):
            for colour in ((210, 210, 255), (0, 128, 7)):
                exact = (1 - alpha) * img.astype(np.float64) + alpha * np.float64(colour)
                got = tint_all(img, colour, alpha).astype(np.float64)
                assert np.abs(got - exact).max() <= 0.5 + 1e-6  # rounded to nearest, never truncated
                if alpha == 0.5:  # halves round to even, as OpenCV's saturate_cast does
                    assert np.array_equal(got, np.rint(exact))
                expect = img.copy()
                expect[m] = got.astype(np.uint8)[m]
                assert np.array_equal(tint(img, m, colour, alpha), expect)
    assert np.array_equal(tint(img, np.zeros(shape[:2], bool), (1, 2, 3)), img)


def test_worker_pool_gives_the_same_segments_and_overlay_bytes(tmp_path):
    """Segmentation and overlay drawing in worker processes: the same masks and the same encoded bytes."""
    import cv2

    from tea.segment.superpixel import SuperpixelSegmenter
    from tea.core.types import Frame, encode_array

    img = np.random.default_rng(5).integers(0, 255, (90, 160, 3), dtype=np.uint8)
    img[45:] //= 3
    p = tmp_path / "f.jpg"
    cv2.imwrite(str(p), img)

    class Remote(ScriptedChatModel):
        image_encoding = ("jpeg", 90)  # a backend that sends JPEG bytes: TEA has them made in the pool

    segs = {}
    for workers in (0, 1):
        model = Remote(fn=lambda m: "<traversable_seg>1</traversable_seg><non-traversable_seg></non-traversable_seg>")
        # tea's earlier drawing (no border, rounded tints): the reference below draws it by hand
        tea = TEAExecutor(SuperpixelSegmenter(), model, TEAConfig(tau_a=0.001, border_px=0, tint="round",
                                                                map_style="union"), cache=False,
                          execution=ExecutionConfig(pool_workers=workers))
        try:
            est = tea.estimate(Frame.from_file(p))
            assert not tea.judge(est, "[FORWARD]", ("jpeg", 90)).alarm  # no alarm: nothing promised
            assert not est.map_image.has_data_url("jpeg", 90)
            r = tea.judge(est, "[STOP]", ("jpeg", 90))  # STOP on open ground: an alarm, the map promised for a rethink
            assert r.alarm and r.map_image.has_data_url("jpeg", 90) == bool(workers)
            if workers:
                assert not tea.promise_map(est, "jpeg", 90)  # promised once
                assert tea.promise_map(est, "png", 95) and not tea.promise_map(est, "png", 95)
            url = (r.map_image.data_url("jpeg", 90, False), r.map_image.data_url("png", 95, False))
            segs[workers] = ([s.mask for s in r.tmap.segments], [o.encoded("jpeg", 90)[0] for o in r.overlays], url)
            if workers:
                assert not r.map_image.decoded  # the pool drew it: no pixels here
                # one segmentation, one overlay drawing, two maps
                assert tea.pool.stats["jobs"] == 4 and tea.pool.stats["cpu_s"] > 0
        finally:
            tea.pool.close()
    (m0, o0, u0), (m1, o1, u1) = segs[0], segs[1]
    assert len(m0) == len(m1) >= 2 and all(np.array_equal(a, b) for a, b in zip(m0, m1))
    assert o0 == o1  # the pool encodes exactly what the main process would
    assert u0 == u1  # the map too (drawn here for workers=0, in the pool for workers=1)
    from tea.method.draw import draw_number

    ref = encode_array(draw_number(tint(cv2.imread(str(p)), m0[0], (210, 210, 255), 0.5), 1), "jpeg", 90)
    assert o1[0] == ref


def _whole_frame_scores(segs, pos, neg, zone):
    """The paper's S+ / S- with whole-frame numpy arrays: |(∪ masks) ∩ Z| / |Z| per list."""
    h, w = zone.shape

    def share(numbers):
        u = np.zeros((h, w), bool)
        for n in numbers:
            u |= segs[n - 1]
        return np.count_nonzero(u & zone) / np.count_nonzero(zone) if zone.any() else 0.0

    return share(pos), share(neg)


@pytest.mark.parametrize("h,w", [(90, 157), (64, 80), (360, 640), (7, 3)])
def test_zone_scores_from_rle_equal_the_whole_frame_formula(h, w):
    """S+ / S- from the masks' RLEs (pycocotools merge / area) equal the whole-frame computation, on several zones and
    frame sizes, with overlapping masks, a mask in both G+ and G- unions' reach and empty lists; from cache entries
    (RLE only) no mask is decoded."""
    from tea.core.geometry import zone_rle
    from tea.segment.base import segments_from_entry, segments_to_entry

    rng = np.random.default_rng(h * 1000 + w)
    raw = [rng.random((h, w)) < p for p in (0.4, 0.05, 0.7, 0.4, 0.0)]
    raw.append(np.zeros((h, w), bool))
    raw[-1][h // 2 :, : w // 2] = True  # a block overlapping the others and the zone's left half
    segs = [Segment(m) for m in raw]
    for t_z, b_z, h_z in ((0.32, 0.4, 0.1), (0.1, 0.9, 0.5), (0.5, 0.5, 1.0), (0.01, 0.02, 0.01), (1.0, 1.0, 1.0)):
        z = zone_mask(h, w, t_z, b_z, h_z)
        stored = segments_from_entry(segments_to_entry(segs))  # what the segment cache gives back
        for ss in (segs, stored):
            for pos, neg in (([1, 3], [2, 3, 4]), ([], [4]), ([1, 2, 3, 4, 6], []), ([6], [1, 6]), ([5], [])):
                tm = TraversabilityMap(ss, pos, neg)
                want = _whole_frame_scores(raw, pos, neg, z)
                assert zone_scores(tm, z) == want, (h, w, t_z, b_z, h_z, pos, neg)
                assert zone_scores(tm, zone_rle(h, w, t_z, b_z, h_z)) == want
        assert not any(s.decoded for s in stored)  # scored on the runs: no pixels decoded


def test_one_blend_per_frame_gives_the_overlays_tint_gives_and_the_pool_job_the_same_bytes_or_urls():
    import base64

    from tea.core import masks
    from tea.method.draw import draw_number, overlay_job, paste, tint_all
    from tea.core.types import encode_array

    rng = np.random.default_rng(6)
    img = rng.integers(0, 256, (48, 80, 3), dtype=np.uint8)
    ms = [rng.random((48, 80)) < p for p in (0.05, 0.5, 0.0)]
    for alpha in (0.5, 0.3):
        b = tint_all(img, (210, 210, 255), alpha)
        for m in ms:
            assert np.array_equal(paste(img, b, m), tint(img, m, (210, 210, 255), alpha))
    rles = [masks.encode(m) for m in ms]
    want = [encode_array(draw_number(tint(img, m, (210, 210, 255), 0.5), i + 1), "jpeg", 90) for i, m in enumerate(ms)]
    got, cpu = overlay_job(img, rles, (210, 210, 255), 0.5, "jpeg", 90)
    assert got == want and cpu >= 0
    urls, _ = overlay_job(img, rles, (210, 210, 255), 0.5, "jpeg", 90, True)  # their ASCII bytes
    assert [base64.b64decode(u.split(b",", 1)[1]) for u in urls] == want
    assert all(u.startswith(b"data:image/jpeg;base64,") for u in urls)


def test_zone_is_sized_from_the_frame_and_masks_must_have_its_shape(tmp_path):
    import cv2

    from tea.core.types import Frame

    path = tmp_path / "frame.jpg"
    cv2.imwrite(str(path), np.zeros((H, W, 3), np.uint8))
    frame = Frame.from_file(path)
    assert TEAModule(None, None).size(frame) == (H, W) and not frame.decoded  # the header tells: no pixels decoded
    small = np.zeros((90, 160), bool)
    small[:, :80] = True
    reply = "<traversable_seg>1</traversable_seg><non-traversable_seg></non-traversable_seg>"
    tea = TEAModule(FixedSegmenter([small]), ScriptedChatModel([reply], cycle=True), TEAConfig(tau_a=0.0))
    with pytest.raises(ValueError, match="160x90 masks for a 640x360 frame"):
        tea.check(np.zeros((H, W, 3), np.uint8), "[FORWARD]")


def test_the_executor_gives_the_pure_method_s_results(tmp_path):
    img = np.random.default_rng(3).integers(0, 255, (H, W, 3), dtype=np.uint8)
    seg = FixedSegmenter([rect(250, H, 0, W), rect(300, H, 280, 360)])
    reply = "<traversable_seg>1</traversable_seg><non-traversable_seg>2</non-traversable_seg>"
    pure = TEAModule(seg, ScriptedChatModel([reply], cycle=True), TEAConfig()).check(img, "[FORWARD]", tick=3)
    for _ in range(2):  # a cold and a warm cache
        run = TEAExecutor(seg, ScriptedChatModel([reply], cycle=True), TEAConfig(), cache_dir=str(tmp_path)).check(
            img, "[FORWARD]", tick=3)
        assert (run.alarm, run.s_plus, run.s_minus, run.tmap.positive, run.tmap.negative) == \
            (pure.alarm, pure.s_plus, pure.s_minus, pure.tmap.positive, pure.tmap.negative)
        assert [o.digest for o in run.overlays] == [o.digest for o in pure.overlays]
        assert run.map_image.digest == pure.map_image.digest
    assert run.cached == {"segments": True, "classification": True}


def test_draw_version_is_derived_from_the_drawing_source(monkeypatch):
    import inspect
    import os
    import subprocess
    import sys

    from tea.method import tea_module
    from tea.method.tea_module import DRAW_VERSION, DRAWING_SOURCES

    sources = [inspect.getsource(x) for x in DRAWING_SOURCES]
    assert source_version(*sources) == DRAW_VERSION
    edited = sources[0].replace("scale, thick = 0.9, 2", "scale, thick = 0.8, 2")
    assert edited != sources[0] and source_version(edited, *sources[1:]) != DRAW_VERSION  # an edit changes the key
    assert source_version(*sources[:-1], sources[-1] + "\n") != DRAW_VERSION
    other = subprocess.run([sys.executable, "-c", "from tea.method.tea_module import DRAW_VERSION; print(DRAW_VERSION)"],
                           capture_output=True, text=True, check=True, env={**os.environ, "PYTHONHASHSEED": "random"})
    assert other.stdout.strip() == DRAW_VERSION  # stable across processes
    # and it keys the drawn images: the overlays' and the map's digests change with it
    img = np.zeros((H, W, 3), np.uint8)
    tea = TEAModule(None, ScriptedChatModel([]), TEAConfig())
    segs = [Segment(rect(0, 100, 0, 100))]
    tmap = TraversabilityMap(segs, [1], [])
    frame = tea_module.Frame.of(img)
    before = tea.overlays(frame, segs, "k")[0].digest, tea.map_frame(frame, tmap, "k").digest
    monkeypatch.setattr(tea_module, "DRAW_VERSION", "edited")
    after = tea.overlays(frame, segs, "k")[0].digest, tea.map_frame(frame, tmap, "k").digest
    assert before[0] != after[0] and before[1] != after[1]
