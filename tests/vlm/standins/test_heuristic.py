"""The rule-based stand-in backend: exact tag formats of all three roles and the behaviour of its rules.

Scenes are drawn here with cv2 (sky, horizon, meadow, a grey road, coloured landmarks, a tree), and messages are
built the way the roles build them, from the package prompt templates.
"""

from __future__ import annotations

import json
import re
from importlib.resources import files
from string import Template

import numpy as np
import pytest

from tea.vlm.base import ChatReply, Message
from tea.vlm.standins.heuristic import HeuristicVLM, detect_role

cv2 = pytest.importorskip("cv2")

C_U = (210, 210, 255)
C_PLUS = (185, 225, 255)
C_MINUS = (210, 210, 255)
RED = (30, 30, 215)
BLUE = (200, 80, 20)
H, W = 360, 640


def prompt(name: str) -> str:
    return (files("tea.method.prompts") / name).read_text()


# ---------------------------------------------------------------------- scene drawing


def scene(seed: int = 0, horizon: float = 0.4, road: bool = True) -> np.ndarray:
    """Sky above the horizon, meadow below, a grey road narrowing toward the horizon, mild noise."""
    rng = np.random.default_rng(seed)
    img = np.zeros((H, W, 3), np.uint8)
    hz = int(horizon * H)
    img[:hz] = (235, 206, 160)
    img[hz:] = (48, 132, 92)
    if road:
        poly = np.array([[int(0.28 * W), H], [int(0.72 * W), H], [int(0.52 * W), hz], [int(0.48 * W), hz]], np.int32)
        cv2.fillPoly(img, [poly], (128, 130, 132))
    noise = rng.normal(0, 5, img.shape)
    return np.clip(img.astype(np.float64) + noise, 0, 255).astype(np.uint8)


def box(img: np.ndarray, x0: float, y0: float, x1: float, y1: float, colour) -> np.ndarray:
    """A shaded box: the right third darker, like a lit object."""
    out = img.copy()
    p0, p1 = (int(x0 * W), int(y0 * H)), (int(x1 * W), int(y1 * H))
    cv2.rectangle(out, p0, p1, colour, -1)
    xs = p0[0] + 2 * (p1[0] - p0[0]) // 3
    cv2.rectangle(out, (xs, p0[1]), p1, tuple(int(c * 0.7) for c in colour), -1)
    return out


def tree(img: np.ndarray, cx: float = 0.15) -> np.ndarray:
    out = img.copy()
    cv2.rectangle(out, (int((cx - 0.015) * W), int(0.3 * H)), (int((cx + 0.015) * W), int(0.62 * H)), (40, 60, 80), -1)
    cv2.ellipse(out, (int(cx * W), int(0.25 * H)), (int(0.09 * W), int(0.2 * H)), 0, 0, 360, (40, 100, 50), -1)
    return out


def overlay(img: np.ndarray, mask: np.ndarray, num: int, colour=C_U) -> np.ndarray:
    """O_i as the TEA module draws it: the mask blended at alpha 0.5, the number in a white box top-left."""
    out = img.copy()
    blend = (0.5 * img.astype(np.float64) + 0.5 * np.array(colour, np.float64)).round().astype(np.uint8)
    out[mask] = blend[mask]
    cv2.rectangle(out, (4, 4), (64, 40), (255, 255, 255), -1)
    cv2.putText(out, str(num), (12, 32), cv2.FONT_HERSHEY_SIMPLEX, 0.9, (0, 0, 0), 2)
    return out


def traversability_map(img: np.ndarray, pos: np.ndarray, neg: np.ndarray) -> np.ndarray:
    out = img.copy().astype(np.float64)
    for m, c in ((pos, C_PLUS), (neg, C_MINUS)):
        out[m] = 0.5 * out[m] + 0.5 * np.array(c, np.float64)
    return out.round().astype(np.uint8)


# ---------------------------------------------------------------------- message building


def plan_messages(instruction: str) -> list[Message]:
    user = Template(prompt("stl_user.txt")).substitute(instruction=instruction)
    return [Message.text("system", prompt("stl_system.txt")), Message.text("user", user)]


def subtasks(*items: tuple[str, str, str]) -> list[dict]:
    """(subtask, end_condition, state) triples -> the list the decision-maker sees."""
    out = []
    for i, (text, end, state) in enumerate(items):
        out.append(
            {
                "step": i + 1,
                "subtask": text,
                "start_condition": "always" if i == 0 else f"after subtask {i} is done",
                "end_condition": end,
                "state": state,
            }
        )
    return out


