"""mode=closed_loop end to end: run folder files, summary keys, resume, TEA counts, config mistakes."""

import json
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from tea.runtime.runner import Runner

CONF = Path(__file__).resolve().parents[2] / "conf"


def make_cfg(split, out, *overrides):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="config", overrides=[
            "dataset=a2a", f"dataset.root={split}", f"out_dir={out}", "name=test", f"cache.dir={out.parent / 'cache'}",
            "progress=false", "mode=closed_loop", *overrides])


def test_oracle_reaches_every_goal_and_writes_the_run_folder(sim_split, tmp_path):
    out = tmp_path / "oracle"
    s = Runner(make_cfg(sim_split, out, "experiment=oracle")).run()
    assert s["count"] == 2 and s["SR"] == 1.0 and s["SPL"] > 0.95 and s["collisions_per_episode"] == 0
    assert s["NE"] < 1.0 and s["oracle_SR"] == 1.0 and s["mode"] == "closed_loop" and s["closed_loop"]["count"] == 2
    assert s["agent"] == "oracle(motion replay)"
    d = out / "farm_1"
    for f in ("predict.json", "evaluate.json", "trajectory.json", "closed_loop.json", "topdown.png", "log.json"):
        assert (d / f).exists(), f
    traj = json.loads((d / "trajectory.json").read_text())
    pred = json.loads((d / "predict.json").read_text())
    assert len(traj["poses"]) == len(pred) + 1 and pred[-1]["action"] == "[STOP]"
    ev = json.loads((d / "evaluate.json").read_text())
    cl = json.loads((d / "closed_loop.json").read_text())
    assert ev["SR"] == cl["SR"] == 1 and ev["NE"] == cl["NE"] and ev["type"] == "stop"
    # resume: nothing left to run, same summary
    s2 = Runner(make_cfg(sim_split, out, "experiment=oracle")).run()
    assert s2["SR"] == 1.0 and s2["closed_loop"] == s["closed_loop"]
    from tea.sim.report import closed_loop_row, closed_vs_open_table

    row = closed_loop_row(out)
    assert row["SR"] == 1.0 and row["count"] == 2
    assert "oracle(motion replay)" in closed_vs_open_table([out])
    # the script that prints it (scripts/closed_loop_table.py) prints the same table
    import contextlib
    import io
    import runpy

    script = runpy.run_path(str(Path(__file__).parents[2] / "scripts" / "closed_loop_table.py"))
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        assert script["main"]([str(out)]) == 0
    assert printed.getvalue().strip() == closed_vs_open_table([out]).strip()


def test_fixed_forward_collides_and_runs_to_the_time_limit(sim_split, tmp_path):
    out = tmp_path / "fixed"
    # village_1: FORWARD from the start meets a bush at step 42; 0.6 x the 22.23 s label stop time gives 67 steps
    s = Runner(make_cfg(sim_split, out, "experiment=fixed", "dataset.ids=[village_1]", "sim.time_limit_factor=0.6",
                        "sim.figure=false")).run()
    cl = s["closed_loop"]
    assert s["SR"] == 0.0 and cl["ends"] == {"time_limit": 1} and s["early_stops"] == 0
    assert s["collisions_per_episode"] == 1 and cl["blocked_steps"] == 67 - 42 + 1
    out = tmp_path / "fixed_end"
    s = Runner(make_cfg(sim_split, out, "experiment=fixed", "dataset.ids=[village_1]", "sim.collision=end",
                        "sim.figure=false")).run()
    assert s["closed_loop"]["ends"] == {"collision": 1} and s["closed_loop"]["blocked_steps"] == 1


def test_tea_closed_loop_counts_alarms_against_the_simulator(sim_split, tmp_path):
    out = tmp_path / "tea"
    s = Runner(make_cfg(sim_split, out, "dataset.ids=[village_1]", "sim.time_limit_factor=0.3",
                        "evidence.save=tea", "evidence.max_per_episode=1", "sim.figure=false")).run()
    t = s["closed_loop"]["tea"]
    assert s["count"] == 1 and t["tea_steps"] > 0 and t["rethinks_changed"] <= t["alarms"] <= t["tea_steps"]
    assert s["traversability"]["steps"] == t["tea_steps"]  # GT masks rendered with each closed-loop frame
    d = out / "village_1"
    assert list((d / "evidence").glob("*/map.png")) and not (d / "topdown.png").exists()
    steps = json.loads((d / "trajectory.json").read_text())["steps"]
    assert sum(1 for x in steps if x["tea"]) == t["tea_steps"]


def test_closed_loop_needs_a_synthetic_split(tmp_path):
    from tests.conftest import make_episode

    make_episode(tmp_path / "data")
    from tea.core.errors import FatalError

    with pytest.raises(FatalError, match="closed_loop needs a synthetic split"):
        Runner(make_cfg(tmp_path / "data", tmp_path / "out", "experiment=fixed")).run()


