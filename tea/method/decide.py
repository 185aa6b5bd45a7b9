"""The decision-maker D and the subtask state machine (SPEC section 4).

D sees only the subtask list with states and the current image (plus, when TEA alarms, the traversability map)
and answers with a thought, one action and one state statement. Subtasks complete in order, pending -> doing ->
done, never skipping doing; a statement changes a state only if its "from" state is the current one.

The authors' released code reads replies more loosely (``DecisionMaker``'s ``action_parser``, ``statement_rules``,
``statement_tag``; docs/fidelity.md): the first ``<action>`` as written, any change whose "from" state matches.
"""

from __future__ import annotations

import functools
import json
import re
import time
from dataclasses import dataclass
from typing import Annotated, Literal

import numpy as np

from tea.method import prompts
from tea.core.params import ONE_UP
from tea.core.parsing import exact_tag, normalize_action, tag_contents
from tea.core.types import AGENT_ACTIONS, STOP, Decision, Frame, Subtask
from tea.vlm.base import ChatModel, GenerationConfig, Message, note_calls

PROMPT_NAMES = ["decide_system", "decide_user", "decide_reminder", "decide_map_sentence", "decide_map_input"]

# ----------------------------------------------------------------------------- the state machine

_Q = r"[\"'`*_]*"  # quotes, backticks or markdown emphasis around a state word
_CHANGE = re.compile(
    rf"subtask\s*(?:no\.?|number|#)?\s*(\d+)\D{{0,12}}?changes?\s+(?:its\s+)?(?:state\s+)?from\s+{_Q}(pending|doing|done){_Q}"
    rf"\s+to\s+{_Q}(pending|doing|done){_Q}",
    re.I,
)
_KEEP = re.compile(
    rf"subtask\s*(?:no\.?|number|#)?\s*(\d+)\D{{0,12}}?keeps?\s+(?:the\s+|its\s+)?state\s+(?:of\s+|as\s+)?{_Q}(pending|doing|done){_Q}",
    re.I,
)
_ALLOWED = {("pending", "doing"), ("doing", "done")}
_RELEASED_CHANGE = re.compile(r"NO\.(\d+)\s+changes from (\w+)\s+to (\w+)")  # case-sensitive, as released


def initial_states(n: int) -> list[str]:
    return ["pending"] * n


def parse_statement(text: str) -> tuple[int, str, str] | None:
    """``"Subtask NO.2 changes from doing to done"`` -> (2, "doing", "done"); keeps -> (n, A, A); else None."""
    if not text:
        return None
    m = _CHANGE.search(text)
    if m:
        return int(m.group(1)), m.group(2).lower(), m.group(3).lower()
    m = _KEEP.search(text)
    if m:
        s = m.group(2).lower()
        return int(m.group(1)), s, s
    return None


def apply_statement(states: list[str], statement: str) -> tuple[list[str], str | None]:
    """Apply one state statement. Returns (new states, reason it was not applied or None)."""
    parsed = parse_statement(statement)
    if parsed is None:
        return list(states), "no state statement"
    n, a, b = parsed
    if not 1 <= n <= len(states):
        return list(states), f"subtask {n} does not exist"
    if a == b:
        return list(states), None
    if states[n - 1] != a:
        return list(states), f"subtask {n} is {states[n - 1]}, not {a}"
    if (a, b) not in _ALLOWED:
        return list(states), f"{a} -> {b} is not allowed"
    if b == "doing" and any(s != "done" for s in states[: n - 1]):
        return list(states), f"subtask {n} cannot start before the earlier subtasks are done"
    return [*states[: n - 1], b, *states[n:]], None


def apply_statement_released(states: list[str], statement: str) -> tuple[list[str], str | None]:
    """The released code's rule: a statement containing "change" and matching ``NO.n changes from A to B`` sets
    subtask n to B (any word) when A is its current state; no order or transition check; anything else keeps."""
    if not statement or "change" not in statement:
        return list(states), None if statement and "keep" in statement else "no state statement"
    m = _RELEASED_CHANGE.search(statement)
    if not m:
        return list(states), "no 'NO.n changes from A to B' in the statement"
    n, a, b = int(m.group(1)), m.group(2), m.group(3)
    if not 1 <= n <= len(states):
        return list(states), f"subtask {n} does not exist"
    if states[n - 1] != a:
        return list(states), f"subtask {n} is {states[n - 1]}, not {a}"
    return [*states[: n - 1], b, *states[n:]], None


