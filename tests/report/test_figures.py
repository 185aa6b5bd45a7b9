"""Figures from run and sweep folders (PNG + PDF), and the case-study script's defaults."""

import json

from tea.report.case_study import main as case_study
from tea.report.figures import alarm_stats, make_figures

from tests.report.test_tables import fake_run


def test_run_figures_png_and_pdf(tea_run_dir, tmp_path, capsys):
    out = tmp_path / "figs"
    paths = make_figures([tea_run_dir], out)
    assert "figure " not in capsys.readouterr().err  # no layout problem
    names = {p.name for p in paths}
    assert {"by_scene.png", "by_scene.pdf", "by_ground.png", "by_ground.pdf", "alarm_rates.png"} <= names
    assert all(p.stat().st_size > 1000 for p in paths)
    st = alarm_stats(tea_run_dir)
    steps = [json.loads(line) for d in ("farm_1", "village_1")
             for line in (tea_run_dir / d / "steps.jsonl").read_text().splitlines()]
    assert st["all"]["steps"] == sum(1 for s in steps if s["s_minus"] is not None)
    assert st["all"]["alarms"] == sum(1 for s in steps if s["alarm"])


def test_sweep_curve(tmp_path, capsys):
    sweep = tmp_path / "sweeps" / "tau"
    for i, tp in enumerate(("0.1", "0.5", "0.9")):
        fake_run(sweep, f"alarm.tau_plus={tp}", "tea_agrivln", [0.2, 0.6, 0.4][i], 3.0,
                 sub=(i, [f"alarm.tau_plus={tp}", "experiment=tea_agrivln"]))
    paths = make_figures([sweep], tmp_path / "out")
    assert {"sweep_alarm_tau_plus.png", "sweep_alarm_tau_plus.pdf"} <= {p.name for p in paths}
    assert "figure " not in capsys.readouterr().err  # no layout problem


def test_case_study_defaults_to_the_run_folder_and_explains_runs_without_tea(tea_run_dir, synth_split, tmp_path, capsys):
    assert case_study([str(tea_run_dir), "--all-steps", "--cases", "2"]) == 0
    assert (tea_run_dir / "case_study.png").stat().st_size > 10_000
    from tea.runtime.runner import Runner

    from tests.conftest import compose_run_cfg

    out = tmp_path / "agrivln"
    Runner(compose_run_cfg(synth_split, out, "experiment=fixed")).run()
    capsys.readouterr()
    assert case_study([str(out)]) == 1
    assert "did not use TEA" in capsys.readouterr().err and not (out / "case_study.png").exists()


def test_the_case_study_of_a_stand_in_run_carries_the_stand_in_mark(tea_run_dir, tmp_path, monkeypatch):
    """Like every table row of a stand-in run, its case-study PNG says it is no paper result (also with --title,
    and from the opt-in callback)."""
    import tea.report.case_study as cs

    titles = []
    monkeypatch.setattr(cs, "render", lambda cases, out, title="", title_colour="black": titles.append(title) or out)
    assert cs.main([str(tea_run_dir), "--all-steps", "--cases", "1", "--out", str(tmp_path / "a.png")]) == 0
    assert cs.main([str(tea_run_dir), "--all-steps", "--cases", "1", "--out", str(tmp_path / "b.png"),
                    "--title", "mine"]) == 0
    assert [t.splitlines()[-1] for t in titles] == [cs.STAND_IN_MARK] * 2 and titles[1].startswith("mine")
    assert cs.figure_title(tea_run_dir, titles[0]) == titles[0]  # once, never twice
    assert cs.figure_title(tmp_path, "x") == "x"  # no run.json saying stand-in: no mark


def _case(tmp_path, i, scene, decided, final, label, alarm=True):
    from tea.report.case_study import Case

    return Case(tmp_path / f"c{i}", {"episode_id": f"{scene}_{i}", "decided": decided, "final": final, "alarm": alarm},
                label, decided_right=decided == label, final_right=final == label)


