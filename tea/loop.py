"""Run one episode against its recorded frames (the open-loop A2A protocol), evaluating online.

``online`` stops calling the agent as soon as the A2A verdict can no longer change; ``reference`` keeps the
published loop horizon (label stop + 0.4 s, or the agent's 3rd [STOP]). Both give identical SR / NE / ISR: the
online verdict is fixed only when no later prediction could change it.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from tea.agent import Agent, EpisodeState, PlanFailed
from tea.types import Action, Episode, StepRecord, Subtask, format_time, ticks_until

MODES = ("online", "reference")
REFERENCE_TAIL_S = 0.4
REFERENCE_MAX_STOPS = 3


class FrameMissing(RuntimeError):
    pass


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

    @property
    def predictions(self) -> dict[int, str | None]:
        return {r.tick: r.action for r in self.records}

    @property
    def states_log(self) -> list[tuple[int, list[str]]]:
        return [(r.tick, list(r.states)) for r in self.records]


def reference_horizon(episode: Episode) -> int:
    return ticks_until(episode.label_stop_time + REFERENCE_TAIL_S)


def run_episode(agent: Agent, episode: Episode, protocol=None, mode: str = "online", on_step=None) -> EpisodeRun:
    """Query ``agent`` tick by tick. ``on_step(run, record)`` is called after every step (progress, evidence)."""
    from tea.evaluate import A2A, OnlineVerdict

    if mode not in MODES:
        raise ValueError(f"mode must be one of {MODES}, got {mode!r}")
    protocol = protocol or A2A
    run = EpisodeRun(episode, mode)
    t0 = time.perf_counter()
    try:
        state = agent.reset(episode)
    except PlanFailed as e:
        run.error = str(e)
        run.calls = e.plan.attempts if e.plan else 0
        run.state = EpisodeState(episode, plan=e.plan)
        run.wall_s = time.perf_counter() - t0
        return run
    run.state = state
    run.subtasks = list(state.subtasks)
    verdict = OnlineVerdict(episode, protocol, max_stops=REFERENCE_MAX_STOPS)
    last = min(reference_horizon(episode), episode.last_frame_tick)
    stops = 0
    for k in range(0, last + 1):
        if k not in episode.frames:
            raise FrameMissing(f"{episode.episode_id}: frame {format_time(k)} is missing")
        rec = agent.act(state, k, episode.frame(k))  # a Frame: decoded at most once, only if someone needs pixels
        run.records.append(rec)
        if on_step is not None:
            on_step(run, rec)
        fixed = verdict.observe(k, rec.action)
        stops += rec.action == Action.STOP.value
        if mode == "online" and fixed:
            break
        if stops >= REFERENCE_MAX_STOPS:
            break
    run.calls = state.calls
    run.wall_s = time.perf_counter() - t0
    return run