def decide_messages(sts: list[dict], img: np.ndarray, tmap: np.ndarray | None = None) -> list[Message]:
    rethink = tmap is not None
    system = Template(prompt("decide_system.txt")).substitute(
        map_sentence=prompt("decide_map_sentence.txt") if rethink else "",
        map_input=prompt("decide_map_input.txt") if rethink else "",
    )
    user_text = Template(prompt("decide_user.txt")).substitute(subtask_list=json.dumps(sts))
    parts: list = [user_text + "\n", img, "</current_image>"]
    if rethink:
        parts += ["<traversability_map>", tmap, "</traversability_map>"]
    return [Message.text("system", system), Message("user", parts)]


def classify_messages(img: np.ndarray, masks: list[np.ndarray], identity: str) -> list[Message]:
    text = Template(prompt("classify_user.txt")).substitute(robot_identity=identity, n_segments=len(masks))
    parts: list = [text, img]
    for i, m in enumerate(masks, 1):
        parts += [f"Segment {i}:", overlay(img, m, i)]
    parts.append("</images>")
    return [Message.text("system", prompt("classify_system.txt")), Message("user", parts)]


# ---------------------------------------------------------------------- reply formats

PLAN_RE = re.compile(r"^<thought>(.+?)</thought>\s*<subtask_list>\s*(\[.*\])\s*</subtask_list>\s*$", re.S)
DECIDE_RE = re.compile(
    r"^<thought>(.+?)</thought>\s*<action>\s*(\[FORWARD\]|\[LEFT ROTATE\]|\[RIGHT ROTATE\]|\[STOP\])\s*</action>\s*"
    r"<subtask_state>\s*Subtask NO\.(\d+) (?:changes from (pending|doing|done) to (pending|doing|done)|keeps state of "
    r"(pending|doing|done))\s*</subtask_state>\s*$",
    re.S,
)
CLASSIFY_RE = re.compile(
    r"^<thought_summary>(.+?)</thought_summary>\s*<traversable_seg>([\d,\s]*)</traversable_seg>\s*"
    r"<non-traversable_seg>([\d,\s]*)</non-traversable_seg>\s*$",
    re.S,
)


def parse_plan(reply: ChatReply) -> list[dict]:
    m = PLAN_RE.match(reply.text)
    assert m, reply.text
    items = json.loads(m.group(2))
    for i, it in enumerate(items, 1):
        assert set(it) == {"step", "subtask", "start_condition", "end_condition"}
        assert it["step"] == i
    assert items[0]["start_condition"] == "always"
    assert items[-1]["end_condition"].startswith("Stop when")
    assert not any(re.search(r"\bstop", it["end_condition"], re.I) for it in items[:-1])
    return items


def parse_decision(reply: ChatReply) -> tuple[str, int, tuple[str, str] | None, str]:
    """(action, subtask number, (from, to) or None, state)."""
    m = DECIDE_RE.match(reply.text)
    assert m, reply.text
    change = (m.group(4), m.group(5)) if m.group(4) else None
    return m.group(2), int(m.group(3)), change, m.group(5) or m.group(6)


def parse_classes(reply: ChatReply, n: int) -> tuple[set[int], set[int]]:
    m = CLASSIFY_RE.match(reply.text)
    assert m, reply.text
    pos = [int(x) for x in re.findall(r"\d+", m.group(2))]
    neg = [int(x) for x in re.findall(r"\d+", m.group(3))]
    assert sorted(pos + neg) == list(range(1, n + 1)), reply.text
    return set(pos), set(neg)


@pytest.fixture(scope="module")
def vlm() -> HeuristicVLM:
    return HeuristicVLM()


# ---------------------------------------------------------------------- roles and protocol


def test_role_detection_from_the_prompts():
    assert detect_role(prompt("stl_system.txt")) == "planner"
    assert detect_role(prompt("classify_system.txt")) == "classifier"
    sysd = Template(prompt("decide_system.txt")).substitute(map_sentence="", map_input="")
    assert detect_role(sysd) == "decider"
    assert detect_role("You are a helpful assistant.") == "unknown"


def test_unknown_role_gets_no_tags(vlm):
    r = vlm.chat([Message.text("system", "Tell me a joke."), Message.text("user", "Go on.")])
    assert "<" not in r.text and r.model == vlm.name


def test_reply_bookkeeping(vlm):
    r = vlm.chat(plan_messages("Walk to the red barrel and stop there."))
    assert r.model.startswith("heuristic:")
    assert r.prompt_tokens > 20 and r.completion_tokens > 10 and r.latency_s >= 0.0


