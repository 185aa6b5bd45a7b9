"""The once-only warning when the segmenter keeps no segment on most TEA steps."""

from __future__ import annotations

import logging

from tea.callbacks.segmenter_health import SegmenterHealth, empty_share_problem
from tea.core.types import Decision, StepRecord


def test_empty_share_rule():
    assert not empty_share_problem(19, 19, 20, 0.5)  # too few steps yet
    assert empty_share_problem(11, 20, 20, 0.5) and not empty_share_problem(10, 20, 20, 0.5)


def _step(n):
    return StepRecord(tick=10, action="[FORWARD]", decision=Decision(action="[FORWARD]", thought="", raw=""),
                      n_segments=n)


def test_warns_once_naming_the_segmenter_and_its_checkpoint(caplog):
    cb = SegmenterHealth({"_target_": "tea.segment.sam2.Sam2Segmenter", "model": "checkpoints/ft"}, min_steps=4)
    with caplog.at_level(logging.WARNING, logger="tea"):
        for n in (0, 0, 3, 0, 0, 0, 0, None):
            cb.on_step(None, None, _step(n))
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 1 and "Sam2Segmenter (checkpoint checkpoints/ft)" in lines[0] and "3 of the first 4" in lines[0]


def test_a_healthy_segmenter_says_nothing(caplog):
    cb = SegmenterHealth({"_target_": "tea.segment.superpixel.SuperpixelSegmenter"}, min_steps=2)
    with caplog.at_level(logging.WARNING, logger="tea"):
        for _ in range(50):
            cb.on_step(None, None, _step(7))
    assert not caplog.records
