import numpy as np
import pytest

from tea.method.agent import AgriVLNAgent, FixedAgent, OracleAgent, RandomAgent, oracle_action
from tea.method.decide import DecisionMaker
from tea.score.protocol import evaluate_episode
from tea.runtime.loop import reference_horizon, run_episode
from tea.method.plan import Planner
from tea.method.tea_module import TEAConfig, TEAModule
from tea.core.types import LabelSpan, Segment
from tea.vlm.standins.scripted import ScriptedChatModel

from tests.conftest import make_episode

PLAN = ('<thought>t</thought><subtask_list>[{"step": 1, "subtask": "walk to the pots", "start_condition": "always", '
        '"end_condition": "Stop when at the pots"}]</subtask_list>')


def score(ep, run):
    return evaluate_episode(ep, run.predictions, run.states_log, len(run.subtasks) or None)


def test_oracle_succeeds_on_worked_example(worked_episode):
    run = run_episode(OracleAgent(), worked_episode)
    r = score(worked_episode, run)
    assert r.type == "valid_stop" and r.SR == 1 and r.NE == 0.0
    assert oracle_action(worked_episode, 0) == "[FORWARD]"  # WAIT -> the next action
    assert oracle_action(worked_episode, 45) == "[LEFT ROTATE]"


def test_oracle_with_off_grid_stop_time(tmp_path):
    labels = (LabelSpan(0.0, 1.37, "[WAIT]"), LabelSpan(1.37, 6.03, "[FORWARD]"), LabelSpan(6.03, 999.0, "[STOP]"))
    ep = make_episode(tmp_path, "garden_3", labels, length=4.2)
    r = score(ep, run_episode(OracleAgent(), ep))
    assert r.SR == 1 and r.type == "valid_stop" and r.NE < 0.1


@pytest.mark.parametrize("seed", range(8))
def test_online_equals_reference_with_fewer_steps(worked_episode, seed):
    agent = RandomAgent(seed=seed)
    online = run_episode(agent, worked_episode, mode="online")
    ref = run_episode(agent, worked_episode, mode="reference")
    assert score(worked_episode, online) == score(worked_episode, ref)
    assert len(online.records) <= len(ref.records) <= reference_horizon(worked_episode) + 1


def test_fixed_forward_runs_to_the_end_and_deviates_or_not(worked_episode):
    online = run_episode(FixedAgent(), worked_episode, mode="online")
    ref = run_episode(FixedAgent(), worked_episode, mode="reference")
    assert len(ref.records) == reference_horizon(worked_episode) + 1
    assert score(worked_episode, online) == score(worked_episode, ref)


class Components:
    def __init__(self, planner, decider, tea=None):
        self.planner, self.decider, self.tea = planner, decider, tea


class ZoneSeg:
    name = "zone-test"

    def segment(self, image):
        m = np.zeros(image.shape[:2], bool)
        m[300:, :] = True
        return [Segment(m)]

    def config_key(self):
        return "zone-test"


def test_agrivln_with_tea_rethinks_on_alarm(worked_episode):
    def decider_fn(messages):
        rethink = len(messages[1].images) == 2
        if rethink:
            return ("<thought>map says blocked</thought><action>[RIGHT ROTATE]</action>"
                    "<subtask_state>Subtask NO.1 keeps state of doing</subtask_state>")
        return ("<thought>go</thought><action>[FORWARD]</action>"
                "<subtask_state>Subtask NO.1 changes from pending to doing</subtask_state>")

    dm = ScriptedChatModel(fn=decider_fn)
    cls = ScriptedChatModel(fn=lambda m: "<traversable_seg></traversable_seg><non-traversable_seg>1</non-traversable_seg>")
    tea = TEAModule(ZoneSeg(), cls, TEAConfig())
    agent = AgriVLNAgent(Components(Planner(ScriptedChatModel([PLAN])), DecisionMaker(dm), tea))
    st = agent.reset(worked_episode)
    rec = agent.act(st, 0, worked_episode.load_frame(0))
    assert rec.decision.action == "[FORWARD]" and rec.alarm is True and rec.s_minus > 0.9
    assert rec.rethink is not None and rec.action == "[RIGHT ROTATE]"
    assert rec.states == ["pending"]  # the final (rethink) statement is the one applied
    rec2 = agent.act(st, 1, worked_episode.load_frame(1))
    assert rec2.rethink is not None
    # TEA is skipped for rotations
    dm2 = ScriptedChatModel(fn=lambda m: "<action>[LEFT ROTATE]</action><subtask_state>Subtask NO.1 changes from pending to doing</subtask_state>")
    agent2 = AgriVLNAgent(Components(Planner(ScriptedChatModel([PLAN])), DecisionMaker(dm2), tea))
    st2 = agent2.reset(worked_episode)
    r = agent2.act(st2, 0, worked_episode.load_frame(0))
    assert r.alarm is None and r.rethink is None and r.states == ["doing"]


def test_agrivln_without_tea_never_calls_classifier(worked_episode):
    cls = ScriptedChatModel([])
    dm = ScriptedChatModel(fn=lambda m: "<action>[FORWARD]</action><subtask_state>Subtask NO.1 keeps state of pending</subtask_state>")
    tea = TEAModule(ZoneSeg(), cls, TEAConfig())
    agent = AgriVLNAgent(Components(Planner(ScriptedChatModel([PLAN])), DecisionMaker(dm), tea), tea=False)
    run = run_episode(agent, worked_episode)
    assert len(cls.calls) == 0 and all(r.alarm is None for r in run.records)
    assert agent.name == "agrivln"


def test_plan_failure_is_recorded_not_raised(worked_episode):
    agent = AgriVLNAgent(Components(Planner(ScriptedChatModel(["no"] * 3)), DecisionMaker(ScriptedChatModel([]))), tea=False)
    run = run_episode(agent, worked_episode)
    assert run.error and "subtask list unusable after 3 attempts" in run.error
    assert run.records == [] and run.calls == 3
    r = score(worked_episode, run)
    assert r.type == "no_stop" and r.SR == 0
