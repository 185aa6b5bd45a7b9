"""Closed loop: the top-down map of each episode (``topdown.png``: the world, the path driven, collisions, the goal),
drawn on a writer thread. A figure never costs the episode: a failure to draw is one warning."""

from __future__ import annotations

import logging

from tea.callbacks.base import Callback
from tea.sim import metrics
from tea.sim.figure import render_topdown  # matplotlib itself is imported only when a figure is drawn
from tea.sim.run_files import TOPDOWN_FILE

log = logging.getLogger("tea")


def _draw(sim, path, episode_id: str) -> None:
    try:
        traj = sim.trajectory_json()
        render_topdown(sim, traj, metrics.episode_metrics(traj), path)
    except Exception as e:
        log.warning("%s: top-down map not drawn: %s: %s", episode_id, type(e).__name__, e)


class TopDownFigure(Callback):
    def __init__(self, enabled: bool = True):
        self.enabled = bool(enabled)

    def on_episode_end(self, run, episode) -> None:
        if self.enabled and run.closed_loop and episode.finished:
            episode.submit(_draw, episode.frames.sim, episode.folder / TOPDOWN_FILE, episode.episode.episode_id)
