"""An experiment tracker (the ``tracker:`` group: none, wandb) as a callback. Every payload passes the one
redaction path first (config, rows, summary, run name). The tracker mirrors the run folder: a tracker that fails
to log an episode gives a warning, never the end of the run (the episode is on disk)."""

from __future__ import annotations

import logging
import threading
from collections.abc import Mapping
from typing import Any

from hydra.utils import instantiate

from tea.core import secrets
from tea.callbacks.base import Callback
from tea.runtime.preflight import check_tracker
from tea.runtime.run_folder import plain_config

log = logging.getLogger("tea")


class RedactingTracker:
    def __init__(self, inner):
        self.inner = inner
        self.name = getattr(inner, "name", type(inner).__name__)

    def start(self, run_name: str, config: dict[str, Any]) -> None:
        self.inner.start(secrets.scrub(run_name), secrets.redact(config))

    def log_episode(self, row: dict[str, Any]) -> None:
        self.inner.log_episode(secrets.scrub_obj(row))

    def log_summary(self, summary: dict[str, Any]) -> None:
        self.inner.log_summary(secrets.scrub_obj(summary))

    def fail(self) -> None:
        getattr(self.inner, "fail", self.inner.finish)()

    def __getattr__(self, item: str) -> Any:
        if item == "inner" or item.startswith("__"):
            raise AttributeError(item)
        return getattr(self.inner, item)


class TrackerCallback(Callback):
    """``tracker``: the ``tracker:`` group's node (conf/callbacks/tracker.yaml), built here, or a tracker object."""

    def __init__(self, tracker: Mapping[str, Any]):
        if isinstance(tracker, Mapping):
            tracker = instantiate(tracker)
        self.tracker = RedactingTracker(tracker)
        self._lock = threading.Lock()

    def preflight(self) -> None:
        check_tracker(self.tracker)

    def on_run_start(self, run) -> None:
        self.tracker.start(run.name, plain_config(run.cfg))

    def on_episode_end(self, run, episode) -> None:
        if not episode.finished:
            return
        try:
            with self._lock:
                self.tracker.log_episode(episode.result)
        except Exception as e:  # the tracker mirrors; the episode is on disk
            log.warning("tracker: could not log %s: %s", episode.episode.episode_id, e)

    def on_run_end(self, run) -> None:
        self.tracker.log_summary(run.summary)
        self.tracker.finish()

    def on_exception(self, run, exc) -> None:
        self.tracker.fail()  # wandb: the run is closed with exit code 1
