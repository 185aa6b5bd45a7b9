import numpy as np
import pytest

from tea.method.decide import (
    DecisionMaker,
    all_done,
    apply_statement,
    decision_messages,
    initial_states,
    parse_decision,
    parse_statement,
    subtask_list_json,
)
from tea.core.types import Subtask
from tea.vlm.standins.scripted import ScriptedChatModel

SUBS = [Subtask(1, "walk to the bench", "always", "at the bench"), Subtask(2, "walk to the pots", "1 done", "Stop when at the pots")]
IMG = np.zeros((360, 640, 3), np.uint8)


def reply(action, statement="Subtask NO.1 keeps state of doing", thought="t"):
    return f"<thought>{thought}</thought><action>{action}</action><subtask_state>{statement}</subtask_state>"


@pytest.mark.parametrize("text,expected", [
    ("Subtask NO.2 changes from doing to done", (2, "doing", "done")),
    ("subtask no. 1 changes from pending to doing.", (1, "pending", "doing")),
    ("Subtask NO.3 keeps state of pending", (3, "pending", "pending")),
    ('Subtask 2 changes from "doing" to "done"', (2, "doing", "done")),
    ("nothing", None),
])
def test_parse_statement(text, expected):
    assert parse_statement(text) == expected


def test_state_machine_rules():
    s = initial_states(3)
    s, why = apply_statement(s, "Subtask NO.1 changes from pending to doing")
    assert s == ["doing", "pending", "pending"] and why is None
    same, why = apply_statement(s, "Subtask NO.1 changes from pending to doing")  # from-state must be current
    assert same == s and "is doing, not pending" in why
    same, why = apply_statement(s, "Subtask NO.2 changes from pending to doing")  # in order
    assert same == s and "earlier" in why
    s2, why = apply_statement(["pending"], "Subtask NO.1 changes from pending to done")  # never skip doing
    assert s2 == ["pending"] and "not allowed" in why
    s, _ = apply_statement(s, "Subtask NO.1 changes from doing to done")
    s, _ = apply_statement(s, "Subtask NO.2 changes from pending to doing")
    assert s == ["done", "doing", "pending"]
    back, why = apply_statement(s, "Subtask NO.2 changes from doing to pending")
    assert back == s and why
    assert apply_statement(s, "Subtask NO.9 keeps state of doing")[1] == "subtask 9 does not exist"
    assert not all_done(s) and all_done(["done", "done"]) and not all_done([])


@pytest.mark.parametrize("text,action", [
    (reply("[FORWARD]"), "[FORWARD]"),
    (reply("forward"), "[FORWARD]"),
    (reply(" [LEFT_ROTATE] "), "[LEFT ROTATE]"),
    (reply("Right Rotate"), "[RIGHT ROTATE]"),
    ("```\n" + reply("[STOP]") + "\n```", "[STOP]"),
    ("<ACTION>[FORWARD]</ACTION>", "[FORWARD]"),
    ("<action>[FORWARD]</action> <action>FORWARD</action>", "[FORWARD]"),
])
def test_parse_decision_forms(text, action):
    assert parse_decision(text).action == action


@pytest.mark.parametrize("text,problem", [
    ("<thought>x</thought>", "no <action> tag"),
    ("<action>jump</action>", "not one of the four actions"),
    ("<action>[FORWARD]</action><action>[STOP]</action>", "several different actions"),
])
def test_parse_decision_problems(text, problem):
    p = parse_decision(text)
    assert p.action is None and problem in p.problem


def test_decision_messages_shape_and_rethink():
    m = decision_messages(SUBS, ["doing", "pending"], IMG)
    assert "traversability map" not in m[0].joined_text()
    assert '"state": "doing"' in m[1].joined_text() and len(m[1].images) == 1
    r = decision_messages(SUBS, ["doing", "pending"], IMG, tmap=IMG + 1)
    assert "traversability map of the current image" in r[0].joined_text()
    assert "<traversability_map>" in r[0].joined_text()
    assert len(r[1].images) == 2 and r[1].content[-1] == "</traversability_map>"


def test_decider_repairs_then_succeeds():
    model = ScriptedChatModel(["gibberish", reply("[FORWARD]")])
    d = DecisionMaker(model, max_attempts=3).decide(SUBS, ["doing", "pending"], IMG)
    assert d.action == "[FORWARD]" and d.attempts == 2 and not d.fallback and d.error is None
    assert "repair" in d.raw


