"""A warning, once, when the segmenter yields no segment on most TEA steps (e.g. fine-tuned weights that lost their
masks, or thresholds that filter everything): TEA then sees no ground and the run is still scored, so it says so."""

from __future__ import annotations

import logging
import threading
from collections.abc import Mapping
from typing import Any

from tea.callbacks.base import Callback

log = logging.getLogger("tea")


def empty_share_problem(empty: int, steps: int, min_steps: int, max_empty_share: float) -> bool:
    """Whether ``empty`` of ``steps`` TEA steps without a segment is enough to warn (pure, tested)."""
    return steps >= min_steps and empty > max_empty_share * steps


class SegmenterHealth(Callback):
    """``segmenter``: the segmenter's config node (named in the warning); warns when, after ``min_steps`` TEA steps,
    more than ``max_empty_share`` of them kept no segment."""

    def __init__(self, segmenter: Mapping[str, Any] | None = None, min_steps: int = 20, max_empty_share: float = 0.5):
        seg = dict(segmenter or {})
        self.what = str(seg.get("_target_", "?")).rpartition(".")[2]
        self.checkpoint = seg.get("model") or seg.get("checkpoint")
        self.min_steps, self.max_empty_share = int(min_steps), float(max_empty_share)
        self.steps = self.empty = 0
        self.warned = False
        self._lock = threading.Lock()

    def on_step(self, run, episode, step) -> None:
        if step.n_segments is None or self.warned:  # not a TEA step
            return
        with self._lock:
            self.steps += 1
            self.empty += step.n_segments == 0
            if self.warned or not empty_share_problem(self.empty, self.steps, self.min_steps, self.max_empty_share):
                return
            self.warned = True
        where = f" (checkpoint {self.checkpoint})" if self.checkpoint else ""
        log.warning("segmenter %s%s kept no segment on %d of the first %d TEA steps: TEA sees no ground there "
                    "(check its weights, segmenter.* thresholds and tea.tau_a); the run goes on",
                    self.what, where, self.empty, self.steps)