# ---------------------------------------------------------------------- planner


def test_planner_splits_spoken_instruction(vlm):
    ins = (
        "Hi there, little robot! Walk along the dirt path until you reach the red barrel, no wait, I mean the "
        "blue one. Oh and by the way, the tomatoes look lovely this year. Then turn left, and walk to the yellow "
        "bench and stop next to it."
    )
    items = parse_plan(vlm.chat(plan_messages(ins)))
    texts = [it["subtask"].lower() for it in items]
    assert len(items) == 2, texts  # a bare turn and the walk after it are one subtask
    assert "blue barrel" in texts[0] and "red" not in texts[0]
    assert texts[1].startswith("turn left and walk to the yellow bench")
    assert not any("hi there" in t or "tomato" in t for t in texts)
    assert items[1]["start_condition"] == "after subtask 1 is done"
    assert "yellow bench" in items[1]["end_condition"]


def test_planner_direction_correction_and_sorry_actually(vlm):
    ins = "Okay, first turn left, sorry, right. Go to the orange shed. Sorry, actually the purple shed. Then stop."
    texts = [it["subtask"].lower() for it in parse_plan(vlm.chat(plan_messages(ins)))]
    assert texts[0].startswith("turn right and go to the purple shed") and "orange" not in texts[0]
    assert len(texts) == 2


def test_planner_generator_style_asides_and_stops(vlm):
    ins = (
        "Hey there! Go straight until you see the red water tank right in front of you, it's not far, and then "
        "make a right turn at the red water tank and follow the dirt path to the blue gate, and that's where you "
        "stop. Thanks!"
    )
    items = parse_plan(vlm.chat(plan_messages(ins)))
    texts = [it["subtask"].lower() for it in items]
    assert len(items) == 2, texts
    assert "not far" not in texts[0] and texts[1].startswith("make a right turn at the red water tank and follow")
    assert "blue gate" in items[1]["end_condition"] and "thanks" not in " ".join(texts)


def test_decider_turn_at_a_landmark_is_not_a_turn_toward_it(vlm):
    img = box(scene(), 0.46, 0.36, 0.54, 0.46, RED)  # the barrel we turn at is still straight ahead
    sts = subtasks(WALK + ("done",), ("Turn left at the red barrel", "the turn is complete", "doing"), LAST + ("pending",))
    a, _, change, _ = parse_decision(vlm.chat(decide_messages(sts, img)))
    assert a == "[LEFT ROTATE]" and change is None


def test_planner_single_clause_gets_two_subtasks(vlm):
    items = parse_plan(vlm.chat(plan_messages("Walk to the pink cart.")))
    assert len(items) == 2 and "pink cart" in items[1]["end_condition"]


def test_planner_answers_a_repair_turn(vlm):
    msgs = plan_messages("Go forward to the red gate, then turn right and stop.")
    msgs += [Message.text("assistant", "garbage"), Message.text("user", prompt("stl_reminder.txt"))]
    assert len(parse_plan(vlm.chat(msgs))) == 2


# ---------------------------------------------------------------------- decision-maker

WALK = ("Walk along the road to the red barrel", "you are next to the red barrel")
TURN = ("Turn left", "the turn to the left is complete")
LAST = ("Walk to the blue bench and stop", "Stop when you are next to the blue bench")


def test_decider_starts_pending_subtask(vlm):
    img = box(scene(), 0.47, 0.36, 0.53, 0.46, RED)
    a, n, change, _ = parse_decision(vlm.chat(decide_messages(subtasks(WALK + ("pending",), LAST + ("pending",)), img)))
    assert (n, change) == (1, ("pending", "doing")) and a == "[FORWARD]"


def test_decider_walks_toward_centred_far_target(vlm):
    img = box(scene(), 0.47, 0.36, 0.53, 0.46, RED)
    a, n, change, state = parse_decision(vlm.chat(decide_messages(subtasks(WALK + ("doing",), LAST + ("pending",)), img)))
    assert (a, n, change, state) == ("[FORWARD]", 1, None, "doing")


def test_decider_rotates_toward_off_centre_target(vlm):
    for x0, want in ((0.05, "[LEFT ROTATE]"), (0.85, "[RIGHT ROTATE]")):
        img = box(scene(), x0, 0.35, x0 + 0.06, 0.45, RED)
        a, _, change, _ = parse_decision(vlm.chat(decide_messages(subtasks(WALK + ("doing",), LAST + ("pending",)), img)))
        assert a == want and change is None


