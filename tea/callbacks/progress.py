"""The episode bar (stderr) with the running SR and NE of the episodes this run finished."""

from __future__ import annotations

import sys
import threading

from tqdm import tqdm

from tea.callbacks.base import Callback


class ProgressBar(Callback):
    def __init__(self, enabled: bool = True):
        self.enabled = bool(enabled)
        self.bar = None
        self._lock = threading.Lock()
        self._sr: list[float] = []
        self._ne: list[float] = []

    def on_run_start(self, run) -> None:
        self._sr, self._ne = [], []
        if self.enabled and run.todo:
            self.bar = tqdm(total=len(run.todo), desc="episodes", unit="ep", file=sys.stderr)

    def on_episode_end(self, run, episode) -> None:
        if self.bar is None:
            return
        with self._lock:
            row = episode.result
            if row is not None and row.get("SR") is not None:
                self._sr.append(float(row["SR"]))
                if row.get("NE") is not None:
                    self._ne.append(float(row["NE"]))
                post = {"SR": f"{sum(self._sr) / len(self._sr):.2f}"}
                if self._ne:
                    post["NE"] = f"{sum(self._ne) / len(self._ne):.2f} m"
                self.bar.set_postfix(post, refresh=False)
            self.bar.update(1)

    def on_run_end(self, run) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def on_exception(self, run, exc) -> None:
        self.on_run_end(run)
