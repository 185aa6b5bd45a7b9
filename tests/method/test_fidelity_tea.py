"""TEA's stages on crafted masks and frames under the paper's, tea's and the released code's rules (docs/fidelity.md)."""

import numpy as np
import pytest

from tea.core.geometry import zone_mask, zone_mask_rows, zone_rle
from tea.core.types import Frame, Segment
from tea.method.draw import DrawStyle, draw_overlay, tint_all, traversability_image
from tea.method.alarm import AlarmInput, Bidirectional
from tea.method.filter import filter_segments, iou
from tea.method.tea_module import (
    TEAConfig,
    TEAModule,
    classifier_messages,
    parse_classification_released,
    rounded,
    with_reply_tags,
)
from tea.vlm.standins.scripted import ScriptedChatModel

H, W = 360, 640
RELEASED = dict(c_u=(203, 192, 255), filter_strict=True, frame_size="camera", label="segment",
                classifier_message="released", classifier_tags="released", max_attempts=1)


def rect(y0, y1, x0, x1, h=H, w=W):
    m = np.zeros((h, w), bool)
    m[y0:y1, x0:x1] = True
    return m


class FixedSegmenter:
    def __init__(self, masks):
        self.masks = masks

    def segment(self, image):
        return [Segment(m) for m in self.masks]


# ----------------------------------------------------------------------------- stage one: the filter


@pytest.mark.parametrize("threshold", [0.0, 0.5, 0.9, 1.0])
def test_the_near_duplicate_filter_keeps_what_every_pairwise_iou_keeps(threshold):
    # the area-ratio bound skips intersections; the kept masks must be those of the plain definition
    rng = np.random.default_rng(7)
    segs = []
    for _ in range(40):
        y, x = rng.integers(0, 40, 2)
        hh, ww = rng.integers(1, 30, 2)
        segs.append(Segment(rect(y, y + hh, x, x + ww, 64, 64)))
    segs.append(Segment(np.zeros((64, 64), bool)))
    kept = filter_segments(segs, 64, 64, tau_a=0.0, iou_threshold=threshold)
    plain = []
    for s in sorted(segs, key=lambda s: -s.area):
        if all(iou(s, k) <= threshold for k in plain):
            plain.append(s)
    assert [id(s) for s in kept] == [id(s) for s in plain] and 1 < len(kept) <= len(segs)


def test_filter_orders_by_area_and_drops_near_duplicates():
    small, big = rect(0, 50, 0, 100), rect(100, 200, 0, 200)  # 5,000 and 20,000 px
    near = big.copy()
    near[100, 0] = False  # IoU with big 19,999 / 20,000 > 0.9
    half = rect(100, 200, 0, 100)  # IoU with big 0.5: kept
    segs = [Segment(small), Segment(big), Segment(near), Segment(half)]
    assert iou(segs[1], segs[2]) > 0.9 and iou(segs[1], segs[3]) == pytest.approx(0.5)
    kept = filter_segments(segs, H, W)  # defaults: area order, IoU 0.9 (the released code)
    assert [s.area for s in kept] == [20000, 10000, 5000]
    assert kept[0] is segs[1]  # the larger of the duplicates, not its near copy
    plain = filter_segments(segs, H, W, order="segmenter", iou_threshold=None)  # tea before: as segmented
    assert plain == segs


def test_filter_strict_area_drops_the_threshold_itself():
    thr = 0.02 * H * W  # 4,608 px: the paper drops "< thr", the released code keeps "> thr"
    exact = np.zeros((H, W), bool)
    exact.flat[: int(thr)] = True
    segs = [Segment(exact)]
    assert len(filter_segments(segs, H, W, strict=False)) == 1
    assert filter_segments(segs, H, W, strict=True) == []


