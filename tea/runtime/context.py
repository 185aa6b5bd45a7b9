"""The hook protocol of a run and the objects its callbacks receive (Lightning-style; the built-ins: tea.callbacks).

A callback is any object with some of these methods (``tea.callbacks.base.Callback`` has them all as no-ops)::

    on_run_start(run: RunContext)                               main thread, after the run folder is locked
    on_episode_start(run, episode: EpisodeContext)              the episode's worker thread, before its first step
    on_step(run, episode, step: StepRecord)                     the worker thread, after each agent step
    on_episode_end(run, episode)                                the worker thread, once per started episode,
                                                                finished or not (episode.finished / .error); its
                                                                files are in episode.folder, not yet renamed
    on_run_end(run)                                             main thread, after summary.json (run.summary)
    on_exception(run, exc)                                      main thread, when the run raises (CallbackError too)
    preflight()                                                 during pre-flight: raise PreflightError to refuse

``StepRecord`` is ``tea.core.types.StepRecord`` (tick, time, action, decision, rethink, alarm, S+ / S-, thoughts,
states, timings, ``tea_result``). ``step.tea_result`` (masks, overlays, the map) is released as soon as every
``on_step`` returned: a callback that needs it later hands ``copy.copy(step)`` to ``episode.submit``. With
``workers > 1`` the episode hooks of different episodes run concurrently: a callback guards its shared state.

An episode whose frame source cannot be built (closed loop: a broken world) gets no hooks; it is in errors.json.

A hook that raises stops the run: its name and hook are reported (``CallbackError``), the episode it was working
on is not written, finished episodes stay as they are, the summary is written and the process exits 1. Jobs given
to ``episode.submit`` count as the callback's: one that raises stops the run the same way.
"""

from __future__ import annotations

import logging
import threading
from concurrent.futures import Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable

if TYPE_CHECKING:  # for the annotations only: importing the method and the loop here would load them for every callback
    from omegaconf import DictConfig

    from tea.core.types import Episode
    from tea.method.alarm import AlarmRule
    from tea.method.tea_module import TEAConfig
    from tea.runtime.loop import EpisodeRun, FrameSource

log = logging.getLogger("tea")
HOOKS = ("on_run_start", "on_episode_start", "on_step", "on_episode_end", "on_run_end", "on_exception")


class CallbackError(RuntimeError):
    """A callback raised: the run stops (exit 1) with this one line."""

    def __init__(self, name: str, hook: str, exc: BaseException):
        self.name, self.hook = name, hook
        super().__init__(f"callback {name!r} failed in {hook}: {type(exc).__name__}: {exc}")


@dataclass
class RunContext:
    """What every hook receives: the run as a whole. Read-only for callbacks except where noted."""

    cfg: DictConfig               # the composed run config (secrets are values of env vars, never here)
    out: Path                     # the run folder (results/<name>, or its shard-i-of-n/)
    name: str
    mode: str                     # online | reference | closed_loop
    protocol: str                 # the A2A protocol's name (tea.score.protocol.PROTOCOLS)
    agent: str                    # the agent's name (tea-agrivln, agrivln, oracle, ...)
    tea: TEAConfig | None = None  # the method's settings when the agent runs TEA
    alarm: AlarmRule | None = None  # its alarm rule (AlarmInput -> bool) when it runs TEA
    episodes: list[Episode] = field(default_factory=list)  # the run's selection, dataset order
    todo: list[Episode] = field(default_factory=list)      # those this invocation runs (the rest finished before)
    stop: threading.Event = field(default_factory=threading.Event)  # set once the run is stopping
    summary: dict | None = None   # summary.json's object, set before on_run_end
    interrupted: bool = False     # Ctrl-C / SIGTERM / a callback stopped the run
    wall_s: float = 0.0           # the run's wall time, set before on_run_end

    @property
    def closed_loop(self) -> bool:
        return self.mode == "closed_loop"


@dataclass
class EpisodeContext:
    """One episode while it runs. ``folder`` is its temporary folder: what a callback writes there (directly in
    ``on_episode_end`` or through ``submit``) becomes part of the episode atomically, when it is renamed into place
    after ``on_episode_end`` returned and every submitted job finished."""

    episode: Episode
    index: int                    # 0-based order in which this run started its episodes
    folder: Path                  # the temporary episode folder (renamed to out/<episode_id>/ when complete)
    frames: FrameSource           # .image(tick), .gt_traversability(tick, robot); closed loop also .sim
    steps: int = 0                # agent steps so far
    phase: str = "steps"          # steps -> writing (its last step is done: its files are being written)
    run: EpisodeRun | None = None  # records, subtasks, plan state; set before on_episode_end
    result: dict | None = None    # the episode's row (evaluate.json + calls, steps, wall_s, ...), None: not finished
    error: str | None = None      # why it did not finish (None when it did)
    state: dict = field(default_factory=dict)      # callbacks' per-episode scratch (key: something of their own)
    jobs: list[Future] = field(default_factory=list)
    _submit: Callable | None = field(default=None, repr=False)
    _current: str = field(default="", repr=False)  # the callback whose hook is running (names its jobs)

    @property
    def finished(self) -> bool:
        return self.result is not None

    def submit(self, fn: Callable, *args) -> Future:
        """Run ``fn(*args)`` on a writer thread, joined before the episode folder is renamed into place."""
        name, hook = self._current or "?", "a writer job"

        def job(*a):
            try:
                return fn(*a)
            except Exception as e:
                raise CallbackError(name, hook, e) from e

        f = self._submit(job, *args)
        self.jobs.append(f)
        return f


class CallbackList:
    """Calls each hook on every callback in config order; a hook that raises becomes a ``CallbackError``."""

    def __init__(self, callbacks: dict[str, Any]):
        self.items = [(n, c) for n, c in callbacks.items() if c is not None]
        # only callbacks that define a hook are called for it: on_step runs ~1000 times per episode
        self._by_hook = {h: [(n, getattr(c, h)) for n, c in self.items if _defines(c, h)] for h in HOOKS}

    def call(self, hook: str, *args, episode: EpisodeContext | None = None) -> None:
        for name, fn in self._by_hook[hook]:
            if episode is not None:
                episode._current = name
            try:
                fn(*args)
            except CallbackError:
                raise
            except Exception as e:
                raise CallbackError(name, hook, e) from e

    def on_exception(self, run: RunContext, exc: BaseException) -> None:
        """Every callback is told, whatever the others do (a tracker closes its run as failed)."""
        for name, fn in self._by_hook["on_exception"]:
            try:
                fn(run, exc)
            except Exception as e:
                log.warning("callback %r failed in on_exception: %s: %s", name, type(e).__name__, e)

    def preflight_checks(self) -> list[tuple[str, Callable[[], None]]]:
        return [(n, c.preflight) for n, c in self.items if _defines(c, "preflight")]


def _defines(callback: Any, hook: str) -> bool:
    """The callback has the hook and it is not the no-op of ``tea.callbacks.base.Callback``."""
    fn = getattr(callback, hook, None)
    return callable(fn) and not getattr(fn, "__tea_noop__", False)
