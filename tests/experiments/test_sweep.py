"""Sweeps: the objective (NE minimised, no objective = failed trial), the sweep table callback, a two-job joblib
multirun and a 3-trial Optuna sweep through the shipped config."""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest
from omegaconf import OmegaConf

from tea.experiments.sweep import NoObjective, SweepSummary, objective_value, write_sweep_table

ROOT = Path(__file__).resolve().parents[2]


def summary(**kw):
    s = {"count": 2, "SR": 0.5, "NE": 3.0, "ISR": 0.75, "interrupted": False, "infra_errors": 0,
         "breakdown": {"subtasks": {"low": {"SR": 1.0, "NE": 1.0}, "high": {"SR": 0.0, "NE": 5.0}}},
         "traversability": {"overall": {"accuracy": 0.8}, "zone": {"accuracy": 0.9}, "alarm": {"precision": None}}}
    s.update(kw)
    return s


def test_objectives_are_larger_is_better():
    assert objective_value(summary(), "SR") == 0.5 and objective_value(summary(), "ISR") == 0.75
    assert objective_value(summary(), "NE") == -3.0 and objective_value(summary(), "NE_high") == -5.0
    assert objective_value(summary(), "SR_low") == 1.0 and objective_value(summary(), "map_accuracy") == 0.8
    with pytest.raises(ValueError, match="not known"):
        objective_value(summary(), "accuracy")


@pytest.mark.parametrize("bad,name,why", [
    ({"count": 0, "SR": None}, "SR", "no episode"), ({"interrupted": True}, "SR", "interrupted"),
    ({"infra_errors": 1}, "SR", "model-service"), ({}, "alarm_precision", "needs TEA"),
])
def test_a_run_without_objective_is_a_failure_never_zero(bad, name, why):
    with pytest.raises(NoObjective, match=why):
        objective_value(summary(**bad), name)


def test_run_returns_nan_outside_a_multirun_and_rejects_unknown_objective(synth_split, tmp_path):
    from tea.runtime.app import run

    from tests.conftest import compose_run_cfg

    cfg = compose_run_cfg(synth_split, tmp_path / "one", "experiment=oracle", "objective=NE")
    assert run(cfg) == pytest.approx(-json.loads((tmp_path / "one" / "summary.json").read_text())["NE"])
    from tea.core.errors import FatalError

    with pytest.raises(FatalError, match="objective='nope' is not known"):
        run(compose_run_cfg(synth_split, tmp_path / "two", "experiment=oracle", "objective=nope"))
    assert not (tmp_path / "two").exists()  # stopped before anything ran
    cfg = compose_run_cfg(synth_split, tmp_path / "none", "experiment=oracle", "dataset.ids=[farm_1]", "objective=SR_low")
    value = run(cfg)  # farm_1 is high complexity: no low group -> no objective (nan, a warning)
    assert math.isnan(value)


def _job(tmp, num, overrides, status, value, sweep):
    from hydra.core.utils import JobReturn, JobStatus
    from hydra.types import RunMode

    out = sweep / ",".join(overrides)
    out.mkdir(parents=True)
    if status == "ok":
        (out / "summary.json").write_text(json.dumps(summary(SR=value)))
    cfg = OmegaConf.create({"objective": "SR", "hydra": {
        "mode": RunMode.MULTIRUN, "runtime": {"output_dir": str(out)}, "job": {"num": num}, "sweep": {"dir": str(sweep)}}})
    ret = JobReturn(overrides=overrides, status=JobStatus.COMPLETED if status == "ok" else JobStatus.FAILED)
    ret._return_value = value if status == "ok" else RuntimeError("CUDA out of memory")
    SweepSummary().on_job_end(cfg, ret)
    return cfg


