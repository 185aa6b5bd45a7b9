"""The main job end to end on a tiny synthetic split: files, oracle ceiling, rescoring, resume, failures, secrets."""

import gc
import json
import threading
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir

from tea.runtime.runner import Runner
from tests.conftest import compose_run_cfg

CONF = Path(__file__).resolve().parents[2] / "conf"


@pytest.fixture(scope="session")
def split(synth_split):
    """The shared two-episode synthetic split (tests/conftest.py): generated once per session."""
    return synth_split


def make_cfg(split, out, *overrides):
    return compose_run_cfg(split, out, *overrides, name="test")  # "test" names no paper row


def test_oracle_succeeds_everywhere_and_files_are_published_format(split, tmp_path):
    out = tmp_path / "oracle"
    s = Runner(make_cfg(split, out, "experiment=oracle")).run()
    assert s["count"] == 2 and s["SR"] == 1.0 and s["types"]["valid_stop"] == 2
    for ep in ("farm_1", "village_1"):
        d = out / ep
        assert json.loads((d / "evaluate.json").read_text())["SR"] == 1
        pred = json.loads((d / "predict.json").read_text())
        assert pred[0]["time"] == "0'0" and pred[-1]["action"] == "[STOP]"
    assert (out / "summary.json").exists() and (out / "config.yaml").exists()
    assert gc.get_freeze_count() == 0  # the run's gc.freeze() is undone when it ends


def test_step_json_decisions_are_asdict():
    from dataclasses import asdict

    from tea.runtime.run_folder import _decision_json
    from tea.core.types import Decision

    d = Decision("[FORWARD]", thought="t", state_statement="s", raw="r", attempts=2, error=None, latency_s=0.5)
    assert _decision_json(d) == asdict(d) and _decision_json(None) is None


def test_tea_run_writes_everything_and_rescores_identically(split, tmp_path, capsys):
    out = tmp_path / "tea"
    s = Runner(make_cfg(split, out, "evidence.save=tea", "evidence.max_per_episode=2")).run()
    printed = capsys.readouterr().out
    assert "heuristic stand-in" in printed and s["stand_in"] is True
    assert s["count"] == 2 and s["model_calls"] > 0
    assert s["traversability"]["steps"] > 0 and 0.0 <= s["traversability"]["overall"]["accuracy"] <= 1.0
    d = out / "farm_1"
    for f in ("STL.json", "log.json", "predict.json", "evaluate.json", "steps.jsonl", "plan.json", "tea_metrics.json"):
        assert (d / f).exists(), f
    steps = [json.loads(line) for line in (d / "steps.jsonl").read_text().splitlines()]
    assert steps[0]["decision"]["raw"] and "timings" in steps[0]
    ev = sorted((d / "evidence").glob("*/evidence.json"))
    assert 1 <= len(ev) <= 2 and (ev[0].parent / "map.png").exists() and list(ev[0].parent.glob("segment_*.jpg"))
    run = json.loads((out / "run.json").read_text())
    assert run["models"]["decider"].startswith("heuristic") and len(run["prompt_hashes"]) >= 8
    before = {p.parent.name: json.loads(p.read_text()) for p in out.glob("*/evaluate.json")}
    from tea.eval.cli import main as tea_eval

    assert tea_eval([str(split), str(out), "--quiet"]) == 0
    after = {p.parent.name: json.loads(p.read_text()) for p in out.glob("*/evaluate.json")}
    assert before == after
    # the report pieces read the same folder
    from tea.report.case_study import find_cases, render
    from tea.report.tables import comparison, load_runs
    from tea.report.tables import render as render_tables

    cases = find_cases(out, 2, alarm_only=False)
    png = render(cases, tmp_path / "case.png")
    assert png.stat().st_size > 10_000
    table = render_tables(comparison(load_runs([out]), paper=True), "md")  # paper table 1 beside its paper rows
    assert "(stand-in)" in table and "0.54 / 2.70" not in table  # name "test" reproduces no paper row


def test_resume_skips_finished_and_refuses_other_config(split, tmp_path, monkeypatch):
    out = tmp_path / "resume"
    Runner(make_cfg(split, out, "experiment=random")).run()
    import shutil

    shutil.rmtree(out / "village_1")
    ran = []
    orig = Runner.run_one

    def spy(self, ep):
        ran.append(ep.episode_id)
        return orig(self, ep)

    monkeypatch.setattr(Runner, "run_one", spy)
    s = Runner(make_cfg(split, out, "experiment=random")).run()
    assert ran == ["village_1"] and s["count"] == 2
    from tea.core.errors import FatalError

    with pytest.raises(FatalError, match="different config"):
        Runner(make_cfg(split, out, "experiment=random", "seed=5")).run()