def test_module_numbers_segments_by_area_and_camera_size_is_checked(tmp_path):
    masks = [rect(0, 50, 0, 100), rect(200, 360, 0, 640)]
    reply = "<traversable_seg>1</traversable_seg><non-traversable_seg>2</non-traversable_seg>"
    tea = TEAModule(FixedSegmenter(masks), ScriptedChatModel([reply], cycle=True), TEAConfig())
    r = tea.check(np.zeros((H, W, 3), np.uint8), "[STOP]")
    assert r.tmap.segments[0].area == 160 * 640  # segment 1 is the largest
    assert r.s_plus == 1.0 and r.s_minus == 0.0
    cam = TEAModule(FixedSegmenter([rect(0, 10, 0, 10, 90, 160)]), ScriptedChatModel([reply], cycle=True),
                    TEAConfig(frame_size="camera"))
    with pytest.raises(ValueError, match="640x360"):
        cam.check(np.zeros((90, 160, 3), np.uint8), "[FORWARD]")


# ----------------------------------------------------------------------------- stage three: zone and alarm


def test_released_zone_raster_on_the_camera_frame():
    rows, exact = zone_mask_rows(H, W), zone_mask(H, W)
    # int(0.1 * 360) = 36 rows up from the bottom; bottom row int(320 - 128)..int(320 + 128) = 256 px,
    # top row int(320 - 102.4)..int(320 + 102.4) = 217..421, 205 px
    assert np.nonzero(rows.any(1))[0].tolist() == list(range(324, 360))
    assert np.nonzero(rows[359])[0][[0, -1]].tolist() == [192, 447]
    assert np.nonzero(rows[324])[0][[0, -1]].tolist() == [217, 421]
    assert int(rows.sum()) == 8295 and int(exact.sum()) == 8296  # the trapezoid's area is 8,294.4 px
    assert int((rows ^ exact).sum()) == 35  # the two rasters differ on the slanted edges
    assert np.array_equal(masks_decode(zone_rle(H, W, raster="released")), rows)


def masks_decode(rle):
    from tea.core import masks

    return masks.decode(rle)


def alarm(action, s_plus, s_minus):
    return Bidirectional()(AlarmInput(action, s_plus, s_minus))


def test_rounding_at_the_threshold_keeps_the_alarm_off():
    assert rounded(0.1004, 3) == 0.1 and not alarm("[FORWARD]", 0.5, rounded(0.1004, 3))
    assert alarm("[FORWARD]", 0.5, rounded(0.1004, None))
    assert not alarm("[STOP]", rounded(0.5004, 3), 0.0) and alarm("[STOP]", 0.5006, 0.0)


@pytest.mark.parametrize("round_to, raster, on", [(3, "released", False), (None, "released", True),
                                                  (None, "exact", True)])
def test_crafted_s_minus_just_over_tau_minus(round_to, raster, on):
    zone = zone_mask_rows(H, W)
    ys, xs = np.nonzero(zone)
    neg = np.zeros((H, W), bool)
    neg[ys[:833], xs[:833]] = True  # 833 / 8,295 = 0.10042 of the released zone (0.10041 of the exact one)
    neg[:40, :200] = True  # outside the zone: only makes the mask pass the area filter
    reply = "<traversable_seg></traversable_seg><non-traversable_seg>1</non-traversable_seg>"
    tea = TEAModule(FixedSegmenter([neg]), ScriptedChatModel([reply], cycle=True),
                    TEAConfig(round_to=round_to, zone_raster=raster))
    r = tea.check(np.zeros((H, W, 3), np.uint8), "[FORWARD]")
    assert r.alarm is on
    assert r.s_minus == (0.1 if round_to == 3 else pytest.approx(833 / zone.sum() if raster == "released" else
                                                                   833 / zone_mask(H, W).sum(), abs=2e-4))


# ----------------------------------------------------------------------------- stage two: classifier


def test_released_reply_tags_and_items():
    text = ("<thought_summary> path and wall </thought_summary>\n<traversable_segments> segment #1, segment #3 "
            "</traversable_segments>\n<non-traversable_segments> segment #2, #3 </non-traversable_segments>")
    c = parse_classification_released(text, 4)
    assert (c.thought, c.positive, c.negative) == ("path and wall", [1], [2, 3])  # 3 in both: no; 4 unknown
    under = parse_classification_released(
        "<traversable_segments>2</traversable_segments><non_traversable_segments>1</non_traversable_segments>", 2)
    assert (under.positive, under.negative) == ([2], [1])  # the underscore spelling is the fallback
    paper_tags = parse_classification_released("<traversable_seg>1</traversable_seg>", 1)
    assert paper_tags.positive == [] and paper_tags.negative == []  # the released parser does not read them