def test_decider_finishes_a_middle_subtask_and_turns_for_the_next(vlm):
    img = box(scene(), 0.38, 0.45, 0.62, 0.98, RED)  # the barrel fills the lower middle: reached
    sts = subtasks(WALK + ("doing",), TURN + ("pending",), LAST + ("pending",))
    a, n, change, _ = parse_decision(vlm.chat(decide_messages(sts, img)))
    assert (n, change) == (1, ("doing", "done")) and a == "[LEFT ROTATE]"


def test_decider_stops_when_last_target_is_near(vlm):
    img = box(scene(), 0.4, 0.5, 0.6, 0.97, BLUE)
    sts = subtasks(WALK + ("done",), TURN + ("done",), LAST + ("doing",))
    a, n, change, _ = parse_decision(vlm.chat(decide_messages(sts, img)))
    assert (a, n, change) == ("[STOP]", 3, ("doing", "done"))


def test_decider_turn_ends_when_next_target_is_centred(vlm):
    sts = subtasks(WALK + ("done",), TURN + ("doing",), LAST + ("pending",))
    far_right = box(scene(), 0.9, 0.36, 0.96, 0.45, BLUE)
    a, _, change, _ = parse_decision(vlm.chat(decide_messages(sts, scene())))
    assert a == "[LEFT ROTATE]" and change is None  # target not in view: keep turning the asked way
    a, _, change, _ = parse_decision(vlm.chat(decide_messages(sts, far_right)))
    assert a == "[RIGHT ROTATE]" and change is None  # in view but off to the right: turn toward it
    centred = box(scene(), 0.47, 0.36, 0.53, 0.45, BLUE)
    a, n, change, _ = parse_decision(vlm.chat(decide_messages(sts, centred)))
    assert (a, n, change) == ("[FORWARD]", 2, ("doing", "done"))


def test_decider_all_done_stops(vlm):
    sts = subtasks(WALK + ("done",), LAST + ("done",))
    assert parse_decision(vlm.chat(decide_messages(sts, scene())))[0] == "[STOP]"


def test_decider_rethink_avoids_blocked_ground(vlm):
    img = scene()
    sts = subtasks(("Walk forward along the road", "the road ends", "doing"), LAST + ("pending",))
    zone_rows = np.zeros((H, W), bool)
    zone_rows[int(0.8 * H) :, int(0.25 * W) : int(0.75 * W)] = True
    right = np.zeros((H, W), bool)
    right[int(0.5 * H) :, int(0.75 * W) :] = True
    tmap = traversability_map(img, right, zone_rows)
    a, _, _, _ = parse_decision(vlm.chat(decide_messages(sts, img, tmap)))
    assert a == "[RIGHT ROTATE]"
    tmap_clear = traversability_map(img, zone_rows | right, np.zeros((H, W), bool))
    assert parse_decision(vlm.chat(decide_messages(sts, img, tmap_clear)))[0] == "[FORWARD]"


def test_decider_rethink_of_premature_stop_walks_on(vlm):
    img = box(scene(), 0.42, 0.45, 0.58, 0.94, BLUE)  # reached by the plain rule (bottom >= 0.93)
    sts = subtasks(WALK + ("done",), LAST + ("doing",))
    assert parse_decision(vlm.chat(decide_messages(sts, img)))[0] == "[STOP]"
    ground = np.zeros((H, W), bool)
    ground[int(0.6 * H) :] = True
    tmap = traversability_map(img, ground, np.zeros((H, W), bool))
    a, n, change, state = parse_decision(vlm.chat(decide_messages(sts, img, tmap)))
    assert (a, change, state) == ("[FORWARD]", None, "doing")


def test_decider_rethink_stops_at_blocking_last_target(vlm):
    img = box(scene(), 0.35, 0.5, 0.65, 0.9, BLUE)
    sts = subtasks(WALK + ("done",), LAST + ("doing",))
    blocked = np.zeros((H, W), bool)
    blocked[int(0.85 * H) :, int(0.2 * W) : int(0.8 * W)] = True
    tmap = traversability_map(img, np.zeros((H, W), bool), blocked)
    a, n, change, _ = parse_decision(vlm.chat(decide_messages(sts, img, tmap)))
    assert (a, change) == ("[STOP]", ("doing", "done"))


