"""Folder names from the command line: a one-off override gets its own run folder (and resumes it), every multirun
its own sweep folder whose table and sweep.json cover that multirun only."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from tea.runtime.naming import result_neutral, run_overrides, sweep_folder_name

ROOT = Path(__file__).resolve().parents[2]


def test_result_changing_overrides_name_the_folder_and_neutral_ones_do_not():
    text = run_overrides(["alarm.tau_plus=0.30000000000000004", "workers=4", "dataset.limit=1", "progress=false",
                          "tracker=wandb", "callbacks.progress=null", "+callbacks.probe._target_=m.Probe",
                          "hydra.run.dir=x", "vlm.timeout_s=9", "dataset.root=/data/A2A", "cache.dir=/c",
                          "vlm.model=Qwen/Qwen2.5-VL-7B", "llm=gpt41", "seed=2", "segmenter=sam2"])
    assert text == "alarm.tau_plus=0.3,llm=gpt41,seed=2,vlm.model=Qwen%2FQwen2.5-VL-7B"
    assert run_overrides(["workers=2", "dataset.limit=1", "name=mine"]) == ""


def test_secrets_never_and_long_values_shortened_in_a_name():
    text = run_overrides(["vlm.api_key=sk-abcdefghijklmnopqrstuvwx", "tea.robot_identity=" + "a long robot " * 10])
    assert "sk-" not in text and "api_key" not in text
    key, _, value = text.partition("=")
    assert key == "tea.robot_identity" and len(value) <= 40 and "~" in value
    assert run_overrides(["tea.robot_identity=" + "a long robot " * 10 + "!"]) != text  # the hash tells them apart


def test_simulator_settings_name_closed_loop_runs_only():
    assert result_neutral("sim.robot", "online") and not result_neutral("sim.robot", "closed_loop")
    assert run_overrides(["mode=closed_loop", "sim.robot=human"], "closed_loop", ["closed_loop"]) == "sim.robot=human"
    assert run_overrides(["mode=reference"], "reference", ["closed_loop"]) == "mode=reference"


def test_a_sweep_folder_is_named_by_its_swept_keys_and_its_grid():
    a = sweep_folder_name(["alarm.tau_plus=0.3,0.5", "alarm.tau_minus=range(0.1,0.3,0.1)", "workers=2"])
    assert a.startswith("alarm.tau_minus,alarm.tau_plus-")
    assert a == sweep_folder_name(["alarm.tau_minus=range(0.1,0.3,0.1)", "alarm.tau_plus=0.3,0.5", "workers=4"])
    assert a != sweep_folder_name(["alarm.tau_plus=0.3,0.7", "alarm.tau_minus=range(0.1,0.3,0.1)"])
    assert sweep_folder_name(["+sweep=x"], {"experiment": "a,b"}).startswith("experiment-")
    assert sweep_folder_name(["hydra.sweeper.params.tea.t_z=interval(0.1,0.5)"]).startswith("tea.t_z-")
    assert sweep_folder_name(["seed=1"]).startswith("multirun-")


def _run(tmp_path, split, *args):
    env = {**os.environ, "PYTHONPATH": str(ROOT), "TEA_CACHE": str(tmp_path / "cache")}
    env.pop("HYDRA_FULL_ERROR", None)
    return subprocess.run([sys.executable, str(ROOT / "run.py"), *args, "dataset=a2a", f"dataset.root={split}",
                           "segmenter=zone", "progress=false"], cwd=tmp_path, env=env, capture_output=True,
                          text=True, timeout=300)


@pytest.mark.slow
def test_a_one_off_override_runs_into_its_own_folder_and_resumes_it(synth_split, tmp_path):
    first = _run(tmp_path, synth_split)
    assert first.returncode == 0, first.stderr[-2000:]
    second = _run(tmp_path, synth_split, "alarm.tau_plus=0.3", "dataset.limit=1")
    assert second.returncode == 0, second.stderr[-2000:]
    results = tmp_path / "results"
    assert sorted(p.name for p in results.iterdir()) == [
        "tea_agrivln-a2a-heuristic-zone", "tea_agrivln-a2a-heuristic-zone,alarm.tau_plus=0.3"]
    own = results / "tea_agrivln-a2a-heuristic-zone,alarm.tau_plus=0.3"
    assert json.loads((own / "summary.json").read_text())["count"] == 1
    assert json.loads((own / "run.json").read_text())["name"] == own.name
    again = _run(tmp_path, synth_split, "alarm.tau_plus=0.3", "dataset.limit=1")
    assert again.returncode == 0, again.stderr[-2000:]
    assert "1 finished before" in again.stdout + again.stderr, (again.stdout + again.stderr)[-2000:]
    # name= still wins; a real clash (same folder, another config) is refused naming the key that differs
    clash = _run(tmp_path, synth_split, "alarm.tau_plus=0.7", "name=tea_agrivln-a2a-heuristic-zone")
    assert clash.returncode == 2 and "alarm.tau_plus: 0.5 -> 0.7" in clash.stderr + clash.stdout


@pytest.mark.slow
def test_two_grids_without_sweep_name_get_two_folders_each_with_its_own_jobs(synth_split, tmp_path):
    one = _run(tmp_path, synth_split, "-m", "experiment=oracle,fixed")
    two = _run(tmp_path, synth_split, "-m", "experiment=oracle", "alarm.tau_plus=0.3,0.7", "tracker=none")
    assert one.returncode == 0 and two.returncode == 0, (one.stderr + two.stderr)[-3000:]
    sweeps = sorted((tmp_path / "results" / "sweeps").iterdir())
    assert [p.name.rsplit("-", 1)[0] for p in sweeps] == ["alarm.tau_plus", "experiment"]
    grid2, grid1 = sweeps
    md1, md2 = (grid1 / "sweep.md").read_text(), (grid2 / "sweep.md").read_text()
    assert "2 jobs" in md1 and "| job | experiment | SR low" in md1 and "tau_plus" not in md1
    assert "2 jobs" in md2 and "| job | alarm.tau_plus | SR low" in md2 and "experiment" not in md2.split("\n")[2]
    assert "None" not in md1 + md2 and "tracker" not in md2 and "progress" not in md2
    record = json.loads((grid2 / "sweep.json").read_text())
    assert record["swept_keys"] == ["alarm.tau_plus"] and record["search_space"] == {"alarm.tau_plus": "0.3,0.7"}
    assert record["sweeper"].endswith("BasicSweeper") and record["launcher"].endswith("BasicLauncher")
    jobs = [json.loads(p.read_text()) for p in grid2.glob("*/job.json")]
    assert len(jobs) == 2 and {j["sweep_id"] for j in jobs} == {record["id"]}
    # the same grid again resumes its own folder
    again = _run(tmp_path, synth_split, "-m", "experiment=oracle,fixed")
    assert again.returncode == 0 and len(list((tmp_path / "results" / "sweeps").iterdir())) == 2
