"""Paired comparisons in the tables (--baseline, tea-report compare), uncertainty in every table, tea-report power."""

import csv
import io
import json

import numpy as np
import pytest
from scipy import stats as sps
from statsmodels.stats.contingency_tables import mcnemar
from statsmodels.stats.multitest import multipletests
from statsmodels.stats.proportion import proportion_confint

from tea.score.protocol import A2A
from tea.eval.results import summarise, write_evaluate, write_summary
from tea.core.types import EpisodeResult
from tea.report import cli, compare, power
from tea.report import tables as T
from tests.conftest import compose_run_cfg


@pytest.fixture(scope="module")
def oracle_run_dir(synth_split, tmp_path_factory):
    """The oracle on the same two episodes as tea_run_dir (the stand-in TEA-AgriVLN fails both: discordant)."""
    from tea.runtime.runner import Runner

    out = tmp_path_factory.mktemp("runs") / "oracle-a2a"
    Runner(compose_run_cfg(synth_split, out, "experiment=oracle")).run()
    return out


def _evaluates(run_dir):
    return {p.parent.name: json.loads(p.read_text()) for p in sorted(run_dir.glob("*/evaluate.json"))}


def _rows(text):
    """Every data row of a CSV of tables (each table opens with its own header row) as a dict."""
    out, header = [], None
    for r in csv.reader(io.StringIO(text)):
        if r and r[0] == "table":
            header = r
        elif r:
            out.append(dict(zip(header, r)))
    return out


def _check_against_independent(base_dir, run_dir, base_name, run_name, boot_tol, capsys):
    base, run = _evaluates(base_dir), _evaluates(run_dir)
    assert T.main([str(base_dir), str(run_dir), "--baseline", str(base_dir), "--format", "csv",
                   "--table", "comparison"]) == 0
    rows = _rows(capsys.readouterr().out)
    (p,) = [r for r in rows if r["table"] == "paired"]
    table1 = {r["method"]: r for r in rows if r["table"] == "comparison"}
    # Wilson 95 % of each run's SR and NE's standard error, from its evaluate.json files
    for name, ev in ((run_name, run), (base_name, base)):
        k, n = sum(e["SR"] for e in ev.values()), len(ev)
        lo, hi = proportion_confint(k, n, alpha=0.05, method="wilson")
        assert float(table1[name]["all SR lo"]) == pytest.approx(lo) and float(table1[name]["all SR hi"]) == pytest.approx(hi)
        ne = [e["NE"] for e in ev.values()]
        assert float(table1[name]["all NE se"]) == pytest.approx(np.std(ne, ddof=1) / np.sqrt(n))
    # exact McNemar on the discordant episodes of the common ones
    ids = sorted(set(base) & set(run))
    a = np.array([base[i]["SR"] for i in ids])
    b = np.array([run[i]["SR"] for i in ids])
    n01, n10 = int(np.sum((b == 1) & (a == 0))), int(np.sum((a == 1) & (b == 0)))
    assert n01 + n10 > 0  # something to test
    dropped = len(set(base) ^ set(run))
    assert (int(p["b"]), int(p["c"]), int(p["n"]), int(p["dropped"])) == (n01, n10, len(ids), dropped)
    table = [[int(np.sum((a == 1) & (b == 1))), n10], [n01, int(np.sum((a == 0) & (b == 0)))]]
    assert float(p["McNemar p"]) == pytest.approx(mcnemar(table, exact=True).pvalue)
    # paired bootstrap percentile interval of the SR difference: scipy's, on another random stream
    d = (b - a).astype(float)
    ref = sps.bootstrap((d,), np.mean, n_resamples=10_000, method="percentile", random_state=0).confidence_interval
    assert [float(p["dSR lo"]), float(p["dSR hi"])] == pytest.approx([ref.low, ref.high], abs=boot_tol)
    assert float(p["dSR"]) == pytest.approx(d.mean())
    assert p["run_dir"] == str(run_dir) and p["config_hash"]  # traceable to its run.json


def test_csv_numbers_of_two_real_runs_match_an_independent_computation(tea_run_dir, oracle_run_dir, capsys):
    # two episodes: a discrete bootstrap distribution whose 2.5 / 97.5 % quantiles both resamplings hit exactly
    _check_against_independent(oracle_run_dir, tea_run_dir, "Oracle", "TEA-AgriVLN (stand-in)", 1e-9, capsys)


def test_csv_numbers_of_two_larger_runs_match_an_independent_computation(three_runs, capsys):
    # 120 episodes, one missing from the run: compared on the 119 common ones; bootstrap within Monte Carlo error
    _check_against_independent(three_runs[0], three_runs[2], "AgriVLN", "TEA-AgriVLN", 0.02, capsys)


def _fake_run(root, name, experiment, outcomes, seed):
    """A finished run folder over ``outcomes`` (episode id -> SR), NE random: evaluate.json files + summary.json."""
    d = root / name
    rng = np.random.default_rng(seed)
    results = []
    for eid, sr in outcomes.items():
        (d / eid).mkdir(parents=True)
        r = EpisodeResult(eid, sr, float(rng.random() * 3), (1, 2), 10.0, "valid_stop" if sr else "deviation", 12.0, 9.0)
        write_evaluate(d / eid, r)
        results.append(r)
    write_summary(d, summarise(results, A2A, name=name))
    (d / "run.json").write_text(json.dumps({"name": name, "choices": {"experiment": experiment}, "config_hash": seed}))
    return d


