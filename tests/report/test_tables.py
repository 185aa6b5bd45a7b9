"""Paper tables from run folders: row order, paper rows, stand-in marks, sweep folders, md / latex / csv."""

import json

import pytest

from tea.report import tables as T


def fake_run(root, name, experiment, sr, ne, stand_in=False, sub=None):
    d = root / name
    d.mkdir(parents=True)
    agg = lambda s, n, c=2: {"SR": s, "NE": n, "ISR": 0.5, "count": c}  # noqa: E731
    summary = {"name": name, "SR": sr, "NE": ne, "ISR": 0.5, "count": 4, "stand_in": stand_in, "breakdown": {
        "subtasks": {"low": agg(sr, ne), "high": agg(sr / 2, ne * 2), "all": agg(sr, ne, 4)},
        "scene": {"farm": agg(sr, ne), "village": agg(sr, ne), "greenhouse": agg(None, None, 0), "all": agg(sr, ne, 4)},
        "ground": {"dirt": agg(sr, ne, 4), "paved_road": agg(None, None, 0), "all": agg(sr, ne, 4)}}}
    (d / "summary.json").write_text(json.dumps(summary))
    (d / "run.json").write_text(json.dumps({"name": name, "choices": {"experiment": experiment}}))
    if sub is not None:
        (d / "job.json").write_text(json.dumps({"num": sub[0], "overrides": sub[1], "status": "completed"}))
    return d


@pytest.fixture
def runs(tmp_path):
    # given in alphabetical order (as a shell glob gives them); tables want the paper's order
    return [fake_run(tmp_path, "agrivln-x", "agrivln", 0.4, 3.0), fake_run(tmp_path, "oracle-x", "oracle", 1.0, 0.1),
            fake_run(tmp_path, "random-x", "random", 0.1, 7.0), fake_run(tmp_path, "tea_agrivln-x", "tea_agrivln", 0.5, 2.5, True),
            fake_run(tmp_path, "tea_no_seg-x", "tea_no_seg", 0.45, 2.8)]


def test_comparison_in_paper_order_with_paper_rows_and_isr(runs):
    t = T.comparison(T.load_runs(runs), paper=True)
    methods = [r[0] for r in t.rows]
    assert methods == ["Random", "paper: Random", "AgriVLN", "paper: AgriVLN", "w/o segmentation",
                       "TEA-AgriVLN (stand-in)", "paper: TEA-AgriVLN", "Oracle"]
    assert t.header[1:4] == ["low SR", "low NE", "low ISR"] and t.header[-4:] == ["all SR", "all NE", "all ISR", "n"]
    tea = t.rows[5]
    assert tea[1:4] == [0.5, 2.5, 0.5] and tea[4:7] == [0.25, 5.0, 0.5] and tea[-1] == 4
    assert t.rows[6][1:] == [0.65, 2.09, None, 0.43, 3.36, None, 0.54, 2.70, None, None]
    assert [r[0] for r in T.comparison(T.load_runs(runs)).rows][:2] == ["Random", "AgriVLN"]  # no paper rows
    assert not t.marks and "fewer episodes" not in T.render(t)  # every run counts 4: nothing to mark


def test_ablation_subtasks_ground_scene_layouts(runs):
    loaded = T.load_runs(runs)
    ab = T.ablation(loaded, paper=True)
    assert [r[0] for r in ab.rows] == ["TEA-AgriVLN (stand-in)", "paper: TEA-AgriVLN", "w/o segmentation",
                                       "paper: w/o segmentation", "AgriVLN", "paper: w/o TEA"]
    assert ab.rows[2][1:4] == ["no", "yes", "yes"] and ab.rows[5][4:6] == [0.47, 2.91]
    st = T.subtasks(loaded, paper=True)
    low = [r for r in st.rows if r[0] == "2"]
    assert low[0][1] == "TEA-AgriVLN (stand-in)" and low[1][1:4] == ["paper: Ours", 0.65, 2.09]
    delta = [r for r in low if r[1].startswith("delta")][0]
    assert delta[2] == pytest.approx(0.4 - 0.5) and delta[3] == pytest.approx(3.0 - 2.5)
    sc = T.scene(loaded, paper=True)
    assert [r[0] for r in sc.rows][::8][:3] == ["Farm", "Greenhouse", "Forest"]  # SPEC order, every scene listed
    assert [r for r in sc.rows if r[0] == "Village" and r[1] == "paper: Ours"][0][2:4] == [0.80, 1.99]
    gr = T.ground(loaded)
    assert [r[0] for r in gr.rows][0] == "Paved Road" and [r for r in gr.rows if r[0] == "Dirt"][0][5] == 4
    assert [r for r in gr.rows if r[0] == "Paved Road"][0][2] is None  # empty group: "-", not 0


def test_sweep_folders_give_swept_columns(tmp_path):
    sweep = tmp_path / "sweeps" / "alarm"
    for i, tp in enumerate(("0.3", "0.7")):
        fake_run(sweep, f"alarm.tau_plus={tp},seed=0", "tea_agrivln", 0.2 + i / 10, 3.0,
                 sub=(i, [f"alarm.tau_plus={tp}", "seed=0"]))
    t = T.comparison(T.load_runs([sweep]))
    assert t.header[:2] == ["method", "alarm.tau_plus"]
    assert [r[1] for r in t.rows] == ["0.3", "0.7"]
    assert [r[0] for r in t.rows] == ["tau+ = 0.3", "tau+ = 0.7"]  # not "alarm/alarm.tau_plus=0.3,seed=0"


