"""STL, the Subtask List module: an LLM turns the instruction W into an ordered list of subtasks.

Parsing is strict about structure and lenient about form; a reply that cannot be used is answered with a format
reminder (up to ``max_attempts`` model calls). An episode whose plan still cannot be parsed is recorded as failed
with the reason (``PlanResult.error``); it never crashes the run.
"""

from __future__ import annotations

import json
import re
import time
from dataclasses import dataclass, field
from typing import Annotated

from tea.method import prompts
from tea.core.params import ONE_UP
from tea.core.parsing import first_tag, strip_fences
from tea.core.types import Subtask
from tea.vlm.base import ChatModel, GenerationConfig, Message, note_calls

PROMPT_NAMES = ["stl_system", "stl_user", "stl_reminder"]
_KEYS = ("step", "subtask", "start_condition", "end_condition")


class PlanError(ValueError):
    """The planner's reply holds no usable subtask list; the message says why."""


def planner_messages(instruction: str) -> list[Message]:
    return [
        Message.text("system", prompts.load("stl_system")),
        Message.text("user", prompts.render("stl_user", instruction=instruction.strip())),
    ]


def _json_list(body: str) -> list:
    body = strip_fences(body).strip()
    try:
        data = json.loads(body)
    except json.JSONDecodeError:
        # models add prose around the list or trailing commas: take the outermost [...] and drop trailing commas
        m = re.search(r"\[.*\]", body, re.S)
        if not m:
            raise PlanError("the subtask list is not a JSON list") from None
        cleaned = re.sub(r",\s*([\]}])", r"\1", m.group(0))
        try:
            data = json.loads(cleaned)
        except json.JSONDecodeError as e:
            raise PlanError(f"the subtask list is not valid JSON ({e.msg} at line {e.lineno} column {e.colno})") from None
    if isinstance(data, dict):  # {"subtask_list": [...]}
        lists = [v for v in data.values() if isinstance(v, list)]
        if len(lists) == 1:
            data = lists[0]
    if not isinstance(data, list):
        raise PlanError("the subtask list is not a JSON list")
    return data


def parse_plan(text: str) -> tuple[list[Subtask], str]:
    """Reply text -> (subtasks, thought). Raises ``PlanError`` naming the problem.

    Steps are taken in list order and renumbered 1..n (a model that numbers from 0 or skips is still usable).
    """
    body = first_tag(text, "subtask_list")
    if body is None:
        raise PlanError("no <subtask_list> tag")
    items = _json_list(body)
    if not items:
        raise PlanError("the subtask list is empty")
    out: list[Subtask] = []
    for i, item in enumerate(items, start=1):
        if not isinstance(item, dict):
            raise PlanError(f"subtask {i} is not a JSON object")
        missing = [k for k in _KEYS[1:] if k not in item]
        if missing:
            raise PlanError(f"subtask {i} lacks {', '.join(missing)}")
        out.append(Subtask(step=i, **{k: str(item[k]).strip() for k in _KEYS[1:]}))
    return out, first_tag(text, "thought") or ""


@dataclass
class PlanResult:
    subtasks: list[Subtask] | None
    thought: str = ""
    raw: list[str] = field(default_factory=list)  # every reply, repair turns included
    attempts: int = 0
    error: str | None = None
    prompt_tokens: int = 0
    completion_tokens: int = 0
    latency_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.subtasks is not None


class Planner:
    def __init__(self, model: ChatModel, gen: GenerationConfig | None = None,
                 max_attempts: Annotated[int, ONE_UP] = 3):
        self.model = model
        self.gen = gen or GenerationConfig()
        self.max_attempts = max(1, int(max_attempts))

    def plan(self, instruction: str) -> PlanResult:
        messages = planner_messages(instruction)
        res = PlanResult(subtasks=None)
        t0 = time.perf_counter()
        for attempt in range(1, self.max_attempts + 1):
            try:
                reply = self.model.chat(messages, self.gen)  # InfrastructureError propagates: not a wrong answer
            except Exception as e:
                note_calls(e, attempt)
                raise
            res.attempts = attempt
            res.raw.append(reply.text)
            res.prompt_tokens += reply.prompt_tokens
            res.completion_tokens += reply.completion_tokens
            try:
                res.subtasks, res.thought = parse_plan(reply.text)
                res.error = None
                break
            except PlanError as e:
                res.error = str(e)
                reminder = prompts.render("stl_reminder", problem=str(e))
                messages = messages + [Message.text("assistant", reply.text), Message.text("user", reminder)]
        res.latency_s = time.perf_counter() - t0
        return res