def test_interrupt_keeps_finished_episodes(split, tmp_path, monkeypatch):
    out = tmp_path / "interrupt"
    orig = Runner.run_one

    def boom(self, ep):
        if ep.episode_id == "village_1":
            raise KeyboardInterrupt
        return orig(self, ep)

    monkeypatch.setattr(Runner, "run_one", boom)
    s = Runner(make_cfg(split, out, "experiment=fixed")).run()
    assert s["interrupted"] is True and s["count"] == 1
    assert (out / "farm_1" / "evaluate.json").exists() and not (out / "village_1").exists()
    assert not list(out.glob(".*tmp*"))


_FLAKY = {"fail": set(), "lock": threading.Lock()}


def flaky(messages):
    """Heuristic replies, but an infrastructure fault for instructions listed in _FLAKY['fail']."""
    from tea.vlm.base import InfrastructureError
    from tea.vlm.standins.heuristic import HeuristicVLM

    text = messages[-1].joined_text()
    if any(key in text for key in _FLAKY["fail"]):
        raise InfrastructureError("HTTP 503 after 5 retries")
    return HeuristicVLM().chat(messages).text


def test_infrastructure_errors_are_counted_apart_and_retried_on_rerun(split, tmp_path):
    from tea.data.a2a import load_dataset

    village = next(e for e in load_dataset(split) if e.episode_id == "village_1").instruction
    _FLAKY["fail"] = {village.strip()[:40]}
    out = tmp_path / "infra"
    over = ["vlm=scripted", "vlm.replies=null", "vlm.fn=tests.runtime.test_run.flaky", "experiment=agrivln", "cache.enabled=false"]
    s = Runner(make_cfg(split, out, *over)).run()
    assert s["infra_errors"] == 1 and s["count"] == 1 and s["missing_ids"] == ["village_1"]
    assert not (out / "village_1").exists()
    _FLAKY["fail"] = set()
    s = Runner(make_cfg(split, out, *over)).run()
    assert s["infra_errors"] == 0 and s["count"] == 2


def test_api_key_never_reaches_the_run_folder(split, tmp_path, monkeypatch):
    secret = "sk-test-DO-NOT-LEAK-1234567890"
    monkeypatch.setenv("OPENAI_API_KEY", secret)
    out = tmp_path / "secret"
    # a user who (wrongly) puts a key into the config: it is redacted from everything saved
    Runner(make_cfg(split, out, "experiment=oracle", "vlm=gpt41mini", f"+vlm.extra_body.api_key={secret}")).run()
    for p in out.rglob("*"):
        if p.is_file() and p.suffix in (".json", ".yaml", ".jsonl", ".log"):
            assert secret not in p.read_text(errors="ignore"), p
    assert "api_key_env: OPENAI_API_KEY" in (out / "config.yaml").read_text()


class CaptureTracker:
    """A tracker that keeps what it is sent (selected with tracker._target_=tests.runtime.test_run.CaptureTracker)."""

    last = None

    def __init__(self):
        CaptureTracker.last = self
        self.config, self.rows, self.summary, self.finished = None, [], None, False

    def start(self, run_name, config):
        self.config = config

    def log_episode(self, row):
        self.rows.append(row)

    def log_summary(self, summary):
        self.summary = summary

    def finish(self):
        self.finished = True


def test_tracker_mirrors_the_run_without_secrets(split, tmp_path, monkeypatch):
    secret = "sk-test-TRACKER-LEAK-0987654321"
    monkeypatch.setenv("OPENAI_API_KEY", secret)
    out = tmp_path / "tracked"
    s = Runner(make_cfg(split, out, "experiment=oracle", "vlm=gpt41mini", f"+vlm.extra_body.api_key={secret}",
                        "tracker._target_=tests.runtime.test_run.CaptureTracker")).run()
    t = CaptureTracker.last
    assert t.finished and len(t.rows) == 2 and t.summary["SR"] == s["SR"] == 1.0
    assert secret not in json.dumps(t.config) and secret not in json.dumps(t.rows) + json.dumps(t.summary)
    assert t.config["vlm"]["api_key_env"] == "OPENAI_API_KEY"


def test_plan_failures_are_reported_in_the_summary(split, tmp_path):
    out = tmp_path / "planfail"
    s = Runner(make_cfg(split, out, "experiment=agrivln", "vlm=scripted", "vlm.replies=[nope]", "vlm.cycle=true",
                        "cache.enabled=false")).run()
    assert s["plan_failed"] == 2 and sorted(s["plan_failed_ids"]) == ["farm_1", "village_1"]
    assert s["types"]["no_stop"] == 2
    assert "subtask list unusable" in json.loads((out / "farm_1" / "episode.json").read_text())["error"]


def test_threads_give_the_same_results_as_one_worker(split, tmp_path):
    one = Runner(make_cfg(split, tmp_path / "w1", "experiment=random")).run()
    two = Runner(make_cfg(split, tmp_path / "w2", "experiment=random", "workers=2")).run()
    assert (one["SR"], one["NE"], one["types"]) == (two["SR"], two["NE"], two["types"])


# --------------------------------------------------------------------------- issue 9: fail fast, fail safe


