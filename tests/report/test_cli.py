"""``tea-report`` and every ``python -m tea.report.X`` form: each does something or says in one line why not."""

import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

from tea.report.cli import COMMANDS, main

ROOT = Path(__file__).resolve().parents[2]
MODULES = ["tea.report", "tea.report.cli", "tea.report.tables", "tea.report.html", "tea.report.figures",
           "tea.report.case_study", "tea.report.labels", "tea.report.episodes", "tea.report.verify"]


def _run(*args, cwd=None):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, env=env, cwd=cwd, timeout=300)


def test_entry_point_is_declared():
    scripts = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["scripts"]
    assert scripts["tea-report"] == "tea.report.cli:main"


@pytest.mark.parametrize("module", MODULES)
def test_an_empty_folder_is_one_line_and_exit_2(module, tmp_path):
    (tmp_path / "empty").mkdir()
    args = [module, *(["case-study"] if module in ("tea.report", "tea.report.cli") else []), str(tmp_path / "empty")]
    r = _run(*args)
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert r.stdout == "" and len(r.stderr.strip().splitlines()) == 1 and "empty" in r.stderr


def test_case_study_module_form_writes_the_figure(tea_run_dir, tmp_path):
    out = tmp_path / "case.png"
    r = _run("tea.report.case_study", str(tea_run_dir), "--all-steps", "--cases", "2", "--out", str(out))
    assert r.returncode == 0, r.stderr
    assert out.stat().st_size > 10_000 and str(out) in r.stdout and "label" in r.stdout


def test_subcommands(tea_run_dir, tmp_path, capsys):
    assert set(COMMANDS) >= {"tables", "html", "figures", "case-study"}
    assert main([]) == 2 and "usage: tea-report" in capsys.readouterr().err
    assert main(["nope"]) == 2 and "unknown subcommand 'nope'" in capsys.readouterr().err
    assert main(["tables", "--help"]) == 0 and "usage: tea-report tables" in capsys.readouterr().out
    assert main(["tables", str(tea_run_dir), "--table", "comparison"]) == 0
    assert "TEA-AgriVLN (stand-in)" in capsys.readouterr().out
    assert main(["figures", str(tea_run_dir), "--out", str(tmp_path / "f")]) == 0
    assert (tmp_path / "f" / "alarm_rates.png").is_file() and "alarm_rates.png" in capsys.readouterr().out
    assert main(["labels", str(tea_run_dir)]) == 0 and capsys.readouterr().out.startswith("TEA-AgriVLN")
    assert main(["episodes", str(tea_run_dir)]) == 0
    rows = capsys.readouterr().out.splitlines()
    assert rows[0].startswith("id\tscene") and len(rows) == 3
    assert main(["paper"]) == 0 and "| TEA-AgriVLN | 0.65 | 2.09" in capsys.readouterr().out
