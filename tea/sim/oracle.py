"""The oracle in closed loop: replay the labelled motion by time.

The open-loop oracle (``tea.method.agent.OracleAgent``) answers the label's action at each tick's time and [WAIT] with
the next action; in a simulator that would walk on through the [WAIT] and drift at every off-grid boundary.
This one replays the labelled *motion* ([WAIT] spans dropped: the robot has no idle action): each segment lasts
round(duration / 0.2 s) steps, rotations carry their rounding error into the next rotation (so the heading
error never exceeds half a step of rotation), then [STOP]. It reads only the labels, like the open-loop oracle.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Sequence

from tea.method.agent import EpisodeState, OracleAgent, _plain_step
from tea.core.types import LEFT, RIGHT, STEP_MS, STOP, WAIT, Episode, LabelSpan, StepRecord


def motion_schedule(labels: Sequence[LabelSpan]) -> list[str]:
    """Per-step actions that replay the labelled motion; [STOP] follows (not included)."""
    out: list[str] = []
    carry = 0  # ms of rotation executed minus labelled (signed, left positive)
    for s in labels[:-1]:
        if s.action == WAIT:
            continue
        dur = s.end_ms - s.start_ms
        if s.action in (LEFT, RIGHT):
            sign = 1 if s.action == LEFT else -1
            n = max(0, (2 * (dur - sign * carry) + STEP_MS) // (2 * STEP_MS))  # round half up, integer ms
            carry += sign * (n * STEP_MS - dur)
        else:
            n = max(0, (2 * dur + STEP_MS) // (2 * STEP_MS))
        out.extend([s.action] * n)
    return out


@dataclass
class ReplayState(EpisodeState):
    schedule: list[str] = field(default_factory=list)


class MotionReplayOracle:
    """``reset``/``act`` like every agent; the closed-loop stand-in for ``OracleAgent`` (named so in run.json)."""

    uses_tea = False
    name = "oracle(motion replay)"

    def reset(self, episode: Episode) -> ReplayState:
        return ReplayState(episode, schedule=motion_schedule(episode.labels))

    def act(self, state: ReplayState, tick: int, image) -> StepRecord:
        a = state.schedule[tick] if tick < len(state.schedule) else STOP
        return _plain_step(tick, a, "labelled motion replay", state)


def closed_loop_agent(agent):
    """The agent to run in closed loop: the open-loop oracle becomes the motion replay; every other agent as is."""
    return MotionReplayOracle() if isinstance(agent, OracleAgent) else agent
