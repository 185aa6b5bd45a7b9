"""tea-report verify: a fresh run verifies; an edited predict.json, frame or prompt hash is named, exit 1."""

import json
import shutil

import pytest

from tea.report import cli


@pytest.fixture
def run_copy(tea_run_dir, synth_split, tmp_path):
    """A copy of the session's default-like run (and of its split: edits must not reach the shared one)."""
    run = tmp_path / "run"
    shutil.copytree(tea_run_dir, run)
    data = tmp_path / "data"
    shutil.copytree(synth_split, data)
    return run, data


def test_a_fresh_run_verifies(tea_run_dir, capsys):
    assert cli.main(["verify", str(tea_run_dir)]) == 0
    out = capsys.readouterr().out
    assert "everything matches" in out and "scores: 2 episodes rescored" in out and "data: 2 episodes" in out
    assert "DIFFERS" not in out


def test_an_edited_predict_json_is_named(run_copy, capsys):
    run, data = run_copy
    assert cli.main(["verify", str(run), "--data", str(data)]) == 0
    capsys.readouterr()
    p = run / "village_1" / "predict.json"
    records = json.loads(p.read_text())
    for r in records:  # an agent that never stops: another verdict than the run's
        r["action"] = "[FORWARD]"
    p.write_text(json.dumps(records))
    assert cli.main(["verify", str(run), "--data", str(data)]) == 1
    out = capsys.readouterr().out
    (line,) = [x for x in out.splitlines() if x.startswith("DIFFERS")]
    assert "episode village_1" in line and "evaluate.json differs from a rescoring of its predict.json" in line
    assert "farm_1" not in line and out.rstrip().endswith("1 difference(s)")


def test_changed_data_and_prompts_are_named(run_copy, capsys):
    run, data = run_copy
    frame = sorted((data / "farm_1").rglob("*.jpg"))[0]
    frame.write_bytes(frame.read_bytes() + b"\0")
    info = json.loads((run / "run.json").read_text())
    name = sorted(info["prompt_hashes"])[0]
    info["prompt_hashes"][name] = "0" * 64
    (run / "run.json").write_text(json.dumps(info))
    assert cli.main(["verify", str(run), "--data", str(data)]) == 1
    out = capsys.readouterr().out
    assert "DIFFERS episode farm_1: its data (labels / frames) changed since the run" in out
    assert f"DIFFERS prompt {name}: recorded 000000000000" in out and "village_1" not in out


def test_not_a_run_folder(tmp_path, capsys):
    assert cli.main(["verify", str(tmp_path)]) == 2
    assert "not a run folder" in capsys.readouterr().err