def test_callback_records_failed_jobs_as_failed_and_picks_the_best(tmp_path, capsys):
    sweep = tmp_path / "sweeps" / "s"
    _job(tmp_path, 0, ["alarm.tau_plus=0.3", "seed=1"], "ok", 0.25, sweep)
    _job(tmp_path, 1, ["alarm.tau_plus=0.5", "seed=1"], "failed", None, sweep)
    cfg = _job(tmp_path, 2, ["alarm.tau_plus=0.7", "seed=1"], "ok", 0.75, sweep)
    SweepSummary().on_multirun_end(cfg)
    printed = capsys.readouterr().out
    jobs = {json.loads(p.read_text())["num"]: json.loads(p.read_text()) for p in sweep.glob("*/job.json")}
    assert jobs[1]["status"] == "failed" and jobs[1]["objective"] is None and "out of memory" in jobs[1]["error"]
    md = (sweep / "sweep.md").read_text()
    assert "| job | alarm.tau_plus | SR low |" in md  # seed is equal in every job: no column
    assert "failed: job 1" in md and "best: job 2" in md and "best: job 2" in printed
    rows = (sweep / "sweep.csv").read_text().splitlines()
    assert rows[0].startswith("job,alarm.tau_plus,SR low,NE low,ISR low,SR high") and len(rows) == 4
    assert rows[2].endswith(",failed") and ",0.0," not in rows[2]  # a failed job has no numbers, never 0.0
    best = json.loads((sweep / "best.json").read_text())
    assert best["job"] == 2 and best["objective"] == 0.75 and best["overrides"]["alarm.tau_plus"] == "0.7"
    (tmp_path / "empty").mkdir()
    assert write_sweep_table(tmp_path / "empty") is None


def test_job_json_goes_to_the_recorded_shard_folder_of_this_job_only(tmp_path):
    """The app records the run folder (a shard's sub-folder); a folder recorded by an earlier run of the process
    (outside this job's Hydra folder) is ignored, and a record is used once."""
    from tea.experiments.sweep import set_run_dir

    sweep = tmp_path / "sweeps" / "s"
    set_run_dir(tmp_path / "an-earlier-run")  # e.g. app.run() called outside any multirun
    _job(tmp_path, 0, ["seed=1"], "ok", 0.5, sweep)
    assert (sweep / "seed=1" / "job.json").is_file() and not (tmp_path / "an-earlier-run").exists()
    shard = sweep / "seed=2" / "shard-0-of-2"
    set_run_dir(shard)
    _job(tmp_path, 1, ["seed=2"], "ok", 0.5, sweep)
    assert json.loads((shard / "job.json").read_text())["num"] == 1 and not (sweep / "seed=2" / "job.json").exists()
    _job(tmp_path, 2, ["seed=3"], "ok", 0.5, sweep)  # the record was used once
    assert (sweep / "seed=3" / "job.json").is_file()


def _multirun(tmp_path, *args, timeout=240):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "TEA_CACHE": str(tmp_path / "cache"), "HYDRA_FULL_ERROR": "1"}
    return subprocess.run([sys.executable, str(ROOT / "run.py"), "-m", *args], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=timeout)


@pytest.mark.slow
def test_joblib_two_job_multirun_writes_two_run_folders_and_the_table(synth_split, tmp_path):
    pytest.importorskip("hydra_plugins.hydra_joblib_launcher", reason="needs the [sweep] extra")
    p = _multirun(tmp_path, "hydra/launcher=joblib", "hydra.launcher.n_jobs=2", "sweep_name=two", "dataset=a2a",
                  f"dataset.root={synth_split}", "progress=false", "experiment=oracle,fixed")
    assert p.returncode == 0, p.stderr[-3000:]
    sweep = tmp_path / "results" / "sweeps" / "two"
    runs = sorted(d.name for d in sweep.iterdir() if (d / "summary.json").is_file())
    assert runs == ["dataset=a2a,experiment=fixed", "dataset=a2a,experiment=oracle"]
    rows = (sweep / "sweep.csv").read_text().splitlines()
    assert rows[0].startswith("job,experiment,SR low") and len(rows) == 3
    assert json.loads((sweep / "best.json").read_text())["overrides"]["experiment"] == "oracle"
    assert "best: job" in p.stdout and "| job | experiment |" in p.stdout