def test_decider_answers_a_repair_turn_with_the_original_image(vlm):
    img = box(scene(), 0.05, 0.35, 0.11, 0.45, RED)
    msgs = decide_messages(subtasks(WALK + ("doing",), LAST + ("pending",)), img)
    msgs += [Message.text("assistant", "<action> maybe </action>"), Message.text("user", prompt("decide_reminder.txt"))]
    assert parse_decision(vlm.chat(msgs))[0] == "[LEFT ROTATE]"


def test_noise_is_deterministic_and_perturbs():
    noisy = HeuristicVLM(noise=1.0)
    img = box(scene(), 0.47, 0.36, 0.53, 0.46, RED)
    msgs = decide_messages(subtasks(WALK + ("doing",), LAST + ("pending",)), img)
    a1, a2 = noisy.chat(msgs).text, noisy.chat(msgs).text
    assert a1 == a2 and parse_decision(noisy.chat(msgs))[0] != "[FORWARD]"


# ---------------------------------------------------------------------- classifier


def _classifier_scene():
    img = tree(box(scene(), 0.7, 0.45, 0.78, 0.6, RED))
    hsv_sky = np.zeros((H, W), bool)
    hsv_sky[: int(0.4 * H)] = True
    road = np.zeros((H, W), bool)
    poly = np.array([[int(0.3 * W), H], [int(0.7 * W), H], [int(0.52 * W), int(0.42 * H)], [int(0.48 * W), int(0.42 * H)]], np.int32)
    cv2.fillPoly(road.view(np.uint8), [poly], 1)
    road = road.astype(bool)
    pot = np.zeros((H, W), bool)
    pot[int(0.45 * H) : int(0.6 * H), int(0.7 * W) : int(0.78 * W)] = True
    tr = np.zeros((H, W), bool)
    cv2.ellipse(tr.view(np.uint8), (int(0.15 * W), int(0.25 * H)), (int(0.09 * W), int(0.2 * H)), 0, 0, 360, 1, -1)
    tr[int(0.3 * H) : int(0.62 * H), int(0.135 * W) : int(0.165 * W)] = True
    meadow = np.zeros((H, W), bool)
    meadow[int(0.7 * H) :, : int(0.25 * W)] = True
    sky = hsv_sky & ~tr
    return img, [road, tr, pot, meadow, sky]


def test_classifier_labels_road_tree_pot_meadow_sky(vlm):
    img, masks = _classifier_scene()
    pos, neg = parse_classes(vlm.chat(classify_messages(img, masks, "This is a four-leg robotic dog.")), 5)
    assert pos == {1, 4} and neg == {2, 3, 5}


def test_classifier_empty_identity_is_more_conservative(vlm):
    img, masks = _classifier_scene()
    pos_dog, _ = parse_classes(vlm.chat(classify_messages(img, masks, "This is a four-leg robotic dog.")), 5)
    pos_none, _ = parse_classes(vlm.chat(classify_messages(img, masks, "")), 5)
    assert pos_none < pos_dog and 1 in pos_none and 4 not in pos_none
    pos_wheel, _ = parse_classes(vlm.chat(classify_messages(img, masks, "This is a wheeled farm rover.")), 5)
    assert 4 not in pos_wheel


def test_classifier_recovers_masks_despite_the_label_box(vlm):
    """A mask reaching into the top-left corner still decodes; a segment hidden under the box is not lost."""
    img = scene(road=False)
    corner = np.zeros((H, W), bool)
    corner[: int(0.4 * H), : int(0.5 * W)] = True  # sky, including the label box corner
    ground = np.zeros((H, W), bool)
    ground[int(0.45 * H) :] = True
    pos, neg = parse_classes(vlm.chat(classify_messages(img, [corner, ground], "This is a four-leg robotic dog.")), 2)
    assert pos == {2} and neg == {1}


def test_classifier_many_segments_cover_every_number(vlm):
    img = scene()
    masks = []
    for i in range(10):
        m = np.zeros((H, W), bool)
        m[int(0.45 * H) + 19 * i : int(0.45 * H) + 19 * (i + 1)] = True
        masks.append(m)
    pos, neg = parse_classes(vlm.chat(classify_messages(img, masks, "This is a four-leg robotic dog.")), 10)
    assert len(pos) + len(neg) == 10


def test_config_builds_the_stand_in():
    from pathlib import Path

    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    cfg = OmegaConf.load(Path(__file__).parents[3] / "conf" / "vlm" / "heuristic.yaml")
    model = instantiate(cfg)
    assert isinstance(model, HeuristicVLM) and model.name.startswith("heuristic:")
    assert model.label_box == (72, 48) and model.c_plus == (185, 225, 255)
