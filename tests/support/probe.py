"""A test callback that records episode starts and ends, and can hold a run at a chosen episode, so a test acts
"mid-run" at a known point instead of after a sleep (the SLURM requeue test pre-empts a job held there).

    python run.py +callbacks.probe._target_=tests.support.probe.Probe ...

It is configured by environment variables, not by the config, so a run with the probe has the same config hash as
the run it is compared with: ``TEA_PROBE_LOG`` (a JSONL file; one line per event, appended), ``TEA_PROBE_HOLD_AT``
(hold the k-th episode this process starts, 0-based, in the first attempt of a SLURM job only, i.e. while
``SLURM_RESTART_COUNT`` is unset or 0; -1 or unset: never). A held episode waits ``TEA_PROBE_HOLD_S`` seconds at
most (default 300) and then goes on. Without ``TEA_PROBE_LOG`` it does nothing.
"""

from __future__ import annotations

import json
import os
import threading
import time

from tea.callbacks.base import Callback


def read_events(path) -> list[dict]:
    """The events a probe appended to ``path`` (empty when it has none yet).

    A last line without its newline is a write still in progress, read before it ended: left for the next read."""
    try:
        with open(path, encoding="utf-8") as f:
            return [json.loads(line) for line in f if line.endswith("\n") and line.strip()]
    except FileNotFoundError:
        return []


class Probe(Callback):
    def __init__(self) -> None:
        self.log = os.environ.get("TEA_PROBE_LOG")
        self.hold_at = int(os.environ.get("TEA_PROBE_HOLD_AT", "-1"))
        self.hold_s = float(os.environ.get("TEA_PROBE_HOLD_S", "300"))
        self.attempt = int(os.environ.get("SLURM_RESTART_COUNT") or 0)
        self._started = 0
        self._lock = threading.Lock()

    def _write(self, event: str, episode_id: str) -> None:
        line = json.dumps({"event": event, "episode": episode_id, "attempt": self.attempt, "pid": os.getpid()})
        with self._lock, open(self.log, "a", encoding="utf-8") as f:  # one short line per write: appended whole
            f.write(line + "\n")
            f.flush()
            os.fsync(f.fileno())

    def on_episode_start(self, run, episode) -> None:
        if not self.log:
            return
        eid = episode.episode.episode_id
        with self._lock:
            k = self._started
            self._started += 1
        self._write("start", eid)
        if k == self.hold_at and self.attempt == 0:
            self._write("held", eid)
            deadline = time.monotonic() + self.hold_s
            while time.monotonic() < deadline:  # also after a stop: the held episode never finishes this attempt
                time.sleep(0.05)

    def on_episode_end(self, run, episode) -> None:
        if self.log:
            self._write("end", episode.episode.episode_id)
