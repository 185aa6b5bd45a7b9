"""Agents: ``reset(episode) -> state`` and ``act(state, tick, image) -> StepRecord``.

All per-episode state lives in the object ``reset`` returns (no globals), so many episodes can run at once
against one server or one batched local model. Random, fixed and oracle agents are the floors and the ceiling.
"""

from __future__ import annotations

import random
import time
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol

import numpy as np

from tea.method.decide import DecisionMaker, initial_states
from tea.method.plan import Planner, PlanResult
from tea.core.types import AGENT_ACTIONS, FORWARD, STOP, WAIT, Decision, Episode, Frame, StepRecord, Subtask, tick_ms


class PlanFailed(RuntimeError):
    """The STL module produced no usable subtask list; the episode is recorded as failed with this reason."""

    def __init__(self, reason: str, plan: PlanResult | None = None):
        super().__init__(reason)
        self.plan = plan


@dataclass
class EpisodeState:
    episode: Episode
    subtasks: list[Subtask] = field(default_factory=list)
    states: list[str] = field(default_factory=list)
    plan: PlanResult | None = None
    rng: random.Random | None = None
    calls: int = 0  # model calls this episode asked for (repairs, classifier and rethinks included; cache hits too)
    speculative_discarded: int = 0  # speculative classifications whose decision was a rotation (not in ``calls``)
    last_decided: str | None = None  # the previous step's decided action (adaptive speculation predicts from it)


class Agent(Protocol):
    name: str
    uses_tea: bool

    def reset(self, episode: Episode) -> EpisodeState: ...

    def act(self, state: EpisodeState, tick: int, image: "Frame | np.ndarray") -> StepRecord: ...


def _plain_step(tick: int, action: str, thought: str, state: EpisodeState) -> StepRecord:
    return StepRecord(tick=tick, action=action, decision=Decision(action=action, thought=thought, attempts=0),
                      states=list(state.states))


class RandomAgent:
    """Uniform action each step, seeded per episode (the paper's 'Random' floor)."""

    uses_tea = False

    def __init__(self, components: Any = None, seed: int = 0):
        self.seed = int(seed)
        self.name = f"random(seed={self.seed})"

    def reset(self, episode: Episode) -> EpisodeState:
        return EpisodeState(episode, rng=random.Random(f"{self.seed}:{episode.episode_id}"))

    def act(self, state: EpisodeState, tick: int, image: np.ndarray) -> StepRecord:
        assert state.rng is not None
        return _plain_step(tick, state.rng.choice(AGENT_ACTIONS), "uniform random action", state)


class FixedAgent:
    """Always the same action (the paper's 'Fixed' floor: always FORWARD)."""

    uses_tea = False

    def __init__(self, components: Any = None, action: Literal[AGENT_ACTIONS] = FORWARD):
        self.action = action
        self.name = f"fixed({action})"

    def reset(self, episode: Episode) -> EpisodeState:
        return EpisodeState(episode)

    def act(self, state: EpisodeState, tick: int, image: np.ndarray) -> StepRecord:
        return _plain_step(tick, self.action, "fixed action", state)


def oracle_action(episode: Episode, tick: int) -> str:
    """The label's action at ``tick``: WAIT -> the next segment's action; [STOP] from the last scanned tick
    at or before the label stop time onwards, so the evaluator finds a valid stop even when the hand-annotated
    stop time is off the 0.2 s grid."""
    if tick >= episode.label_stop_tick:
        return STOP
    t = tick_ms(tick)
    spans = episode.labels
    for i, s in enumerate(spans):
        if s.start_ms <= t < s.end_ms:
            return next((x.action for x in spans[i:] if x.action != WAIT), STOP)
    return STOP


class OracleAgent:
    """Replays the labels: a ceiling and a sanity check of the whole pipeline (SR must be 1)."""

    uses_tea = False
    name = "oracle"

    def __init__(self, components: Any = None):
        pass

    def reset(self, episode: Episode) -> EpisodeState:
        return EpisodeState(episode)

    def act(self, state: EpisodeState, tick: int, image: np.ndarray) -> StepRecord:
        return _plain_step(tick, oracle_action(state.episode, tick), "label replay", state)