@pytest.fixture
def three_runs(tmp_path):
    rng = np.random.default_rng(11)
    ids = [f"farm_{i}" for i in range(1, 121)]
    base = {e: int(rng.random() < 0.5) for e in ids}
    flip = lambda p: {e: (1 if rng.random() < p else s) for e, s in base.items()}  # noqa: E731
    return [_fake_run(tmp_path, "agrivln-x", "agrivln", base, 1),
            _fake_run(tmp_path, "tea_no_seg-x", "tea_no_seg", flip(0.15), 2),
            _fake_run(tmp_path, "tea_agrivln-x", "tea_agrivln", {e: s for e, s in flip(0.4).items() if e != "farm_1"}, 3)]


def test_holm_is_applied_across_the_rows(three_runs, capsys):
    assert compare.main([str(three_runs[0]), str(three_runs[1]), str(three_runs[2]), "--format", "csv",
                         "--paper"]) == 0
    rows = _rows(capsys.readouterr().out)
    assert [r["method"] for r in rows] == ["w/o segmentation", "TEA-AgriVLN"]
    raw = [float(r["McNemar p"]) for r in rows]
    assert [float(r["Holm p"]) for r in rows] == pytest.approx(list(multipletests(raw, method="holm")[1]))
    assert float(rows[0]["Holm p"]) > raw[0] or float(rows[1]["Holm p"]) > raw[1]  # adjusted, not copied
    assert [r["sig."] for r in rows] == ["yes" if float(r["Holm p"]) < 0.05 else "no" for r in rows]
    assert rows[1]["sig."] == "yes" and rows[1]["dropped"] == "1" and rows[1]["n"] == "119"  # the intersection
    assert all(0 < float(r["MDD SR"]) < 0.5 for r in rows)


def test_md_and_latex_show_intervals_and_the_kind(three_runs, capsys):
    assert T.main([*map(str, three_runs), "--baseline", str(three_runs[0]), "--table", "ablation", "--paper"]) == 0
    md = capsys.readouterr().out
    assert md.startswith("### Paired comparison against AgriVLN")
    assert "Holm p" in md and "MDD SR" in md and "paired bootstrap 95% interval (10000 resamples, seed 0)" in md
    assert "±" in md and "NE (m)" in md and "Wilson 95% interval" in md
    assert compare.main([str(three_runs[0]), str(three_runs[2]), "--format", "latex"]) == 0
    tex = capsys.readouterr().out
    assert r"$\pm$" in tex and "paired bootstrap" in tex and "±" not in tex


def test_no_common_episode_is_refused_with_one_line(tmp_path, capsys):
    a = _fake_run(tmp_path, "agrivln-a", "agrivln", {"farm_1": 1, "farm_2": 0}, 1)
    b = _fake_run(tmp_path, "tea_agrivln-b", "tea_agrivln", {"forest_1": 1}, 2)
    assert cli.main(["compare", str(a), str(b)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "share no episode" in err[0]
    assert T.main([str(b), "--baseline", str(tmp_path / "nope")]) == 2
    assert "not a finished run folder" in capsys.readouterr().err


def test_power_command(capsys):
    assert cli.main(["power", "--sr", "0.47", "--delta", "0.03", "--discordant", "0.15", "--n", "1560"]) == 0
    out = capsys.readouterr().out
    assert "unpaired" in out and "paired" in out and "episodes per run" in out
    n_unpaired = int(out.split("unpaired (two runs on different episodes): ")[1].split()[0])
    n_paired = int(out.split("given): ")[1].split()[0])
    assert n_paired < n_unpaired / 2  # pairing is what makes a 3-point difference measurable on A2A
    assert "minimum detectable difference 0.027 paired, 0.050 unpaired" in out
    assert power.main(["--sr", "0.47", "--delta", "0.03"]) == 0
    assert "if the runs' successes were independent" in capsys.readouterr().out
    assert cli.main(["power", "--sr", "0.47", "--delta", "0.03", "--discordant", "0.0001"]) == 2


def test_paper_mode_marks_only_what_survives_holm(tmp_path, capsys):
    # two runs, each solving 6 episodes the baseline fails (b = 6, c = 0): raw McNemar p = 2 / 2^6 = 0.031 < 0.05
    # for both, Holm-adjusted 0.0625 >= 0.05 for both: nothing is marked significant
    ids = [f"farm_{i}" for i in range(1, 41)]
    base = _fake_run(tmp_path, "agrivln-b", "agrivln", {e: 0 for e in ids}, 1)
    runs = [_fake_run(tmp_path, f"{exp}-r", exp, {e: int(i < 6) for i, e in enumerate(ids)}, 2 + k)
            for k, exp in enumerate(("tea_no_seg", "tea_agrivln"))]
    assert compare.main([str(base), *map(str, runs), "--paper", "--format", "csv"]) == 0
    rows = _rows(capsys.readouterr().out)
    assert [float(r["McNemar p"]) for r in rows] == pytest.approx([0.03125, 0.03125])
    assert [float(r["Holm p"]) for r in rows] == pytest.approx([0.0625, 0.0625])
    assert [r["sig."] for r in rows] == ["no", "no"] and [r["b"] for r in rows] == ["6", "6"]
