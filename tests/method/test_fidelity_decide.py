"""Unusual decision replies, scripted, under the default config and under experiment=tea_agrivln_released: each records
what docs/fidelity.md says (the released rules: backbone/decide.py's extract, extract_state, update_subtask_state)."""

from types import SimpleNamespace

import numpy as np
import pytest

from tea.core.types import Frame, LabelSpan, Segment, Subtask
from tea.method.agent import AgriVLNAgent
from tea.method.decide import DecisionMaker, decision_messages
from tea.method.plan import Planner
from tea.runtime.build import decider_options
from tea.runtime.loop import run_episode
from tea.vlm.standins.scripted import ScriptedChatModel

from tests.conftest import CONF_DIR, make_episode

PLAN = ('<thought>t</thought><subtask_list>[{"step": 1, "subtask": "walk to the shed", "start_condition": "always", '
        '"end_condition": "at the shed"}, {"step": 2, "subtask": "Stop when at the door", "start_condition": '
        '"at the shed", "end_condition": "at the door"}]</subtask_list>')


def compose(*overrides):
    from hydra import compose as hydra_compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return hydra_compose(config_name="config", overrides=list(overrides))


@pytest.fixture(scope="module")
def configs():
    return {"default": compose(), "released": compose("experiment=tea_agrivln_released")}


def reply(tag: str, action: str | None, statement: str, extra: str = "") -> str:
    act = f"<action> {action} </action>" if action is not None else ""
    return f"{extra}<thought> t </thought>\n{act}\n<{tag}> {statement} </{tag}>"


def decide_once(cfg, text, states=("pending", "pending")):
    """One decision on a scripted reply (repeated for re-asks) -> (action, states after, model calls)."""
    d = decider_options(cfg)
    model = ScriptedChatModel([text], cycle=True)
    dm = DecisionMaker(model, **d)
    subtasks = [Subtask(1, "walk to the shed", "always", "at the shed"), Subtask(2, "Stop when at the door", "x", "y")]
    out = dm.decide(subtasks, list(states), np.zeros((8, 8, 3), np.uint8))
    return out.action, dm.next_states(list(states), out), len(model.calls)


# (case, action word, statement, states before, default -> (action, states, calls), released -> (action, states, calls))
CASES = [
    ("premature STOP", "[STOP]", "Subtask NO.1 keeps state of doing", ("doing", "pending"),
     (None, ["doing", "pending"], 3), ("[STOP]", ["doing", "pending"], 1)),
    ("unbracketed action", "Forward", "Subtask NO.1 changes from pending to doing", ("pending", "pending"),
     ("[FORWARD]", ["doing", "pending"], 1), ("Forward", ["doing", "pending"], 1)),
    ("statement without NO.", "[FORWARD]", "Subtask 1 changes from pending to doing", ("pending", "pending"),
     ("[FORWARD]", ["doing", "pending"], 1), ("[FORWARD]", ["pending", "pending"], 1)),
    ("pending -> done", "[FORWARD]", "Subtask NO.1 changes from pending to done", ("pending", "pending"),
     ("[FORWARD]", ["pending", "pending"], 1), ("[FORWARD]", ["done", "pending"], 1)),
    ("no action tag", None, "Subtask NO.1 changes from pending to doing", ("pending", "pending"),
     (None, ["pending", "pending"], 3), (None, ["doing", "pending"], 1)),
]


@pytest.mark.parametrize("case", CASES, ids=[c[0] for c in CASES])
@pytest.mark.parametrize("which", ["default", "released"])
def test_decision_reply_perturbations(configs, case, which):
    name, action, statement, before, want_default, want_released = case
    cfg = configs[which]
    tag = cfg.decider.statement_tag
    assert tag == ("state" if which == "released" else "subtask_state")
    got = decide_once(cfg, reply(tag, action, statement), before)
    assert got == (want_released if which == "released" else want_default)


@pytest.mark.parametrize("which, want", [("default", (None, 3)), ("released", ("[FORWARD]", 1))])
def test_two_actions(configs, which, want):
    cfg = configs[which]
    text = reply(cfg.decider.statement_tag, "[FORWARD]", "Subtask NO.1 keeps state of pending") + \
        "\n<action> [LEFT ROTATE] </action>"
    action, _, calls = decide_once(cfg, text)
    assert (action, calls) == want


@pytest.mark.parametrize("which, want", [("default", "[FORWARD]"), ("released", "[LEFT ROTATE]")])
def test_action_inside_think(configs, which, want):
    cfg = configs[which]
    text = reply(cfg.decider.statement_tag, "[FORWARD]", "Subtask NO.1 keeps state of pending",
                 extra="<think> maybe <action> [LEFT ROTATE] </action> </think>\n")
    assert decide_once(cfg, text)[0] == want


def test_released_message_layout():
    subtasks = [Subtask(1, "walk", "always", "at the shed")]
    img, tmap = Frame.from_array(np.zeros((8, 8, 3), np.uint8)), Frame.from_array(np.ones((8, 8, 3), np.uint8))
    system, user = decision_messages(subtasks, ["pending"], img, None, "released", "state")
    assert user.content[1:] == [img] and user.content[0].startswith("<subtask_list>\n[\n   {")
    assert "<state>" in system.joined_text() and "<subtask_state>" not in system.joined_text()
    _, rethink = decision_messages(subtasks, ["pending"], img, tmap, "released", "state")
    assert rethink.content[1:] == [img, tmap]
    _, tagged = decision_messages(subtasks, ["pending"], img, tmap)
    assert tagged.content[2] == "</current_image>" and "<traversability_map>" in tagged.content


