import pytest

from tea.method.plan import PlanError, Planner, parse_plan, planner_messages
from tea.vlm.standins.scripted import ScriptedChatModel

GOOD = """<thought>two parts</thought>
<subtask_list>
[{"step": 1, "subtask": "Walk along the path", "start_condition": "always", "end_condition": "reach the blue bench"},
 {"step": 2, "subtask": "Turn left and walk to the red pots", "start_condition": "subtask 1 done", "end_condition": "Stop when at the red pots"}]
</subtask_list>"""


def test_parse_good_plan():
    subs, thought = parse_plan(GOOD)
    assert thought == "two parts"
    assert [s.step for s in subs] == [1, 2]
    assert subs[0].start_condition == "always" and subs[1].end_condition.startswith("Stop when")


@pytest.mark.parametrize("text", [
    "```json\n" + GOOD + "\n```",
    GOOD.replace("<subtask_list>", "< SUBTASK_LIST >").replace("</subtask_list>", ""),
    GOOD.replace('"Stop when at the red pots"}]', '"Stop when at the red pots"},]'),  # trailing comma
    GOOD.replace("[{", 'Here it is: [{'),
])
def test_parse_tolerates_form(text):
    subs, _ = parse_plan(text)
    assert len(subs) == 2


def test_steps_renumbered_in_list_order():
    subs, _ = parse_plan(GOOD.replace('"step": 1', '"step": 0').replace('"step": 2', '"step": 5'))
    assert [s.step for s in subs] == [1, 2]


@pytest.mark.parametrize("text,reason", [
    ("no tags at all", "no <subtask_list> tag"),
    ("<subtask_list>[]</subtask_list>", "empty"),
    ("<subtask_list>{broken</subtask_list>", "not a JSON list"),
    ('<subtask_list>[{"step": 1, "subtask": "x"}]</subtask_list>', "lacks start_condition, end_condition"),
    ('<subtask_list>["walk"]</subtask_list>', "not a JSON object"),
])
def test_parse_errors_name_the_problem(text, reason):
    with pytest.raises(PlanError, match=reason):
        parse_plan(text)


def test_planner_repairs_with_a_reminder():
    model = ScriptedChatModel(["sorry, what?", GOOD])
    res = Planner(model, max_attempts=3).plan("Hi! Walk to the blue bench, then left to the red pots.")
    assert res.ok and res.attempts == 2 and len(res.subtasks) == 2
    second = model.calls[1].messages
    assert [m.role for m in second] == ["system", "user", "assistant", "user"]
    assert "no <subtask_list> tag" in second[-1].joined_text()


def test_planner_gives_up_with_reason():
    model = ScriptedChatModel(["nope"] * 3)
    res = Planner(model, max_attempts=3).plan("walk")
    assert not res.ok and res.attempts == 3 and "no <subtask_list> tag" in res.error
    assert len(res.raw) == 3


def test_planner_messages_hold_the_instruction():
    m = planner_messages("  go to the red pots ")
    assert m[1].joined_text().strip() == "<instruction> go to the red pots </instruction>"
    assert "<subtask_list>" in m[0].joined_text()


def test_reasoning_block_is_ignored():
    text = "<think>maybe <subtask_list>[]</subtask_list> no...</think>" + GOOD
    subs, _ = parse_plan(text)
    assert len(subs) == 2
