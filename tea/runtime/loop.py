"""Run one episode against a frame source, evaluating online.

A frame source yields the frame for a tick and is told the chosen action. Open loop (``RecordedFrames``): the
episode's recorded frames; ``online`` stops calling the agent as soon as the A2A verdict can no longer change;
``reference`` keeps the published loop horizon (or the agent's 3rd [STOP]). Both give identical SR / NE / ISR: the
online verdict is fixed only when no later prediction could change it. The horizon (``loop.horizon``): label
stop 9.08 s runs to 9.8 s (``released``, the authors' loop) or to 9.4 s (``exact``; ``tea.core.types.horizon_tick``).
``closed_loop``: the simulator (``tea.sim.SimulatorFrames``) renders each frame from the robot's pose and moves it
by the chosen action; the episode runs until [STOP], a collision end or the time limit (no A2A verdict).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Protocol

from tea.core.types import STOP, Episode, StepRecord, Subtask, format_time, horizon_tick
from tea.data.synth import load_gt_traversability
from tea.score.protocol import A2A, OnlineVerdict
from tea.method.agent import Agent, EpisodeState, PlanFailed
from tea.vlm.base import calls_made, note_calls

MODES = ("online", "reference", "closed_loop")
REFERENCE_MAX_STOPS = 3
# when the states after tick t's decision are logged (ISR reads the latest entry <= stop_t): at the next tick after
# an all-pending entry at 0 (the released log) | at t itself
STATES_LOGGED_AT = ("next_tick", "same_tick")


class FrameMissing(RuntimeError):
    pass


class FrameSource(Protocol):
    last_tick: int  # the loop runs ticks 0..last_tick at most

    def frame(self, tick: int) -> Any: ...  # what the agent sees at ``tick``

    def image(self, tick: int) -> Any: ...  # that frame again (evidence images)

    def gt_traversability(self, tick: int, robot: str = "dog") -> Any: ...  # the ground truth (synthetic splits)

    def advance(self, tick: int, rec: StepRecord) -> bool: ...  # the step's final action; True: episode over


class RecordedFrames:
    """Open loop: the recorded frames of an episode; actions change nothing."""

    closed_loop = False

    def __init__(self, episode: Episode, horizon: str = "released"):
        self.episode = episode
        self.last_tick = min(reference_horizon(episode, horizon), episode.last_frame_tick)
        self._last = None  # (tick, Frame) handed to the agent last: evidence reuses its bytes and pixels

    def frame(self, tick: int):
        if tick not in self.episode.frames:
            raise FrameMissing(f"{self.episode.episode_id}: frame {format_time(tick)} is missing")
        f = self.episode.frame(tick)
        self._last = (tick, f)
        return f

    def image(self, tick: int):
        """The Frame the agent saw at ``tick`` (the recorded one: read again if it is not the last)."""
        if self._last is not None and self._last[0] == tick:
            return self._last[1]
        return self.episode.frame(tick)

    def gt_traversability(self, tick: int, robot: str = "dog"):
        return load_gt_traversability(self.episode.path, tick, robot=robot)

    def advance(self, tick: int, rec: StepRecord) -> bool:
        return False


@dataclass
class EpisodeRun:
    episode: Episode
    mode: str
    records: list[StepRecord] = field(default_factory=list)
    subtasks: list[Subtask] = field(default_factory=list)
    state: EpisodeState | None = None
    error: str | None = None  # the episode could not be run (plan failure): scored as a failure, reason kept
    calls: int = 0
    wall_s: float = 0.0
    states_at: str = "same_tick"  # STATES_LOGGED_AT

    @property
    def predictions(self) -> dict[int, str | None]:
        return {r.tick: r.action for r in self.records}

    @property
    def states_log(self) -> list[tuple[int, list[str]]]:
        if self.states_at == "next_tick":
            first = [(0, ["pending"] * len(self.subtasks))] if self.subtasks else []
            return first + [(r.tick + 1, list(r.states)) for r in self.records]
        return [(r.tick, list(r.states)) for r in self.records]


def reference_horizon(episode: Episode, horizon: str = "released") -> int:
    """The last tick of the reference loop (``HORIZONS``)."""
    return horizon_tick(episode.label_stop_time, horizon)


def run_episode(agent: Agent, episode: Episode, protocol=None, mode: str = "online", on_step=None,
                frames: FrameSource | None = None, horizon: str = "released",
                states_at: str = "same_tick") -> EpisodeRun:
    """Query ``agent`` tick by tick. ``on_step(run, record)`` is called after every step, before the frame source
    is told the action (progress, evidence). ``frames`` defaults to the recorded frames (open loop) to ``horizon``;
    ``mode``: ``MODES``; ``states_at``: ``STATES_LOGGED_AT`` (the config's schema checks both)."""
    if mode == "closed_loop" and not getattr(frames, "closed_loop", False):
        raise ValueError("mode closed_loop needs a simulator frame source (tea.sim.SimulatorFrames)")
    frames = frames if frames is not None else RecordedFrames(episode, horizon)
    protocol = protocol or A2A
    run = EpisodeRun(episode, mode, states_at=states_at)
    t0 = time.perf_counter()
    try:
        state = agent.reset(episode)
    except PlanFailed as e:
        run.error = str(e)
        run.calls = e.plan.attempts if e.plan else 0
        run.state = EpisodeState(episode, plan=e.plan)
        run.wall_s = time.perf_counter() - t0
        return run  # (a planner that raised noted its calls on the error)
    try:
        return _steps(agent, episode, protocol, mode, on_step, frames, run, state, t0)
    except BaseException as e:  # a failed episode reports the calls it made: its steps' and the failed step's
        note_calls(e, state.calls + calls_made(e))
        raise


def _steps(agent, episode, protocol, mode, on_step, frames, run: EpisodeRun, state, t0: float) -> EpisodeRun:
    closed = mode == "closed_loop"
    run.state = state
    run.subtasks = list(state.subtasks)
    verdict = None if closed else OnlineVerdict(episode, protocol, max_stops=REFERENCE_MAX_STOPS)
    stops = 0
    try:
        for k in range(0, frames.last_tick + 1):
            rec = agent.act(state, k, frames.frame(k))  # a Frame: decoded at most once, only if someone needs pixels
            run.records.append(rec)
            if on_step is not None:
                on_step(run, rec)
            if frames.advance(k, rec):
                break
            if closed:
                continue
            fixed = verdict.observe(k, rec.action)
            stops += rec.action == STOP
            if mode == "online" and fixed:
                break
            if stops >= REFERENCE_MAX_STOPS:
                break
    finally:
        finish = getattr(agent, "finish", None)  # an agent holding a resource per episode (a remote policy's session)
        if callable(finish):
            finish(state)
    run.calls = state.calls
    run.wall_s = time.perf_counter() - t0
    return run