def all_done(states: list[str]) -> bool:
    return bool(states) and all(s == "done" for s in states)


# ----------------------------------------------------------------------------- messages and parsing


def subtask_list_json(subtasks: list[Subtask], states: list[str]) -> str:
    # every step of an episode renders the same list until a state changes: the indented (pure-Python) encoding
    # is made once per distinct list
    return _subtask_list_json(tuple(tuple(s.to_dict().items()) for s in subtasks), tuple(states))


@functools.lru_cache(maxsize=1024)
def _subtask_list_json(subtasks: tuple, states: tuple) -> str:
    items = [dict(s, state=st) for s, st in zip(subtasks, states)]
    return json.dumps(items, ensure_ascii=False, indent=1)


def with_statement_tag(text: str, tag: str) -> str:
    """A decision prompt (written with ``<subtask_state>``) asking for the statement in ``<tag>`` instead."""
    return text if tag == "subtask_state" else re.sub(r"<(/?)subtask_state>", rf"<\1{tag}>", text)


def decision_messages(
    subtasks: list[Subtask], states: list[str], image: "Frame | np.ndarray", tmap: "Frame | np.ndarray | None" = None,
    layout: str = "tagged", statement_tag: str = "subtask_state",
) -> list[Message]:
    """The image parts are passed through as given: a ``Frame`` is encoded once for every call and retry.

    ``tagged``: [subtask list text ending in <current_image>, I, "</current_image>"] (+ the map between
    <traversability_map> tags on a rethink); ``released``: [the subtask list (JSON, indent 3) in <subtask_list>, I]
    (+ the map), as the released code sends them. A rethink adds the map sentence to the system prompt either way.
    """
    rethink = tmap is not None
    system = with_statement_tag(prompts.render(
        "decide_system",
        map_sentence=prompts.load("decide_map_sentence").rstrip("\n") if rethink else "",
        map_input=prompts.load("decide_map_input").rstrip("\n") if rethink and layout == "tagged" else "",
    ), statement_tag)
    if layout == "released":
        items = [dict(s.to_dict(), state=st) for s, st in zip(subtasks, states)]
        text = "<subtask_list>\n" + json.dumps(items, indent=3, ensure_ascii=False) + "\n</subtask_list>"
        return [Message.text("system", system), Message("user", [text, image] + ([tmap] if rethink else []))]
    user: list = [prompts.render("decide_user", subtask_list=subtask_list_json(subtasks, states)), image, "</current_image>"]
    if rethink:
        user += ["<traversability_map>", tmap, "</traversability_map>"]
    return [Message.text("system", system), Message("user", user)]


@dataclass
class ParsedDecision:
    action: str | None
    thought: str
    statement: str
    problem: str | None  # None when the reply is fully usable


def parse_decision_released(text: str, statement_tag: str = "state") -> ParsedDecision:
    """The released reading: the first <action>, <thought> and statement tag of the raw text (``<think>`` blocks
    included), the action kept as written (``Forward`` stays ``Forward`` and is judged wrong)."""
    action = exact_tag(text, "action")
    return ParsedDecision(action, exact_tag(text, "thought") or "", exact_tag(text, statement_tag) or "",
                          None if action is not None else "no <action> tag")


def parse_decision(text: str, statement_tag: str = "subtask_state") -> ParsedDecision:
    thought = (tag_contents(text, "thought") or [""])[0]
    statement = (tag_contents(text, statement_tag) or [""])[-1]
    actions = tag_contents(text, "action")
    if not actions:
        return ParsedDecision(None, thought, statement, "no <action> tag")
    norm = [normalize_action(a) for a in actions]
    valid = {a for a in norm if a is not None}
    if not valid:
        return ParsedDecision(None, thought, statement, f"the action {actions[0][:40]!r} is not one of the four actions")
    if len(valid) > 1:
        return ParsedDecision(None, thought, statement, "several different actions were given")
    return ParsedDecision(valid.pop(), thought, statement, None)