def _agent(cfg, decide_fn):
    comps = SimpleNamespace(planner=Planner(ScriptedChatModel([PLAN], cycle=True)),
                            decider=DecisionMaker(ScriptedChatModel(fn=decide_fn), **decider_options(cfg)), tea=None)
    return AgriVLNAgent(comps, tea=False)


def test_premature_stops_end_the_released_loop(configs, tmp_path):
    """Label stop 9.08 s. A decider that says [STOP] (subtask 1 still doing) from 3.0 s on: the released rules
    record each STOP and the third ends the loop; the default re-asks, records null and runs to the horizon."""
    labels = (LabelSpan(0.0, 9.08, "[FORWARD]"), LabelSpan(9.08, 999.0, "[STOP]"))
    ep = make_episode(tmp_path, "farm_1", labels, length=9.0, extra_ticks=6)
    runs = {}
    for which, cfg in configs.items():
        tag = cfg.decider.statement_tag

        def fn(messages, tag=tag):
            frame_tick = messages[1].images[0].tick
            if frame_tick == 0:
                return reply(tag, "[FORWARD]", "Subtask NO.1 changes from pending to doing")
            act = "[STOP]" if frame_tick >= 15 else "[FORWARD]"
            return reply(tag, act, "Subtask NO.1 keeps state of doing")

        runs[which] = run_episode(_agent(cfg, fn), ep, mode="reference", horizon=cfg.loop.horizon,
                                  states_at=cfg.loop.states_logged_at)
    rel, dft = runs["released"], runs["default"]
    assert [r.tick for r in rel.records][-1] == 17 and [r.action for r in rel.records[15:]] == ["[STOP]"] * 3
    assert len(dft.records) == 50 and all(r.action is None for r in dft.records[15:])  # to 9.8 s
    assert rel.states_log[:2] == [(0, ["pending", "pending"]), (1, ["doing", "pending"])]


def test_released_preset_tick_by_tick_on_given_masks(configs):
    """The preset's TEA and decider together, on crafted masks and scripted replies: kept masks, overlay and map
    pixels, verdicts, S+ / S- to 3 decimals, the alarm and the rethink's action, as the released rules give them."""
    from tea.core.geometry import zone_mask_rows
    from tea.method.tea_module import TEAModule
    from tea.runtime.build import tea_config

    cfg = configs["released"]
    H, W = 360, 640
    rng = np.random.default_rng(4)
    img = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    zone = zone_mask_rows(H, W)
    ground = np.zeros((H, W), bool)
    ground[300:, :] = True  # the whole zone
    wall = np.zeros((H, W), bool)
    wall[340:352, 280:360] = True  # 960 of the zone's 8,295 px: S- = 0.11573 -> 0.116
    wall[:10, :] = True  # 6,400 px more, outside the zone
    assert zone[340:352, 280:360].all()
    near = ground.copy()
    near[300, :5] = False  # IoU with ground > 0.9: dropped
    exact = np.zeros((H, W), bool)
    exact.flat[: int(0.02 * H * W)] = True  # 4,608 px, exactly the threshold: dropped (area > threshold)
    masks = [wall, exact, near, ground]

    class Seg:
        def segment(self, image):
            return [Segment(m) for m in masks]

    cls_reply = ("<thought_summary>t</thought_summary><traversable_segments>segment #1</traversable_segments>"
                 "<non-traversable_segments>segment #2</non-traversable_segments>")
    classifier = ScriptedChatModel([cls_reply], cycle=True)
    tea = TEAModule(Seg(), classifier, tea_config(cfg))
    seen = []

    def decide(messages):
        seen.append(messages[1].content)
        n_images = len(messages[1].images)
        act = "[FORWARD]" if n_images == 1 else "[LEFT ROTATE]"
        return reply("state", act, "Subtask NO.1 changes from pending to doing")

    comps = SimpleNamespace(planner=Planner(ScriptedChatModel([PLAN], cycle=True)),
                            decider=DecisionMaker(ScriptedChatModel(fn=decide), **decider_options(cfg)), tea=tea)
    agent = AgriVLNAgent(comps)
    st = agent.reset(SimpleNamespace(instruction="walk", episode_id="farm_1"))
    rec = agent.act(st, 0, Frame.from_array(img, tick=0))
    res = rec.tea_result
    assert [s.area for s in res.tmap.segments] == [ground.sum(), wall.sum()]  # area order; near copy, 4,608 px gone
    assert (rec.positive, rec.negative, rec.s_plus, rec.s_minus) == ([1], [2], 1.0, 0.116)
    assert rec.alarm and rec.action == "[LEFT ROTATE]" and st.states == ["doing", "pending"]
    o1 = res.overlays[0].array
    c_u = np.array([203, 192, 255], float)
    assert np.array_equal(o1[330, 300], (0.5 * c_u + 0.5 * img[330, 300]).astype(np.uint8))  # truncated tint
    assert (o1[301, 300] == [203, 192, 255]).all()  # the 2-px outline just inside the top edge
    m = res.map_image.array
    c_plus, c_minus = np.array([185, 225, 255], float), np.array([210, 210, 255], float)
    y, x = 346, 320  # inside both masks, away from their outlines: c+ first, then c- over it, truncated twice
    assert wall[y - 2:y + 3, x - 2:x + 3].all()
    once = (0.5 * c_plus + 0.5 * img[y, x]).astype(np.uint8)
    assert np.array_equal(m[y, x], (0.5 * c_minus + 0.5 * once).astype(np.uint8))
    assert np.array_equal(m[200, 300], img[200, 300])  # in no mask: untouched
    assert seen[1][1:] == [seen[0][1], res.map_image] and len(seen[0]) == 2  # rethink: [text, I, O]
    assert len(classifier.calls) == 1 and classifier.calls[0].messages[1].content[0].startswith("<robot_information>")
