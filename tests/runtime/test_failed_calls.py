"""Issue 28 item 11: an episode that fails (the model service gives up mid-episode, or at its plan) reports the
model calls it made, in errors.json and in the summary's ``model_calls``."""

import json
import threading

from tea.runtime.runner import Runner
from tests.conftest import compose_run_cfg

_CALLS = {"n": 0, "fail_from": 10**9, "lock": threading.Lock()}


def fails_from_the_nth_call(messages):
    """Heuristic replies until the run's ``fail_from``-th call; from there on an infrastructure fault."""
    from tea.vlm.base import InfrastructureError
    from tea.vlm.standins.heuristic import HeuristicVLM

    with _CALLS["lock"]:
        _CALLS["n"] += 1
        n = _CALLS["n"]
    if n >= _CALLS["fail_from"]:
        raise InfrastructureError("HTTP 503 after 5 retries")
    return HeuristicVLM().chat(messages).text


def test_failed_episodes_report_the_calls_they_made(synth_split, tmp_path):
    _CALLS.update(n=0, fail_from=6)
    out = tmp_path / "failed"
    # one episode at a time, no speculation, no cache: every logical call is one call of the function above
    over = ["vlm=scripted", "vlm.replies=null", "vlm.fn=tests.runtime.test_failed_calls.fails_from_the_nth_call",
            "experiment=agrivln", "cache.enabled=false", "workers=1", "tea.speculative=off"]
    try:
        s = Runner(compose_run_cfg(synth_split, out, *over, name="test")).run()
    finally:
        made, _CALLS["fail_from"] = _CALLS["n"], 10**9
    errors = json.loads((out / "errors.json").read_text())
    assert [e["kind"] for e in errors] == ["infrastructure", "infrastructure"] and s["count"] == 0
    # the first episode: 5 calls answered and the 6th that failed; the second: its plan's call, which failed
    assert sorted(e["calls"] for e in errors) == [1, 6] and made == 7
    assert s["model_calls"] == 7 and s["infra_errors"] == 2