def test_cases_are_diverse_and_say_whether_the_rethink_was_right(tmp_path):
    from tea.report.case_study import pick_cases

    F, S = "[FORWARD]", "[STOP]"
    same = [_case(tmp_path, i, "farm", S, F, F) for i in range(6)]  # many alike STOP -> FORWARD
    fwd = _case(tmp_path, 10, "forest", F, S, S)                    # FORWARD overturned, rightly
    wrong = _case(tmp_path, 11, "garden", S, F, S)                  # an alarm on a right STOP: overturned wrongly
    kept = _case(tmp_path, 12, "village", S, S, F)                  # rethink kept a wrong STOP
    picked = pick_cases(same + [fwd, wrong, kept], 4)
    assert picked[0] is fwd and wrong in picked and kept in picked and len(picked) == 4
    assert sum(c in same for c in picked) == 1
    assert fwd.kinds() == ["FORWARD overturned"] and fwd.verdict == "rethink right"
    assert set(wrong.kinds()) == {"STOP overturned", "wrong alarm"} and wrong.verdict == "rethink wrong"
    assert kept.verdict == "kept, wrong" and "rethink kept the action" in kept.kinds()
    assert len(pick_cases(same, 4)) == 4 and pick_cases([], 4) == []


def test_case_labels_come_from_the_dataset(tea_run_dir):
    from tea.report.case_study import collect_cases

    cases = collect_cases(tea_run_dir, alarm_only=False)
    assert cases and all(c.label in ("[FORWARD]", "[STOP]", "[WAIT]", None) for c in cases)
    assert any(c.label for c in cases) and all(c.final_right in (True, False) for c in cases if c.label)


def test_case_study_module_form_is_not_silent(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert case_study([str(tmp_path / "empty")]) == 2
    assert case_study([str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "not a run folder" in err[0] and "no such folder" in err[1]


def test_figures_are_a_page_wide_with_readable_labels(tmp_path):
    import matplotlib.image as mpimg

    runs = [fake_run(tmp_path / "r", f"x{i}", exp, 0.5, 2.0) for i, exp in
            enumerate(("tea_agrivln", "tea_no_seg", "tea_no_cls", "agrivln", "random", "fixed"))]
    paths = make_figures(runs, tmp_path / "figs")
    by_scene = mpimg.imread(tmp_path / "figs" / "by_scene.png")
    assert by_scene.shape[1] <= 1200 and by_scene.shape[0] <= 900  # not 3080 x 396
    assert {"by_scene.png", "by_ground.png"} <= {p.name for p in paths}
    from tea.report.tables import load_runs

    assert [r.title for r in load_runs(runs)][:4] == ["TEA-AgriVLN", "w/o segmentation", "w/o classification", "AgriVLN"]


def test_layout_check_finds_what_the_old_layout_had_and_the_figures_have_none(tmp_path, capsys):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from tea.report.figures import layout_problems

    # the old alarm_rates: long titles side by side, long unwrapped ticks, a legend inside the axes
    fig, axes = plt.subplots(1, 2, figsize=(8, 3.4))
    for ax in axes:
        ax.bar(range(3), [0.2, 0.9, 0.5], label="ablations/dataset.limit=2,experiment=tea_agrivln")
        ax.set_xticks(range(3), ["decided [FORWARD] steps", "decided [STOP] steps", "all TEA steps"], fontsize=11)
        ax.set_title("alarm firing rate (alarms / TEA steps) over all steps", fontsize=12)
    axes[1].legend(loc="upper right")
    fig.tight_layout()
    problems = layout_problems(fig)
    plt.close(fig)
    assert any("overlap" in p for p in problems) and any("legend covers" in p for p in problems)
    runs = [fake_run(tmp_path / "r", f"x{i}", exp, 0.5, 2.0) for i, exp in
            enumerate(("tea_agrivln", "tea_no_seg", "tea_no_cls", "agrivln", "random", "fixed", "oracle"))]
    make_figures(runs, tmp_path / "figs")
    assert "figure " not in capsys.readouterr().err
