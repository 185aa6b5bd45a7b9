"""Callbacks from outside the package, given on the command line as ``+callbacks.NAME._target_=...``."""

from __future__ import annotations

import threading


class Probe:
    """Records every hook call (hook, episode id) in ``Probe.events`` (a plain object: no base class needed)."""

    events: list[tuple[str, str | None]] = []
    _lock = threading.Lock()

    def __init__(self):
        Probe.events = []

    def _add(self, hook, episode=None):
        with Probe._lock:
            Probe.events.append((hook, None if episode is None else episode.episode.episode_id))

    def on_run_start(self, run):
        self._add("on_run_start")

    def on_episode_start(self, run, episode):
        self._add("on_episode_start", episode)

    def on_step(self, run, episode, step):
        assert step.action is not None
        self._add("on_step", episode)

    def on_episode_end(self, run, episode):
        self._add("on_episode_end", episode)

    def on_run_end(self, run):
        assert run.summary is not None and run.wall_s > 0
        self._add("on_run_end")


class Boom:
    """Raises in ``hook`` of the episode ``episode_id`` (or of every episode)."""

    def __init__(self, hook: str = "on_step", episode_id: str | None = None):
        self.hook, self.episode_id = hook, episode_id

    def __getattr__(self, name):
        if name != self.hook:
            raise AttributeError(name)

        def fn(run, episode=None, *rest):
            if episode is None or self.episode_id in (None, episode.episode.episode_id):
                raise ValueError(f"probe failure in {name}")

        return fn


class WriterJobBoom:
    """Hands a writer-thread job that fails (a disk-full evidence write, say)."""

    def on_step(self, run, episode, step):
        def job():
            raise OSError("disk full")

        episode.submit(job)


class FileProbe(Probe):
    """A ``Probe`` that writes its events to ``path`` (JSON) at the end of the run: for a probe given on the command
    line of a real run, ``+callbacks.probe._target_=tests.callbacks.probe.FileProbe +callbacks.probe.path=...``."""

    def __init__(self, path: str):
        super().__init__()
        self.path = path

    def on_run_end(self, run):
        super().on_run_end(run)
        import json

        with open(self.path, "w", encoding="utf-8") as f:
            json.dump({"events": Probe.events, "agent_steps": run.summary.get("agent_steps")}, f)