class DecisionMaker:
    """Asks D, repairs unusable replies with a reminder, applies the configured fallback after the last attempt.

    ``premature_stop``: what to do with ``[STOP]`` while some subtask is not done (after this reply's own
    statement): ``reask`` treats it as unusable (reminder, then fallback), ``allow`` keeps it.
    ``statement_tag``: the tag the prompt asks the statement in and the parser reads (``subtask_state`` | ``state``).
    ``action_parser``: ``tea`` (tolerant tags, ``<think>`` dropped, the action normalised, several different
    actions unusable) | ``released`` (``parse_decision_released``). ``statement_rules``: ``checked``
    (``apply_statement``) | ``released`` (``apply_statement_released``). ``failed_statement``: the statement of a
    reply that stayed unusable is ``drop``-ped or ``apply``-ed (released). ``message_layout``: ``decision_messages``.
    """

    def __init__(
        self,
        model: ChatModel,
        gen: GenerationConfig | None = None,
        max_attempts: Annotated[int, ONE_UP] = 3,
        fallback_action: Literal[AGENT_ACTIONS] | None = None,
        premature_stop: Literal["reask", "allow"] = "reask",
        statement_tag: Literal["subtask_state", "state"] = "subtask_state",
        action_parser: Literal["tea", "released"] = "tea",
        statement_rules: Literal["checked", "released"] = "checked",
        failed_statement: Literal["drop", "apply"] = "drop",
        message_layout: Literal["tagged", "released"] = "tagged",
    ):
        # the choices and ranges are the schema's (the annotations); this rule joins two keys
        if fallback_action == STOP and premature_stop == "reask":
            raise ValueError("fallback_action [STOP] would bypass the rule that STOP needs every subtask done")
        self.model = model
        self.gen = gen or GenerationConfig()
        self.max_attempts = max(1, int(max_attempts))
        self.fallback_action = fallback_action
        self.premature_stop = premature_stop
        self.statement_tag = statement_tag
        self.action_parser = action_parser
        self.statement_rules = statement_rules
        self.failed_statement = failed_statement
        self.message_layout = message_layout

    def parse(self, text: str) -> ParsedDecision:
        released = self.action_parser == "released"
        return (parse_decision_released if released else parse_decision)(text, self.statement_tag)

    def apply(self, states: list[str], statement: str) -> tuple[list[str], str | None]:
        """One statement under this decision-maker's rules."""
        return (apply_statement_released if self.statement_rules == "released" else apply_statement)(states, statement)

    def next_states(self, states: list[str], d: Decision) -> list[str]:
        """The states after decision ``d`` (a reply that stayed unusable: its statement per ``failed_statement``)."""
        if d.fallback and self.failed_statement == "drop":
            return list(states)
        return self.apply(states, d.state_statement)[0]

    def decide(
        self, subtasks: list[Subtask], states: list[str], image: "Frame | np.ndarray",
        tmap: "Frame | np.ndarray | None" = None,
    ) -> Decision:
        messages = decision_messages(subtasks, states, image, tmap, self.message_layout, self.statement_tag)
        d = Decision(action=None, attempts=0)
        raws: list[str] = []
        t0 = time.perf_counter()
        parsed = None
        for attempt in range(1, self.max_attempts + 1):
            try:
                reply = self.model.chat(messages, self.gen)
            except Exception as e:  # the calls this decision made, the failed one included
                note_calls(e, attempt)
                raise
            d.attempts = attempt
            d.prompt_tokens += reply.prompt_tokens
            d.completion_tokens += reply.completion_tokens
            raws.append(reply.text)
            parsed = self.parse(reply.text)
            problem = parsed.problem
            if problem is None and parsed.action == STOP and self.premature_stop == "reask" \
                    and not all_done(self.apply(states, parsed.statement)[0]):  # the states after its own statement
                problem = "[STOP] is only allowed once every subtask is done"
            if problem is None:
                d.action, d.error = parsed.action, None
                break
            d.error = problem
            reminder = with_statement_tag(prompts.render("decide_reminder", problem=problem), self.statement_tag)
            messages = messages + [Message.text("assistant", reply.text), Message.text("user", reminder)]
        if d.error is not None:
            d.action, d.fallback = self.fallback_action, True
        assert parsed is not None
        d.thought, d.state_statement = parsed.thought, parsed.statement
        d.raw = "\n\n----- repair -----\n\n".join(raws)
        d.latency_s = time.perf_counter() - t0
        return d
