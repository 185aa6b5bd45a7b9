"""The run folder's records (issue 23): run.json's provenance, run.log's last line, a resume refusal that names the
keys that differ; and the console's closed-loop block."""

from __future__ import annotations

import json
import re

import pytest

from tea.core.errors import FatalError
from tea.runtime.runner import Runner
from tea.runtime.console import print_summary
from tea.runtime.run_folder import config_diff
from tests.conftest import compose_run_cfg


def test_run_json_log_and_a_refusal_that_names_the_keys(synth_split, tmp_path, monkeypatch):
    out = tmp_path / "rec"
    monkeypatch.setattr("sys.argv", ["run.py", "experiment=fixed", "+vlm.extra_body.api_key=sk-NOT-THIS-123456"])
    s = Runner(compose_run_cfg(synth_split, out, "experiment=fixed")).run()
    run = json.loads((out / "run.json").read_text())
    assert run["argv"] == ["run.py", "experiment=fixed", "+vlm.extra_body.api_key=***redacted***"]
    assert re.fullmatch(r"[0-9a-f]{40}", run["git"]["commit"]) and isinstance(run["git"]["dirty"], bool)
    assert run["tea_version"] and {"python", "numpy", "omegaconf", "hydra-core"} <= set(run["libraries"])
    last = (out / "run.log").read_text().strip().splitlines()[-1]
    assert f"run finished: {s['count']} episodes scored" in last and re.search(r"SR \d\.\d{3} NE \d", last)
    assert re.search(r"wall time \d+\.\d s$", last)
    with pytest.raises(FatalError) as info:
        Runner(compose_run_cfg(synth_split, out, "experiment=fixed", "seed=5", "agent.action='[LEFT ROTATE]'")).run()
    msg = str(info.value)
    assert "different config" in msg and "seed: 0 -> 5" in msg and "agent.action: '[FORWARD]' -> '[LEFT ROTATE]'" in msg
    assert "\n" not in msg


def test_config_diff_leaves_out_result_neutral_keys():
    old = {"seed": 0, "workers": 1, "vlm": {"model": "a", "timeout_s": 5}, "tea": {"tau_a": 0.02}}
    new = {"seed": 0, "workers": 8, "vlm": {"model": "b", "timeout_s": 9}, "alarm": {"rule": "x"}}
    assert config_diff(old, new) == ["alarm.rule: '<unset>' -> 'x'", "tea.tau_a: 0.02 -> '<unset>'",
                                     "vlm.model: 'a' -> 'b'"]
    many = config_diff({f"k{i}": i for i in range(12)}, {}, limit=3)
    assert len(many) == 4 and many[-1] == "... and 9 more"


def test_closed_loop_runs_print_closed_loop_metrics_only(capsys, tmp_path):
    agg = {"count": 2, "SR": 0.5, "NE": 1.2, "SPL": 0.4, "oracle_SR": 1.0, "collisions": 1,
           "collisions_per_episode": 0.5, "collisions_per_m": 0.01, "contact_s_per_episode": 0.2, "early_stops": 0,
           "ends": {"stop": 2}, "tea": {}}
    print_summary({"name": "x", "agent": "oracle", "mode": "closed_loop", "closed_loop": agg, "count": 2,
                   "SR": 0.5, "NE": 1.2, "types": {}}, [], tmp_path)
    text = capsys.readouterr().out
    assert "closed loop over 2 episodes" in text and "protocol a2a" not in text and "| method" not in text
