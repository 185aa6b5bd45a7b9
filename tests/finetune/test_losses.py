import numpy as np
import pytest

torch = pytest.importorskip("torch")

from tea.finetune.losses import LossWeights, dice_loss, sam_loss, sample_prompts, sigmoid_focal_loss  # noqa: E402


def test_prompts_inside_masks_with_jittered_boxes():
    masks = np.zeros((2, 50, 60), bool)
    masks[0, 5:15, 10:30] = True
    masks[1, 30:45, 40:55] = True
    rng = np.random.default_rng(0)
    p = sample_prompts(masks, 5, rng, points_per_prompt=2, box=True, box_jitter=0.1)
    assert p.points.shape == (5, 2, 2) and p.labels.shape == (5, 2) and p.boxes.shape == (5, 4)
    assert sorted(p.targets[:2].tolist()) == [0, 1]  # every instance before any repeats
    for j, k in enumerate(p.targets):
        for x, y in p.points[j]:
            assert masks[k, int(y), int(x)]
        ys, xs = np.nonzero(masks[k])
        bw, bh = xs.max() + 1 - xs.min(), ys.max() + 1 - ys.min()
        assert abs(p.boxes[j, 0] - xs.min()) <= 0.1 * bw + 1e-4 and abs(p.boxes[j, 3] - ys.max() - 1) <= 0.1 * bh + 1e-4
    assert sample_prompts(masks, 3, rng).boxes is None
    with pytest.raises(ValueError):
        sample_prompts(masks[:0], 1, rng)


def test_losses_and_best_of_three():
    t = torch.zeros(1, 8, 8)
    t[0, 2:6, 2:6] = 1
    good = (t * 20 - 10)  # confident and right
    bad = -good
    assert float(sigmoid_focal_loss(good, t)) < 1e-4 and float(dice_loss(good, t)) < 0.05
    assert float(dice_loss(bad, t)) > 0.9
    # three candidate masks per prompt; the middle one is right: it alone carries the mask loss
    pred = torch.stack([bad[0], good[0], torch.zeros(8, 8)])[None].requires_grad_(True)  # (1, 3, 8, 8)
    iou_pred = torch.tensor([[0.2, 0.9, 0.5]], requires_grad=True)
    out = sam_loss(pred, iou_pred, t, LossWeights())
    assert float(out["focal"]) < 1e-4 and float(out["iou"]) == pytest.approx((0.9 - 1.0) ** 2, abs=1e-5)
    out["loss"].backward()
    assert pred.grad[0, 0].abs().sum() == 0 and pred.grad[0, 2].abs().sum() == 0
    assert iou_pred.grad[0, 1] != 0 and iou_pred.grad[0, 0] == 0
    all_iou = sam_loss(pred.detach(), iou_pred.detach(), t, LossWeights(supervise_all_iou=True))
    assert float(all_iou["iou"]) > float(out["iou"])
