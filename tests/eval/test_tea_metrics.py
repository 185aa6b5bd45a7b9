import numpy as np
import pytest

from tea.eval import tea_metrics as tm
from tea.core.geometry import zone_mask
from tea.core.types import Segment, TraversabilityMap
from tea.method.alarm import Bidirectional

H, W = 360, 640


def test_perfect_map_scores_one_and_matches_gt_alarm():
    gt = np.full((H, W), 255, np.uint8)
    gt[200:, :] = 1
    gt[300:, 300:340] = 0  # an obstacle in the zone
    trav = np.zeros((H, W), bool)
    trav[200:, :] = True
    trav[300:, 300:340] = False
    obst = np.zeros((H, W), bool)
    obst[300:, 300:340] = True
    tmap = TraversabilityMap([Segment(trav), Segment(obst)], positive=[1], negative=[2])
    zone = zone_mask(H, W)
    counts = tm.empty_counts()
    s_minus = (zone & obst).sum() / zone.sum()
    assert s_minus > 0.1
    tm.add_step(counts, tmap, gt, zone, "[FORWARD]", True, Bidirectional())
    r = tm.report(counts)
    assert r["overall"]["accuracy"] == 1.0 and r["overall"]["coverage"] == 1.0
    assert r["zone"]["iou_traversable"] == 1.0 and r["zone"]["iou_non_traversable"] == 1.0
    assert r["alarm"]["tp"] == 1 and r["alarm"]["precision"] == 1.0 and r["alarm"]["recall"] == 1.0


def test_unpredicted_pixels_are_misses_and_unknown_gt_is_ignored():
    gt = np.full((H, W), 255, np.uint8)
    gt[180:, :] = 1
    half = np.zeros((H, W), bool)
    half[180:, :320] = True
    tmap = TraversabilityMap([Segment(half)], positive=[1], negative=[])
    c = tm.confusion(tm.predicted_labels(tmap, (H, W)), gt)
    assert c["t_t"] == 180 * 320 and c["t_none"] == 180 * 320 and c["n_t"] == 0
    s = tm.map_scores(c)
    assert s["accuracy"] == pytest.approx(0.5) and s["coverage"] == pytest.approx(0.5)
    assert s["iou_traversable"] == pytest.approx(0.5) and s["iou_non_traversable"] is None


def test_negative_wins_where_masks_overlap():
    a = np.zeros((4, 4), bool)
    a[:, :3] = True
    b = np.zeros((4, 4), bool)
    b[:, 2:] = True
    pred = tm.predicted_labels(TraversabilityMap([Segment(a), Segment(b)], [1], [2]), (4, 4))
    assert pred[:, 2].tolist() == [0] * 4 and pred[:, 0].tolist() == [1] * 4


def test_false_alarm_and_miss_counts_and_merge():
    gt = np.ones((H, W), np.uint8)  # all clear
    zone = zone_mask(H, W)
    everything = np.ones((H, W), bool)
    blocked = TraversabilityMap([Segment(everything)], [], [1])
    c = tm.empty_counts()
    tm.add_step(c, blocked, gt, zone, "[FORWARD]", True, Bidirectional())  # false alarm
    clear = TraversabilityMap([Segment(everything)], [1], [])
    tm.add_step(c, clear, gt, zone, "[STOP]", False, Bidirectional())  # GT: STOP on clear ground alarms
    r = tm.report(tm.merge(c, tm.empty_counts()))
    assert (r["alarm"]["fp"], r["alarm"]["fn"], r["alarm"]["tp"]) == (1, 1, 0)
    assert r["alarm"]["precision"] == 0.0 and r["alarm"]["recall"] == 0.0 and r["steps"] == 2


def test_confusion_in_one_pass_equals_the_counting_definition():
    import numpy as np

    from tea.eval.tea_metrics import confusion

    def reference(pred, gt, region=None):
        sel = np.ones(gt.shape, bool) if region is None else region
        out = {}
        for g, gname in ((1, "t"), (0, "n")):
            gm = sel & (gt == g)
            out[f"{gname}_t"] = int(np.count_nonzero(gm & (pred == 1)))
            out[f"{gname}_n"] = int(np.count_nonzero(gm & (pred == 0)))
            out[f"{gname}_none"] = int(np.count_nonzero(gm & (pred == 255)))
        return out

    rng = np.random.default_rng(7)
    for _ in range(20):
        gt = rng.choice(np.array([0, 1, 255, 7], np.uint8), (31, 47))
        pred = rng.choice(np.array([0, 1, 255, 3], np.uint8), (31, 47))
        region = rng.random((31, 47)) < 0.4
        assert confusion(pred, gt) == reference(pred, gt)
        assert confusion(pred, gt, region) == reference(pred, gt, region)