def test_ablation_sweep_labels_and_marked_counts(tmp_path):
    sweep = tmp_path / "sweeps" / "ablations"
    for i, exp in enumerate(("tea_agrivln", "tea_no_seg", "tea_no_cls", "agrivln")):
        fake_run(sweep, f"dataset.limit=2,experiment={exp}", exp, 0.5, 2.0,
                 sub=(i, ["dataset.limit=2", f"experiment={exp}"]))
    full = fake_run(tmp_path, "tea_agrivln-synthetic", "tea_agrivln", 0.6, 1.5)
    summary = json.loads((full / "summary.json").read_text())
    (full / "summary.json").write_text(json.dumps({**summary, "count": 12}))
    runs = T.load_runs([sweep, full])
    assert [r.label for r in runs] == ["TEA-AgriVLN [ablations]", "w/o segmentation", "w/o classification",
                                       "AgriVLN", "TEA-AgriVLN"]
    ab = T.ablation(runs)
    n = {r[0]: r[-1] for r in ab.rows}
    assert n["TEA-AgriVLN"] == 12 and n["AgriVLN"] == 4
    md = T.render(ab)
    assert "| 4*" in md and "| 12 " in md and "* fewer episodes than the other rows (n = 4, 12" in md
    assert len(ab.marks) == 4 and r"$^{*}$" in T.render(ab, "latex")
    assert "ablations/" not in md and "dataset.limit" not in md


def test_formats_and_cli(runs, tmp_path, capsys):
    assert T.main([str(p) for p in runs] + ["--paper", "--format", "latex", "--table", "ablation", "--out", str(tmp_path / "t")]) == 0
    tex = capsys.readouterr().out
    assert r"\begin{tabular}" in tex and r"\ding{55}" in tex and r"TEA-AgriVLN (stand-in)$^\dagger$" in tex
    assert (tmp_path / "t" / "ablation.tex").is_file()
    T.main([str(runs[0]), "--format", "csv", "--table", "comparison"])
    lines = capsys.readouterr().out.splitlines()
    assert lines[0].startswith("table,method,low SR") and lines[1].startswith("comparison,AgriVLN,0.4,3.0,0.5")
    assert lines[0].endswith(",n,run_dir,config_hash") and lines[1].endswith(f",4,{runs[0]},")  # traceable row
    T.main([str(runs[0]), "--table", "scene"])
    md = capsys.readouterr().out
    assert md.startswith("### Scene classes") and "| Farm " in md and "| -     | -      | -     | 0 |" in md


def test_the_stand_in_mark_once_per_latex_row(tmp_path):
    """Every LaTeX table marks a stand-in row once (the dagger), with one footnote, when every run is a stand-in."""
    runs = [fake_run(tmp_path, "agrivln-x", "agrivln", 0.4, 3.0, True),
            fake_run(tmp_path, "tea_agrivln-x", "tea_agrivln", 0.5, 2.5, True)]
    loaded = T.load_runs(runs)
    for t in T.build(loaded, paper=True):
        tex = T.render(t, "latex")
        rows = [line for line in tex.splitlines() if line.endswith(r" \\") and "stand-in" in line]
        assert rows, t.name
        assert all(line.count("stand-in") == 1 and line.count(r"$^\dagger$") == 1 for line in rows), t.name
        assert tex.count("heuristic stand-in models: not a paper result") == 1, t.name


def test_a_folder_without_summary_is_named(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    with pytest.raises(T.RunFolderError, match="empty: no summary.json"):
        T.load_runs([tmp_path / "empty"])
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "summary.json").write_text("{torn")
    assert T.main([str(tmp_path / "bad")]) == 2
    err = capsys.readouterr().err
    assert "bad/summary.json: not valid JSON" in err and len(err.strip().splitlines()) == 1  # one line


def test_real_run_folder(tea_run_dir):
    md = T.render(T.build(T.load_runs([tea_run_dir]), paper=True))
    assert "TEA-AgriVLN (stand-in)" in md and "paper: TEA-AgriVLN" in md and "a2a-heuristic-zone" not in md
    assert "### Ground categories" in md and "### Scene classes" in md


def test_repeats_show_the_mean_the_spread_and_the_within_run_interval(tmp_path, capsys):
    from tea.score.repeats import repeats_summary

    parent = tmp_path / "aa"
    sums = []
    for k, sr in enumerate((0.5, 0.75)):
        d = fake_run(parent, f"repeat-{k}", "tea_no_seg", sr, 2.0 + k)
        s = json.loads((d / "summary.json").read_text())
        s["SR_ci"] = [sr - 0.2, sr + 0.1]
        (d / "summary.json").write_text(json.dumps(s))
        sums.append(s)
    (parent / "summary.json").write_text(json.dumps(repeats_summary(sums, ["repeat-0", "repeat-1"], name="aa")))
    (run,) = T.load_runs([parent])
    assert run.title == "w/o segmentation (2 repeats)" and run.experiment == "tea_no_seg"
    sr = run.metric("total", "all", "SR")
    assert sr == pytest.approx(0.625) and [sr.lo, sr.hi] == pytest.approx([0.425, 0.725])
    assert sr.sd == pytest.approx(0.1767767, abs=1e-6)  # sd of (0.5, 0.75)
    md = T.render(T.ablation([run]))
    assert "0.625 ± 0.15 (sd 0.177)" in md and "(sd ...): the standard deviation between the repeats" in md
    T.main([str(parent), "--format", "csv", "--table", "ablation"])
    head, row = capsys.readouterr().out.splitlines()[:2]
    assert "SR sd" in head.split(",") and "NE sd" in head.split(",")
    with pytest.raises(T.RunFolderError, match="holds 2 repeats: pair one of them"):
        T.paired([run], run)
