"""The reference loop's horizon and the states log under the released rules (loop.horizon, loop.states_logged_at)."""

import pytest

from tea.core.types import LabelSpan, format_time, horizon_tick
from tea.score.protocol import evaluate_episode
from tea.method.agent import OracleAgent
from tea.runtime.loop import RecordedFrames, run_episode

from tests.conftest import make_episode


def test_horizon_of_a_label_stop_at_9_08_s():
    assert format_time(horizon_tick(9.08, "exact")) == "9'4"  # label stop + 0.4 s
    assert format_time(horizon_tick(9.08, "released")) == "9'8"  # while the integer second < 9.48
    assert format_time(horizon_tick(8.6, "released")) == "8'8"  # 9.0 exactly: second 9 is not < 9.0
    assert format_time(horizon_tick(8.6, "exact")) == "9'0"
    with pytest.raises(ValueError, match="loop.horizon"):
        horizon_tick(9.08, "paper")


@pytest.mark.parametrize("horizon, last", [("released", "9'8"), ("exact", "9'4")])
def test_reference_run_goes_to_the_horizon(tmp_path, horizon, last):
    labels = (LabelSpan(0.0, 9.08, "[FORWARD]"), LabelSpan(9.08, 999.0, "[STOP]"))
    ep = make_episode(tmp_path, "farm_1", labels, length=9.0, extra_ticks=6)
    assert RecordedFrames(ep, horizon).last_tick == horizon_tick(9.08, horizon)

    class Forward(OracleAgent):  # never stops: the loop runs to its horizon
        def act(self, state, tick, image):
            rec = super().act(state, tick, image)
            rec.action = "[FORWARD]"
            return rec

    run = run_episode(Forward(), ep, mode="reference", horizon=horizon)
    assert format_time(run.records[-1].tick) == last


def test_synthetic_frames_reach_the_released_horizon(synth_split):
    from tea.data.a2a import load_dataset

    for ep in load_dataset(synth_split):
        assert ep.last_frame_tick >= horizon_tick(ep.label_stop_time, "released")
        assert ep.last_frame_tick >= horizon_tick(ep.label_stop_time, "exact")


def test_states_logged_at_the_next_tick_do_not_count_the_stop_tick(tmp_path):
    """ISR reads the latest entry <= stop_t: with the released log the stop tick's own statement is not counted."""
    labels = (LabelSpan(0.0, 4.0, "[FORWARD]"), LabelSpan(4.0, 999.0, "[STOP]"))
    ep = make_episode(tmp_path, "farm_2", labels, length=20.0)  # 5 m/s: stopping 0.6 s early is 3 m short

    class Late(OracleAgent):  # stops 0.6 s early (a deviation NE > 2 m: not a success), subtask 1 done at that tick
        def reset(self, episode):
            st = super().reset(episode)
            st.states = ["doing", "pending"]
            return st

        def act(self, state, tick, image):
            rec = super().act(state, tick, image)
            rec.action = "[STOP]" if tick == 17 else "[FORWARD]"
            if tick == 17:
                state.states = ["done", "pending"]
            rec.states = list(state.states)
            return rec

    same = run_episode(Late(), ep, mode="reference", states_at="same_tick")
    same.subtasks = nxt_subtasks = ["a", "b"]
    nxt = run_episode(Late(), ep, mode="reference", states_at="next_tick")
    nxt.subtasks = nxt_subtasks
    assert nxt.states_log[0] == (0, ["pending", "pending"]) and nxt.states_log[18] == (18, ["done", "pending"])
    r_same = evaluate_episode(ep, same.predictions, same.states_log, 2)
    r_next = evaluate_episode(ep, nxt.predictions, nxt.states_log, 2)
    assert (r_same.type, r_same.SR, r_next.type, r_next.SR) == ("valid_stop", 0, "valid_stop", 0)
    assert tuple(r_same.ISR) == (1, 2) and tuple(r_next.ISR) == (0, 2)


def test_released_preset_reference_run_reaches_the_released_horizon(synth_split, tmp_path):
    """experiment=tea_agrivln_released mode=reference on the synthetic split: each predict.json runs to the released
    loop's horizon or to its third [STOP], and log.json starts with the all-pending entry at 0'0."""
    import json

    from tea.core.types import parse_time
    from tea.data.a2a import load_dataset
    from tea.runtime.runner import Runner

    from tests.conftest import compose_run_cfg

    out = tmp_path / "released"
    Runner(compose_run_cfg(synth_split, out, "experiment=tea_agrivln_released", "mode=reference", "segmenter=zone",
                           "evidence.save=none")).run()
    for ep in load_dataset(synth_split):
        pred = json.loads((out / ep.episode_id / "predict.json").read_text())
        stops = [p for p in pred if p["action"] == "[STOP]"]
        last = parse_time(pred[-1]["time"])
        assert last == horizon_tick(ep.label_stop_time, "released") or (len(stops) == 3 and pred[-1] is stops[-1])
        log = json.loads((out / ep.episode_id / "log.json").read_text())
        assert log[0]["time"] == "0'0" and {s["state"] for s in log[0]["subtask_list"]} == {"pending"}
        assert log[-1]["time"] == format_time(last + 1)