def test_classifier_messages_released_layout():
    img = Frame.from_array(np.zeros((8, 8, 3), np.uint8))
    o = [Frame.from_array(np.ones((8, 8, 3), np.uint8)) for _ in range(2)]
    system, user = classifier_messages(img, o, "This is a four-leg robotic dog.", "released", "released")
    assert user.content == ["<robot_information> This is a four-leg robotic dog. </robot_information>", img, *o]
    assert "<traversable_segments>" in system.joined_text() and "<traversable_seg>" not in system.joined_text()
    assert system.joined_text().startswith("You are an expert in agricultural robot navigation.")  # paper wording
    _, tagged = classifier_messages(img, o, "R", "tagged", "paper")
    assert "Segment 1:" in tagged.content and "<robot_identity> R </robot_identity>" in tagged.content[0]
    assert with_reply_tags("<non-traversable_seg> x </non-traversable_seg>", "released") == \
        "<non-traversable_segments> x </non-traversable_segments>"


def test_released_preset_classifies_with_released_tags(tmp_path):
    masks = [rect(200, 360, 0, 640), rect(0, 100, 0, 640)]
    reply = ("<thought_summary>t</thought_summary><traversable_segments>segment #1</traversable_segments>"
             "<non-traversable_segments>segment #2</non-traversable_segments>")
    model = ScriptedChatModel([reply])
    r = TEAModule(FixedSegmenter(masks), model, TEAConfig(**RELEASED)).check(
        np.zeros((H, W, 3), np.uint8), "[STOP]")
    assert (r.tmap.positive, r.tmap.negative, r.s_plus, r.s_minus, r.alarm) == ([1], [2], 1.0, 0.0, True)
    assert len(model.calls) == 1


# ----------------------------------------------------------------------------- drawing


def test_released_overlay_pixels():
    rng = np.random.default_rng(1)
    img = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    mask = rect(150, 300, 200, 400)
    c_u = (203, 192, 255)
    style = DrawStyle(border_px=2, label="segment", tint="truncate")
    o = draw_overlay(img, tint_all(img, c_u, 0.5, True), mask, 7, c_u, style)
    inner = (slice(170, 280), slice(220, 380))
    want = (0.5 * np.array(c_u, float) + 0.5 * img[inner].astype(float)).astype(np.uint8)  # truncated, not rounded
    assert np.array_equal(o[inner], want)
    assert (o[150, 250] == c_u).all() and (o[299, 250] == c_u).all()  # the 2-px border in the overlay colour
    assert np.array_equal(o[330:, :], img[330:, :])  # far from mask and label: untouched
    box = o[12:40, 12:100].astype(int)
    assert (box.max(axis=2) == 255).any() and (box < img[12:40, 12:100]).any()  # white text on a darkened box
    tea_o = draw_overlay(img, tint_all(img, c_u, 0.5), mask, 7, c_u)  # tea's earlier drawing: no border
    assert not (tea_o[150, 250] == c_u).all()


def test_sequential_map_tints_overlaps_twice_and_outlines():
    img = np.full((H, W, 3), 100, np.uint8)
    a, b = rect(200, 300, 0, 300), rect(250, 350, 200, 500)  # overlap rows 250..300, cols 200..300
    segs = [Segment(a), Segment(b)]
    c_plus = (185, 225, 255)
    seq = traversability_image(img, segs, [1, 2], [], c_plus, (210, 210, 255), 0.5,
                               DrawStyle(border_px=2, tint="truncate", map_style="sequential"))
    once = (0.5 * np.array(c_plus, float) + 50).astype(np.uint8)
    twice = (0.5 * np.array(c_plus, float) + 0.5 * once.astype(float)).astype(np.uint8)
    assert np.array_equal(seq[220, 100], once) and np.array_equal(seq[280, 250], twice)
    assert (seq[200, 100] == c_plus).all()  # outline
    union = traversability_image(img, segs, [1, 2], [], c_plus, (210, 210, 255), 0.5)
    assert np.array_equal(union[280, 250], union[220, 100])  # tea's map: a union, tinted once
