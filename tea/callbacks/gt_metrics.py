"""TEA's traversability map and alarm against synthetic ground truth, per episode (``tea_metrics.json``; the
summary's ``traversability`` block sums them). Steps are counted on writer threads."""

from __future__ import annotations

import copy
import threading

import cv2

from tea.eval import tea_metrics as tm
from tea.callbacks.base import Callback
from tea.core.geometry import zone_mask, zone_rle
from tea.core.jsonio import atomic_write_json

METRICS_FILE = "tea_metrics.json"


def _at_map_size(gt, tmap):
    """The GT mask at the size TEA's masks have (frames of another size are resized when read: the GT is not)."""
    shape = next((seg.shape for seg in tmap.segments), None)
    if shape is None or tuple(gt.shape[:2]) == tuple(shape):
        return gt
    return cv2.resize(gt, (int(shape[1]), int(shape[0])), interpolation=cv2.INTER_NEAREST)


class GTTraversability(Callback):
    """``robot``: whose traversability the GT is (dog | human | wheeled)."""

    def __init__(self, robot: str = "dog"):
        self.robot = robot

    def on_episode_start(self, run, episode) -> None:
        ep = episode.episode
        if run.tea is not None and ep.path is not None and (ep.path / "gt").is_dir():
            episode.state["gt_counts"] = (tm.empty_counts(), threading.Lock())

    def _gt(self, frames, tick: int):
        try:
            return frames.gt_traversability(tick, robot=self.robot)
        except (OSError, KeyError):
            return None

    def on_step(self, run, episode, step) -> None:
        state = episode.state.get("gt_counts")
        if state is None or step.tea_result is None:
            return
        frames = episode.frames
        # closed loop: the simulator's GT exists for the current pose only, so it is taken now
        gt = self._gt(frames, step.tick) if frames.closed_loop else None
        episode.submit(self._add, state, frames, copy.copy(step), run.tea, run.alarm, gt)

    def _add(self, state, frames, rec, c, rule, gt=None) -> None:
        counts, lock = state
        if gt is None:
            gt = self._gt(frames, rec.tick)
        if gt is None:
            return
        gt = _at_map_size(gt, rec.tea_result.tmap)
        h, w = gt.shape[:2]
        zone = zone_mask(h, w, c.t_z, c.b_z, c.h_z)
        with lock:
            tm.add_step(counts, rec.tea_result.tmap, gt, zone, rec.decision.action, bool(rec.alarm), rule, rec.tick,
                        zone_rle(h, w, c.t_z, c.b_z, c.h_z, "exact"))

    def on_episode_end(self, run, episode) -> None:
        state = episode.state.get("gt_counts")
        if state is not None and episode.finished:  # the steps' jobs are done: the runner joined them
            atomic_write_json(episode.folder / METRICS_FILE, state[0])