@pytest.fixture
def tiny(tmp_path):
    """Two blank-frame episodes (fast: the oracle and scripted agents need no rendering)."""
    from tests.conftest import make_episode

    for eid in ("farm_1", "farm_2"):
        make_episode(tmp_path / "tiny", eid)
    return tmp_path / "tiny"


def always_down(messages):
    from tea.vlm.base import InfrastructureError

    raise InfrastructureError("HTTP 503 after 5 retries")


def test_a_run_that_scores_nothing_fails_instead_of_returning_zero(tiny, tmp_path):
    from tea.core.errors import RunFailed
    from tea.runtime.app import run

    cfg = make_cfg(tiny, tmp_path / "down", "vlm=scripted", "vlm.replies=null", "vlm.fn=tests.runtime.test_run.always_down",
                   "experiment=agrivln", "cache.enabled=false")
    with pytest.raises(RunFailed, match="no episode was scored"):
        run(cfg)  # used to return SR 0.0, which a sweeper records as a real trial
    errors = json.loads((tmp_path / "down" / "errors.json").read_text())
    assert [e["kind"] for e in errors] == ["infrastructure", "infrastructure"]


def test_truncated_frame_is_reported_for_its_episode_only(tiny, tmp_path):
    frame = tiny / "farm_2" / "frames" / "frame_1'0.jpg"
    frame.write_bytes(frame.read_bytes()[:300])
    out = tmp_path / "trunc"
    s = Runner(make_cfg(tiny, out, "experiment=oracle")).run()
    assert s["count"] == 1 and s["SR"] == 1.0 and s["missing_ids"] == ["farm_2"]
    (err,) = json.loads((out / "errors.json").read_text())
    assert err["kind"] == "data" and err["episode"] == "farm_2" and err["path"] == str(frame)
    assert "truncated JPEG" in err["reason"]
    from tea.score.protocol import format_summary

    text = format_summary(s)
    assert f"{frame}: truncated JPEG" in text and "None:" not in text and "errors: 1 (data 1)" in text


def test_resume_ignores_transport_only_settings(tmp_path):
    from tea.runtime.run_folder import config_hash, plain_config

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        def h(*o):
            return config_hash(plain_config(compose(config_name="config", overrides=[
                "name=t", f"out_dir={tmp_path}", "vlm=vllm", *o])))

        base = h()
        for same in ("vlm.timeout_s=5", "vlm.max_retries=0", "vlm.backoff_s=3", "vlm.backoff_max_s=9",
                     "vlm.base_url=http://elsewhere:8000/v1", "vlm.batch_concurrency=2", "preflight.timeout_s=1"):
            assert h(same) == base, same
        for other in ("vlm.model=other", "vlm.image_format=jpeg", "alarm.tau_plus=0.4"):
            assert h(other) != base, other


def test_multirun_job_with_a_bad_value_fails_and_the_other_completes(tiny, tmp_path):
    import os
    import subprocess
    import sys

    repo = Path(__file__).resolve().parents[2]
    env = {**os.environ, "PYTHONPATH": str(repo), "TEA_CACHE": str(tmp_path / "cache")}
    p = subprocess.run([sys.executable, str(repo / "run.py"), "-m", "experiment=oracle", "dataset=a2a",
                        f"dataset.root={tiny}", "progress=false", "sweep_name=bad", "alarm.tau_plus=0.5,abc"],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300)
    sweep = tmp_path / "results" / "sweeps" / "bad"
    done = [json.loads(f.read_text()) for f in sweep.rglob("summary.json")]
    assert len(done) == 1 and done[0]["count"] == 2 and done[0]["SR"] == 1.0  # the good job ran to the end
    assert p.returncode != 0  # the sweep reports the failed job
    assert "alarm.tau_plus='abc' is not allowed" in p.stdout + p.stderr
    failed = [d for d in sweep.rglob("*") if d.is_dir() and "abc" in d.name]
    # no run files for the failed job: at most the sweep's own record of the failure (tea.experiments.sweep writes job.json)
    assert all(sorted(f.name for f in d.iterdir()) in ([], ["job.json"]) for d in failed), failed


def test_writer_runs_jobs_off_the_caller_and_reraises_on_join():
    from tea.runtime.writers import Writer

    w = Writer(threads=2, max_pending=2)
    seen = []
    main = threading.get_ident()
    fs = [w.submit(lambda i=i: seen.append((i, threading.get_ident() != main))) for i in range(5)]
    Writer.join(fs)
    assert sorted(i for i, _ in seen) == list(range(5)) and all(off for _, off in seen)
    assert w.stats["jobs"] == 5

    def boom():
        raise OSError("disk full")

    bad = [w.submit(boom), w.submit(lambda: None)]
    with pytest.raises(OSError, match="disk full"):
        Writer.join(bad)  # the episode is not renamed into place: its evidence would be missing
    w.close()
    inline = Writer(threads=0)
    assert inline.submit(lambda: 7).result() == 7
