"""The served agent is run.py's agent: replaying a split through tea-serve gives, tick by tick, the actions of
run.py's predict.json, and the recorded run folder scores the same SR / NE / ISR."""

from __future__ import annotations

import json

import pytest

from tea.data.a2a import load_dataset
from tea.eval.results import read_predict, rescore_run
from tea.runtime.runner import Runner
from tea.serve.client import PolicyClient
from tests.conftest import compose_run_cfg
from tests.serve.conftest import compose_serve_cfg

pytestmark = pytest.mark.slow


def test_replay_equals_run_py_tick_by_tick_and_scores_the_same(synth_split, tmp_path, start_server,
                                                              experiment="tea_agrivln"):
    run_dir = tmp_path / "run"
    summary = Runner(compose_run_cfg(synth_split, run_dir, f"experiment={experiment}", "mode=reference")).run()
    srv = start_server(compose_serve_cfg(synth_split, tmp_path / "served", f"experiment={experiment}",
                                         "serve.labels=true"))
    episodes = load_dataset(synth_split).episodes
    for ep in episodes:
        expected = read_predict(run_dir / ep.episode_id / "predict.json")
        with PolicyClient(srv.url) as c:
            assert c.start(ep.episode_id, ep.instruction)
            got = {k: c.step(k, ep.frames[k].read_bytes())["action"] for k in sorted(expected)}
            assert c.end() == len(expected)
        assert got == expected, ep.episode_id
    srv.stop()
    served = json.loads((srv.out / "summary.json").read_text())
    for key in ("SR", "NE", "ISR", "count"):
        assert served[key] == summary[key], key
    _, rescored = rescore_run(synth_split, srv.out, write=False)  # tea-eval on the recorded folder: the same again
    assert (rescored["SR"], rescored["NE"], rescored["ISR"]) == (summary["SR"], summary["NE"], summary["ISR"])
    assert sorted(p.name for p in (srv.out / episodes[0].episode_id / "frames").iterdir()) == sorted(
        ep_f.name for k, ep_f in episodes[0].frames.items() if k in read_predict(
            run_dir / episodes[0].episode_id / "predict.json"))


def test_closed_loop_drives_a_remote_agent(synth_split, tmp_path, start_server):
    """mode=closed_loop agent=remote: tea's simulator renders, the server decides, over the network."""
    srv = start_server(compose_serve_cfg(synth_split, tmp_path / "served"))
    out = tmp_path / "remote-closed"
    summary = Runner(compose_run_cfg(synth_split, out, "mode=closed_loop", "experiment=remote", f"agent.url={srv.url}",
                                     "sim.figure=false", "dataset.limit=1")).run()
    assert summary["count"] == 1
    srv.stop()
    for ep_dir in (p for p in out.iterdir() if (p / "predict.json").is_file()):
        served = read_predict(srv.out / ep_dir.name / "predict.json")
        assert served == read_predict(ep_dir / "predict.json")  # every decision came from the server
