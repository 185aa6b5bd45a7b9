"""The wandb tracker, offline: where its files go, what it logs (table, images, artifact), and that a missing key
or a broken wandb never stops a run."""

import json
import logging
import shutil
import warnings

import pytest

from tea.callbacks.trackers import EPISODE_COLUMNS, WandbTracker, artifact_name, run_context, summary_metrics

wandb = pytest.importorskip("wandb", reason="tracker=wandb needs the [wandb] extra")


def test_summary_metrics_carry_breakdowns_and_tea_accuracy(tea_run_dir):
    s = json.loads((tea_run_dir / "summary.json").read_text())
    flat = summary_metrics(s)
    assert flat["SR"] == s["SR"] and flat["count"] == 2
    assert flat["scene/farm/n"] == 1 and "scene/village/NE" in flat and "ground/all/SR" in flat
    assert flat["subtasks/all/ISR"] == s["breakdown"]["subtasks"]["all"]["ISR"]
    assert [flat["SR_ci_lo"], flat["SR_ci_hi"]] == s["SR_ci"] and flat["NE_se"] == s["NE_se"]  # uncertainty too
    assert flat["scene/all/SR_ci_hi"] == s["breakdown"]["scene"]["all"]["SR_ci"][1] and "no_stop_rate" in flat
    assert 0.0 <= flat["tea/overall/accuracy"] <= 1.0 and "tea/alarm/rate" in flat and flat["tea/steps"] > 0
    assert artifact_name("a=b,c/d") == "run-a_b_c_d"


def test_run_context_names_groups_and_tags(tea_run_dir):
    ctx = run_context({"out_dir": str(tea_run_dir), "name": "x", "sweep_name": "s"})
    assert ctx["name"] == tea_run_dir.name and ctx["group"] == "tea_agrivln"  # not a multirun: the experiment
    assert "stand-in" in ctx["tags"] and any(t.startswith("decider:heuristic") for t in ctx["tags"])
    assert "experiment:tea_agrivln" in ctx["tags"] and all(len(t) <= 64 for t in ctx["tags"])


def test_offline_run_writes_under_the_run_folder(tea_run_dir, tmp_path, monkeypatch, caplog):
    run_dir = tmp_path / "copy" / tea_run_dir.name
    shutil.copytree(tea_run_dir, run_dir)
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("WANDB_API_KEY", raising=False)
    seen = {}
    real_init = wandb.init

    def spy(**kw):
        seen.update(kw)
        return real_init(**kw)

    monkeypatch.setattr(wandb, "init", spy)
    t = WandbTracker(mode="offline", images=2)
    summary = json.loads((run_dir / "summary.json").read_text())
    with warnings.catch_warnings():
        warnings.simplefilter("error", DeprecationWarning)  # reinit=True was deprecated: we pass finish_previous
        t.start("ignored", {"out_dir": str(run_dir), "name": "n", "sweep_name": "s", "vlm": {"api_key_env": "K"}})
        assert t.run is not None
        t.log_episode({"episode_id": "farm_1", "SR": 0, "NE": 1.5, "ISR": [1, 2], "type": "deviation"})
        t.log_summary(summary)
        with caplog.at_level(logging.INFO, logger="tea"):
            t.finish()
    assert t.run is None and wandb.run is None  # finished cleanly
    offline = next((run_dir / "wandb").glob("offline-run-*"))
    assert f"wandb: offline run saved in {offline}; view it here with `wandb leet {offline}` or upload it with " \
           f"`wandb sync {offline}`" in caplog.text  # where the run went, and how to look at it
    assert seen["name"] == run_dir.name and seen["group"] == "tea_agrivln" and seen["reinit"] == "finish_previous"
    assert seen["mode"] == "offline" and "stand-in" in seen["tags"] and seen["dir"] == str(run_dir)
    assert not (tmp_path / "wandb").exists()  # nothing in the working directory
    files = next((run_dir / "wandb").glob("offline-run-*/files"))
    table = json.loads(next(files.glob("media/table/episodes_*.table.json")).read_text())
    assert table["columns"] == list(EPISODE_COLUMNS)
    assert sorted(r[0] for r in table["data"]) == ["farm_1", "village_1"]
    assert list(files.glob("media/images/evidence/frame_*")) and list(files.glob("media/images/evidence/map_with_zone_*"))


def test_unreachable_wandb_gives_one_line_and_the_run_goes_on(synth_split, tmp_path, monkeypatch, caplog):
    """A key but no reachable server (a network failure): one line, the run goes on locally. (A missing key with
    mode online is a user's mistake and stops the run in pre-flight: tests/runtime/test_preflight.py.)"""
    from tea.runtime.runner import Runner

    from tests.conftest import compose_run_cfg

    monkeypatch.setenv("WANDB_API_KEY", "x" * 40)
    monkeypatch.setenv("WANDB_BASE_URL", "http://127.0.0.1:9")  # nothing listens on the discard port
    monkeypatch.setenv("HOME", str(tmp_path))
    monkeypatch.setenv("WANDB_CONFIG_DIR", str(tmp_path / "wandbcfg"))
    monkeypatch.delenv("WANDB_MODE", raising=False)
    monkeypatch.chdir(tmp_path)
    out = tmp_path / "online"
    with caplog.at_level(logging.WARNING, logger="tea.callbacks.trackers"):
        s = Runner(compose_run_cfg(synth_split, out, "experiment=oracle", "tracker=wandb", "tracker.mode=online",
                                   "tracker.init_timeout=5")).run()
    assert s["SR"] == 1.0 and (out / "summary.json").exists()
    lines = [r.getMessage() for r in caplog.records if r.name == "tea.callbacks.trackers"]
    assert len(lines) == 1 and "goes on locally" in lines[0]


def test_a_failing_run_closes_the_wandb_run_as_failed(synth_split, tmp_path, monkeypatch):
    from tea.runtime.runner import Runner

    from tests.conftest import compose_run_cfg

    out = tmp_path / "failing"
    runner = Runner(compose_run_cfg(synth_split, out, "experiment=oracle", "tracker=wandb", "tracker.mode=offline"))
    codes = []
    orig = WandbTracker.finish

    def spy(self, exit_code=0):
        codes.append(exit_code)
        return orig(self, exit_code)

    monkeypatch.setattr(WandbTracker, "finish", spy)
    monkeypatch.setattr(Runner, "summarise", lambda self, *a: (_ for _ in ()).throw(RuntimeError("boom")))
    with pytest.raises(RuntimeError, match="boom"):
        runner.run()
    assert codes == [1] and wandb.run is None