def test_bad_sim_setting_stops_before_the_first_episode(sim_split, tmp_path):
    from tea.core.errors import FatalError

    with pytest.raises(FatalError, match="sim.collision"):
        Runner(make_cfg(sim_split, tmp_path / "out", "experiment=fixed", "sim.collision=bounce"))


def test_open_loop_hash_ignores_the_sim_node():
    from tea.runtime.run_folder import config_hash

    base = {"mode": "online", "seed": 0, "sim": {"collision": "block"}}
    assert config_hash(base) == config_hash({**base, "sim": {"collision": "end"}}) == config_hash(
        {"mode": "online", "seed": 0})
    closed = {**base, "mode": "closed_loop"}
    assert config_hash(closed) != config_hash({**closed, "sim": {"collision": "end"}})


def test_a2a_rescoring_refuses_a_closed_loop_folder(tmp_path):
    from tea.eval.results import RunFileError, rescore_run

    (tmp_path / "run").mkdir()
    (tmp_path / "run" / "run.json").write_text('{"mode": "closed_loop"}')
    with pytest.raises(RunFileError, match="closed-loop run"):
        rescore_run(tmp_path / "data", tmp_path / "run")


def test_a_broken_world_is_reported_and_skipped(sim_split, tmp_path):
    import shutil

    data = tmp_path / "data"
    shutil.copytree(sim_split, data)
    (data / "farm_1" / "gt" / "gt.json").write_text("{ not json")
    out = tmp_path / "out"
    s = Runner(make_cfg(data, out, "experiment=fixed", "sim.time_limit_factor=0.1", "sim.figure=false")).run()
    assert s["count"] == 1 and s["missing_ids"] == ["farm_1"]
    errs = json.loads((out / "errors.json").read_text())
    assert errs[0]["episode"] == "farm_1" and "gt.json" in errs[0]["reason"] and "invalid JSON" in errs[0]["reason"]
    assert not list(out.glob(".farm_1.tmp-*"))


def test_rescore_recomputes_the_metrics_from_the_trajectories(sim_split, tmp_path):
    from tea.eval.cli import main

    out = tmp_path / "fixed"
    s = Runner(make_cfg(sim_split, out, "experiment=fixed", "dataset.ids=[village_1]", "sim.time_limit_factor=0.6",
                        "sim.figure=false")).run()
    cl = json.loads((out / "village_1" / "closed_loop.json").read_text())
    (out / "village_1" / "closed_loop.json").write_text("{}")
    assert main([str(sim_split), str(out)]) == 0  # tea-eval on a closed-loop folder: from its trajectories
    assert json.loads((out / "village_1" / "closed_loop.json").read_text()) == cl
    assert s["closed_loop"] == json.loads((out / "summary.json").read_text())["closed_loop"]


def _set(name, **values):
    def tamper(d: Path):
        obj = json.loads((d / name).read_text())
        obj.update(values)
        (d / name).write_text(json.dumps(obj))
    return tamper


CLOSED_LOOP_TAMPER = {  # each in range, so only re-deriving from trajectory.json finds it (issue 28)
    "evaluate.json SR 0 -> 1": _set("evaluate.json", SR=1, NE=0.5),
    "closed_loop.json SPL": _set("closed_loop.json", SPL=0.99),
    "closed_loop.json collisions": _set("closed_loop.json", collisions=0),
    "trajectory.json garbage": lambda d: (d / "trajectory.json").write_text('{"poses": 5}'),
    "trajectory.json missing": lambda d: (d / "trajectory.json").unlink(),
}


@pytest.mark.parametrize("how", CLOSED_LOOP_TAMPER)
def test_a_resume_re_derives_closed_loop_episodes_from_their_trajectory(sim_split, tmp_path, how):
    from tea.eval import results

    out = tmp_path / "fixed"
    args = ("experiment=fixed", "dataset.ids=[village_1]", "sim.time_limit_factor=0.6", "sim.figure=false")
    s = Runner(make_cfg(sim_split, out, *args)).run()
    d = out / "village_1"
    clean = {f: (d / f).read_text() for f in ("evaluate.json", "closed_loop.json", "trajectory.json")}
    CLOSED_LOOP_TAMPER[how](d)
    with pytest.raises(results.UntrustedEpisode):
        results.trusted_episode(out, "village_1", _episode(sim_split), "a2a", closed_loop=True)
    s2 = Runner(make_cfg(sim_split, out, *args)).run()  # re-run, never counted as it was left
    assert s2["SR"] == s["SR"] == 0.0 and s2["closed_loop"] == s["closed_loop"]
    assert {f: (d / f).read_text() for f in clean} == clean


def _episode(split):
    from tea.data.a2a import load_dataset

    return next(ep for ep in load_dataset(split).episodes if ep.episode_id == "village_1")
