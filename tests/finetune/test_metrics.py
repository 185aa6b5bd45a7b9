import numpy as np
import pytest

from tea.finetune.metrics import SegEval, iou_matrix, majority_labels, match_scores, upper_bound_map


def _box(h, w, y0, y1, x0, x1):
    m = np.zeros((h, w), bool)
    m[y0:y1, x0:x1] = True
    return m


def test_iou_matrix_known_values():
    a = _box(10, 10, 0, 10, 0, 5)  # 50 px
    b = _box(10, 10, 0, 10, 0, 10)  # 100 px
    c = _box(10, 10, 0, 2, 8, 10)  # 4 px, disjoint from a
    iou = iou_matrix(np.stack([a, c]), np.stack([b, a]))
    assert iou.shape == (2, 2)
    assert iou[0, 0] == pytest.approx(0.5) and iou[0, 1] == pytest.approx(1.0)
    assert iou[1, 0] == pytest.approx(0.04) and iou[1, 1] == 0.0
    assert iou_matrix(np.zeros((0, 10, 10), bool), np.stack([a])).shape == (0, 1)


def test_recall_and_miou_with_area_filter():
    h = w = 100
    big = _box(h, w, 0, 50, 0, 50)  # 25 % of the image
    mid = _box(h, w, 60, 80, 60, 80)  # 4 %
    tiny = _box(h, w, 90, 91, 90, 91)  # 0.01 %: below tau_a, never scored
    gt = np.stack([big, mid, tiny])
    pred = np.stack([_box(h, w, 0, 50, 0, 25),  # IoU 0.5 with big: found (>= 0.5)
                     _box(h, w, 60, 80, 60, 69)])  # IoU 0.45 with mid: not found
    s = match_scores(pred, gt, tau_a=0.02)
    assert s["n_gt"] == 2 and s["found"] == 1 and s["iou_sum"] == pytest.approx(0.95)
    ev = SegEval(tau_a=0.02)
    ev.add(pred, gt)
    ev.add(np.zeros((0, h, w), bool), gt)  # nothing predicted: both GT missed, IoU 0
    r = ev.report()
    assert r["recall"] == pytest.approx(1 / 4) and r["miou"] == pytest.approx(0.95 / 4)
    assert r["frames"] == 2 and r["masks_per_frame"] == 1.0 and r["zone_accuracy"] is None


def test_zone_upper_bound():
    h, w = 10, 10
    gt = np.full((h, w), 1, np.uint8)
    gt[:, 6:] = 0  # right part non-traversable
    gt[0] = 255  # sky row unknown
    left = _box(h, w, 0, 10, 0, 7)  # mostly traversable -> labelled 1, but covers a column of 0
    right = _box(h, w, 0, 10, 5, 10)  # 4 of 5 columns blocked -> 0; drawn last, wins the overlap
    assert majority_labels(np.stack([left, right]), gt) == [1, 0]
    ub = upper_bound_map(np.stack([left, right]), gt, tau_a=0.02)
    assert (ub[:, :5] == 1).all() and (ub[:, 5:] == 0).all()
    zone = np.zeros((h, w), bool)
    zone[5:, 3:8] = True
    ev = SegEval(tau_a=0.02)
    ev.add(np.stack([left, right]), np.zeros((0, h, w), bool), gt, zone)
    # zone: 25 px, all GT-known; the column x=5 is GT 1 but predicted 0: 20 / 25 right
    assert ev.report()["zone_accuracy"] == pytest.approx(20 / 25)
    # a mask below tau_a is dropped (as TEA drops it): its pixels are unpredicted, counted wrong
    ev2 = SegEval(tau_a=0.6)  # the 50 px mask is below 60 % of 100 px
    ev2.add(np.stack([right]), np.zeros((0, h, w), bool), gt, zone)
    assert ev2.report()["zone_accuracy"] == 0.0