def test_decider_fallback_after_last_attempt():
    model = ScriptedChatModel(["x", "y"])
    d = DecisionMaker(model, max_attempts=2, fallback_action=None).decide(SUBS, ["doing", "pending"], IMG)
    assert d.action is None and d.fallback and d.error == "no <action> tag" and d.attempts == 2
    model = ScriptedChatModel(["x"])
    d = DecisionMaker(model, max_attempts=1, fallback_action="[FORWARD]").decide(SUBS, ["doing", "pending"], IMG)
    assert d.action == "[FORWARD]" and d.fallback


def test_premature_stop_is_reasked():
    model = ScriptedChatModel([reply("[STOP]"), reply("[FORWARD]")])
    d = DecisionMaker(model).decide(SUBS, ["doing", "pending"], IMG)
    assert d.action == "[FORWARD]" and d.attempts == 2
    assert "only allowed once every subtask is done" in model.calls[1].messages[-1].joined_text()
    # STOP together with the statement that finishes the last subtask is fine
    model = ScriptedChatModel([reply("[STOP]", "Subtask NO.2 changes from doing to done")])
    assert DecisionMaker(model).decide(SUBS, ["done", "doing"], IMG).action == "[STOP]"
    model = ScriptedChatModel([reply("[STOP]")])
    assert DecisionMaker(model, premature_stop="allow").decide(SUBS, ["doing", "pending"], IMG).action == "[STOP]"


def test_bad_fallback_rejected():
    from tea.runtime.config import problems
    from tests.runtime.test_config import quick_cfg  # the schema checks DecisionMaker's annotated choices

    assert [e.key for e in problems(quick_cfg("decider.fallback_action=[JUMP]"))] == ["decider.fallback_action"]


@pytest.mark.parametrize("text,expected", [
    ("Subtask NO.2 changes from 'doing' to 'done'", (2, "doing", "done")),
    ("Subtask NO.1 changes state from `pending` to **doing**", (1, "pending", "doing")),
    ("Subtask NO.3 keeps state of 'doing'", (3, "doing", "doing")),
    ("Subtask NO.3 keeps its state as doing", (3, "doing", "doing")),
])
def test_statement_with_quotes_and_emphasis(text, expected):
    assert parse_statement(text) == expected


def test_reasoning_without_opening_tag_is_dropped():
    text = "hmm <action>[FORWARD]</action> maybe not</think><action>[STOP]</action>"
    assert parse_decision(text).action == "[STOP]"


def test_fallback_stop_rejected_when_stop_needs_done():
    with pytest.raises(ValueError, match="bypass"):
        DecisionMaker(ScriptedChatModel([]), fallback_action="[STOP]")


def test_rejected_reply_statement_is_not_applied():
    from tea.method.agent import AgriVLNAgent

    class C:
        planner = None
        tea = None

    C.decider = DecisionMaker(ScriptedChatModel(["<subtask_state>Subtask NO.1 changes from pending to doing</subtask_state>"]),
                              max_attempts=1)
    agent = AgriVLNAgent(C(), tea=False)
    from tea.method.agent import EpisodeState

    st = EpisodeState(episode=None, subtasks=SUBS, states=["pending", "pending"])
    rec = agent.act(st, 0, IMG)
    assert rec.action is None and rec.decision.fallback and rec.states == ["pending", "pending"]


def test_subtask_list_json_is_the_indented_encoding_of_each_state():
    import json

    for states in (initial_states(2), ["done", "doing"], ["done", "doing"]):  # the repeat is served memoised
        want = json.dumps([dict(t.to_dict(), state=st) for t, st in zip(SUBS, states)], ensure_ascii=False, indent=1)
        assert subtask_list_json(SUBS, states) == want
    edited = [Subtask(1, "walk to the gate", "always", "at the gate"), SUBS[1]]  # same states, other text
    assert "gate" in subtask_list_json(edited, ["done", "doing"])


def test_rendered_prompts_are_memoised_by_template_and_values_and_still_checked():
    import pytest

    from tea.method import prompts
    a = prompts.render("decide_reminder", problem="no <action> tag")
    assert prompts.render("decide_reminder", problem="no <action> tag") is a  # filled once
    b = prompts.render("decide_reminder", problem="several different actions were given")
    assert a != b and "several different actions" in b
    assert prompts.render("decide_reminder", problem=3) == prompts.render("decide_reminder", problem="3")
    for _ in range(2):  # a missing value is an error every time, not once
        with pytest.raises(KeyError, match="needs a value"):
            prompts.render("decide_reminder")