class AgriVLNAgent:
    """The AgriVLN backbone (STL + decision-maker), with the TEA module as a post-processing layer when given.

    TEA runs only when the decided action is [FORWARD] or [STOP]; if it alarms, the same decision-maker is asked
    again with the traversability map, and the new decision replaces the old one. The subtask state statement of
    the final decision is the one applied.

    TEA's stages one and two depend on the frame only: ``tea.start(frame)`` hands them over before the decision and
    the step collects them after it (``TEAModule.start``: an executor may run them concurrently with the decision,
    with the same results); a discarded head start is counted in ``EpisodeState.speculative_discarded``.
    """

    def __init__(self, components: Any, tea: bool = True, name: str | None = None):
        self.planner: Planner = components.planner
        self.decider: DecisionMaker = components.decider
        self.tea = components.tea if tea else None
        self.uses_tea = self.tea is not None
        self.name = name or ("tea-agrivln" if self.uses_tea else "agrivln")
        # (format, quality) the decision backend sends images in, when it sends bytes: an alarm's map is then drawn
        # and encoded in TEA's draw pool for the rethink, not on this thread
        enc = getattr(getattr(self.decider, "model", None), "image_encoding", None)
        self.map_encoding = enc if isinstance(enc, tuple) and len(enc) == 2 else None

    def reset(self, episode: Episode) -> EpisodeState:
        plan = self.planner.plan(episode.instruction)
        if not plan.ok:
            raise PlanFailed(f"subtask list unusable after {plan.attempts} attempts: {plan.error}", plan)
        subtasks = list(plan.subtasks or [])
        return EpisodeState(episode, subtasks, initial_states(len(subtasks)), plan=plan, calls=plan.attempts)

    def act(self, state: EpisodeState, tick: int, image: "Frame | np.ndarray") -> StepRecord:
        frame = Frame.of(image, tick=tick)  # one frame for every role and retry of this step
        pending = self.tea.start(frame, state.last_decided) if self.tea is not None else None
        t0 = time.perf_counter()
        try:
            d = self.decider.decide(state.subtasks, state.states, frame)
        except BaseException:
            if pending is not None:
                pending.discard()
            raise
        state.calls += d.attempts
        state.last_decided = d.action
        rec = StepRecord(tick=tick, action=d.action, decision=d)
        rec.timings["decide_s"] = time.perf_counter() - t0
        final = d
        if pending is not None and d.action in (FORWARD, STOP):
            est, est_s, waited = pending.result()
            if waited is not None:
                rec.timings["tea_wait_s"] = waited  # what the step waited beyond the decision
            res = self.tea.judge(est, d.action, self.map_encoding, tick)
            rec.timings["tea_s"] = est_s
            rec.timings.update(res.timings)
            rec.alarm, rec.s_plus, rec.s_minus = res.alarm, res.s_plus, res.s_minus
            rec.tea_thought = res.tmap.thought
            rec.positive, rec.negative, rec.n_segments = res.tmap.positive, res.tmap.negative, len(res.tmap.segments)
            rec.tea_result = res  # in memory only, for evidence images
            state.calls += res.classifier_calls  # logical calls: the same with or without a warm cache
            if res.alarm:  # rethink with the traversability map O
                t2 = time.perf_counter()
                r = self.decider.decide(state.subtasks, state.states, frame, res.map_image)
                state.calls += r.attempts
                rec.rethink, final = r, r
                rec.action = r.action
                rec.timings["rethink_s"] = time.perf_counter() - t2
        elif pending is not None and pending.discard():
            state.speculative_discarded += 1
        state.states = self.decider.next_states(state.states, final)  # a rejected reply's statement: per the rules
        rec.states = list(state.states)
        return rec