@pytest.mark.slow
def test_optuna_three_trials_maximize(synth_split, tmp_path):
    pytest.importorskip("hydra_plugins.hydra_optuna_sweeper", reason="needs the [sweep] extra")
    # the shipped config, plus the agent as a categorical: values differ (oracle 1.0, fixed 0.0), so the best
    # being the largest shows the direction
    p = _multirun(tmp_path, "+sweep=alarm_thresholds", "hydra.sweeper.n_trials=3", "dataset=a2a",
                  f"dataset.root={synth_split}", "progress=false", "experiment=choice(oracle,fixed,random)")
    assert p.returncode == 0, p.stderr[-3000:]
    sweep = tmp_path / "results" / "sweeps" / "alarm_thresholds"
    res = OmegaConf.load(sweep / "optimization_results.yaml")
    jobs = [json.loads(j.read_text()) for j in sweep.glob("*/job.json")]
    values = [j["objective"] for j in jobs]
    assert len(jobs) == 3 and all(j["status"] == "completed" for j in jobs)
    assert set(res.best_params) == {"alarm.tau_plus", "alarm.tau_minus", "experiment"}
    assert len(set(values)) > 1 and res.best_value == max(values)
    assert json.loads((sweep / "best.json").read_text())["objective"] == max(values)
    assert (sweep / "sweep.md").is_file()
    # one line per job and the table; none of the plugins' setup lines
    console = p.stdout + p.stderr
    assert sum(line.startswith("job ") for line in p.stdout.splitlines()) == 3, p.stdout[-3000:]
    for noise in ("setup plugin", "A new study created", "Study name:", "Sampler:", "Launching", "#0 :"):
        assert noise not in console, noise
    assert "| job |" in p.stdout and "best: job" in p.stdout


def test_long_floats_are_rounded_for_folder_names():
    from tea.core.secrets import override_dirname  # the ${tea_dirname:...} resolver: multirun job folder names

    def rounded(value):
        return override_dirname([f"x={value}"]).removeprefix("x=")

    assert rounded("0.5439321535345922") == "0.543932"
    assert rounded("0.30000000000000004") == "0.3"
    assert rounded("1.0000000000000002e-05") == "1e-05"
    for kept in ("0.5", "3", "1e-4", "oracle", "[0.1,0.2]", "nan"):
        assert rounded(kept) == kept
    assert override_dirname(["alarm.tau_plus=0.5439321535345922"]) == "alarm.tau_plus=0.543932"
    assert override_dirname(["experiment=oracle"]) == "experiment=oracle" and override_dirname(["+sweep"]) == "+sweep"
    assert float(rounded("0.123456789")) != float(rounded("0.123457789"))  # distinct samples


def test_plugin_noise_filter_keeps_warnings_and_other_lines():
    import logging

    from tea.experiments.sweep import PluginNoiseFilter

    f = PluginNoiseFilter()

    def rec(name, level=logging.INFO):
        return logging.LogRecord(name, level, __file__, 1, "msg", (), None)

    assert not f.filter(rec("alembic.runtime.plugins"))
    assert not f.filter(rec("hydra_plugins.hydra_optuna_sweeper._impl"))
    assert not f.filter(rec("hydra._internal.core_plugins.basic_launcher"))
    assert f.filter(rec("hydra_plugins.hydra_optuna_sweeper._impl", logging.WARNING))
    assert f.filter(rec("hydra._internal.utils")) and f.filter(rec("tea"))


def test_job_line_is_one_line_with_rounded_overrides(tmp_path):
    from tea.experiments.sweep import job_line

    base = {"num": 3, "overrides": {"alarm.tau_plus": "0.5439321535345922", "experiment": "oracle"}, "dir": tmp_path,
            "status": "completed", "error": None, "objective": -1.25, "objective_name": "NE", "stand_in": True,
            "count": 12, "SR_all": 0.5, "NE_all": 1.25, "ISR_all": 0.75}
    line = job_line(base)
    assert line.startswith("job 3  alarm.tau_plus=0.5439 experiment=oracle: SR 0.500  NE 1.250  ISR 0.750")
    assert "objective NE -1.2500" in line and "(12 episodes, stand-in)" in line and "\n" not in line
    failed = job_line({**base, "status": "failed", "error": "RunFailed: no episode was scored"}, ["experiment"])
    assert failed == "job 3  experiment=oracle: FAILED: RunFailed: no episode was scored"
