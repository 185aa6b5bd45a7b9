"""Figures from run and sweep folders (PNG + PDF), and the case-study script's defaults."""

import json

from tea.report.case_study import main as case_study
from tea.report.figures import alarm_stats, make_figures

from tests.report.test_tables import fake_run


def test_run_figures_png_and_pdf(tea_run_dir, tmp_path):
    out = tmp_path / "figs"
    paths = make_figures([tea_run_dir], out)
    names = {p.name for p in paths}
    assert {"by_scene.png", "by_scene.pdf", "by_ground.png", "by_ground.pdf", "alarm_rates.png"} <= names
    assert all(p.stat().st_size > 1000 for p in paths)
    st = alarm_stats(tea_run_dir)
    steps = [json.loads(line) for d in ("farm_1", "village_1")
             for line in (tea_run_dir / d / "steps.jsonl").read_text().splitlines()]
    assert st["all"]["steps"] == sum(1 for s in steps if s["s_minus"] is not None)
    assert st["all"]["alarms"] == sum(1 for s in steps if s["alarm"])


def test_sweep_curve(tmp_path):
    sweep = tmp_path / "sweeps" / "tau"
    for i, tp in enumerate(("0.1", "0.5", "0.9")):
        fake_run(sweep, f"alarm.tau_plus={tp}", "tea_agrivln", [0.2, 0.6, 0.4][i], 3.0,
                 sub=(i, [f"alarm.tau_plus={tp}", "experiment=tea_agrivln"]))
    paths = make_figures([sweep], tmp_path / "out")
    assert {"sweep_alarm_tau_plus.png", "sweep_alarm_tau_plus.pdf"} <= {p.name for p in paths}


def test_case_study_defaults_to_the_run_folder_and_explains_runs_without_tea(tea_run_dir, synth_split, tmp_path, capsys):
    assert case_study([str(tea_run_dir), "--all-steps", "--cases", "2"]) == 0
    assert (tea_run_dir / "case_study.png").stat().st_size > 10_000
    from tea.run import Runner

    from tests.conftest import compose_run_cfg

    out = tmp_path / "agrivln"
    Runner(compose_run_cfg(synth_split, out, "experiment=fixed")).run()
    capsys.readouterr()
    assert case_study([str(out)]) == 1
    assert "did not use TEA" in capsys.readouterr().out and not (out / "case_study.png").exists()
