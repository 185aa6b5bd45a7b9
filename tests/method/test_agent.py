"""The concurrent (speculative) step: identical decisions and results to the sequential order."""

import threading

import numpy as np
import pytest

from tea.method.agent import AgriVLNAgent
from tea.method.decide import DecisionMaker
from tea.score.protocol import evaluate_episode
from tea.runtime.loop import run_episode
from tea.method.plan import Planner
from tea.method.tea_module import TEAConfig
from tea.runtime.tea_executor import ExecutionConfig, TEAExecutor
from tea.core.types import Segment
from tea.vlm.base import as_array
from tea.vlm.standins.scripted import ScriptedChatModel

from tests.conftest import WORKED_LABELS

PLAN = ('<thought>t</thought><subtask_list>[{"step": 1, "subtask": "walk to the pots", "start_condition": "always", '
        '"end_condition": "Stop when at the pots"}]</subtask_list>')


@pytest.fixture
def varied_episode(tmp_path):
    """Frames whose brightness encodes the tick, so scripted models answer from the image alone."""
    from tea.data.a2a import load_episode
    from tea.data.writer import write_episode

    frames = {k: np.full((72, 128, 3), 8 * k + 4, np.uint8) for k in range(0, 30)}
    return load_episode(write_episode(tmp_path, "farm_1", "Walk to the red pots.", 15.0, WORKED_LABELS, frames))


def _tick_of(img) -> int:
    return int(round((float(as_array(img).mean()) - 4) / 8))


class Half:
    name = "half"

    def segment(self, image):
        a = np.zeros(image.shape[:2], bool)
        a[36:] = True
        return [Segment(a), Segment(~a)]

    def config_key(self):
        return "half"


def _agent(mode, log, watch=False):
    """watch: the first decision waits for frame 0's classification to begin (speculative modes only)."""
    started: dict[int, threading.Event] = {}  # tick -> its classification has begun
    lock = threading.Lock()

    def began(k):
        with lock:
            return started.setdefault(k, threading.Event())

    def decider(messages):
        k = _tick_of(messages[1].images[0])
        rethink = len(messages[1].images) == 2
        if watch and mode != "off" and k == 0 and not rethink:
            # frame 0's classification starts with the frame: it begins while this decision is still being made
            # (a condition, not a duration: a loaded box only takes longer; sequential would wait it out)
            log.append(("classified during the decision", began(k).wait(60)))
        act = "[LEFT ROTATE]" if (k % 4 == 1 or rethink) else "[STOP]" if k >= 20 else "[FORWARD]"
        st = "changes from doing to done" if act == "[STOP]" else "keeps state of doing" if k else "changes from pending to doing"
        return f"<thought>k={k} rethink={rethink}</thought><action>{act}</action><subtask_state>Subtask NO.1 {st}</subtask_state>"

    def classifier(messages):
        k = _tick_of(messages[1].images[0])
        began(k).set()
        blocked = k % 3 == 0  # every third frame: the lower half (the zone) is not traversable
        return f"<traversable_seg>{2 if blocked else 1}</traversable_seg><non-traversable_seg>{1 if blocked else 2}</non-traversable_seg>"

    # the runtime's executor says how TEA runs (the bare method: sequentially); YAML's true reads as always
    tea = TEAExecutor(Half(), ScriptedChatModel(fn=classifier), TEAConfig(), cache=False,
                      execution=ExecutionConfig(speculative=mode))

    class C:
        planner = Planner(ScriptedChatModel([PLAN]))

    C.decider, C.tea = DecisionMaker(ScriptedChatModel(fn=decider)), tea
    return AgriVLNAgent(C())


@pytest.mark.parametrize("mode", ["always", "adaptive", True])
def test_speculative_step_is_identical_to_sequential(varied_episode, mode):
    runs = {}
    logs = {}
    for m in ("off", mode):
        logs[m] = []
        runs[m] = run_episode(_agent(m, logs[m], watch=True), varied_episode, mode="reference")
    seq, spec = runs["off"], runs[mode]
    key = lambda r: (r.tick, r.action, r.decision.action, r.decision.raw, r.alarm, r.s_plus, r.s_minus,  # noqa: E731
                     r.positive, r.negative, r.rethink.raw if r.rethink else None, tuple(r.states))
    assert [key(r) for r in spec.records] == [key(r) for r in seq.records]
    assert spec.calls == seq.calls  # logical calls: discarded speculation is counted apart
    assert any(r.alarm for r in seq.records) and any(r.rethink for r in seq.records)
    a = evaluate_episode(varied_episode, seq.predictions, seq.states_log, 1)
    b = evaluate_episode(varied_episode, spec.predictions, spec.states_log, 1)
    assert (a.SR, a.NE, a.ISR) == (b.SR, b.NE, b.ISR)
    assert spec.state.speculative_discarded > 0 and seq.state.speculative_discarded == 0
    # the classification really ran while the decision was being made
    assert logs[mode] == [("classified during the decision", True)] and logs["off"] == []


def test_adaptive_wastes_fewer_classifications_than_always(varied_episode):
    n = {}
    for m in ("always", "adaptive"):
        n[m] = run_episode(_agent(m, []), varied_episode, mode="reference").state.speculative_discarded
    assert 0 < n["adaptive"] <= n["always"]


def test_speculative_errors_surface_like_sequential_ones(varied_episode):
    class Boom(Exception):
        pass

    agent = _agent("always", [])

    def broken(frame):
        raise Boom("segmenter down")

    agent.tea.estimate = broken
    st = agent.reset(varied_episode)
    with pytest.raises(Boom):
        agent.act(st, 0, varied_episode.frame(0))  # tick 0 decides FORWARD: TEA's error is the step's error



def test_the_speculative_threads_are_an_execution_setting(varied_episode):
    agent = _agent("always", [])
    agent.tea.execution = ExecutionConfig(speculative="always", speculative_threads=2)  # tea.speculative_threads=2
    run_episode(agent, varied_episode, mode="reference")
    assert agent.tea._threads._max_workers == 2
