"""One colour per method in every figure: a paper experiment always has its own, a variant a spare one, and a
figure that leaves runs out keeps the others' colours."""

from types import SimpleNamespace

from tea.report import figures
from tea.report.palette import EXPERIMENT_COLOURS, SPARE, colours


def run(exp, label):
    return SimpleNamespace(experiment=exp, label=label)


def test_experiments_keep_their_colour_whatever_the_order():
    a = colours([run("agrivln", "AgriVLN"), run("tea_agrivln", "TEA-AgriVLN")])
    b = colours([run("tea_agrivln", "TEA-AgriVLN"), run("random", "Random"), run("agrivln", "AgriVLN")])
    assert a["TEA-AgriVLN"] == b["TEA-AgriVLN"] == EXPERIMENT_COLOURS["tea_agrivln"]
    assert a["AgriVLN"] == b["AgriVLN"] == EXPERIMENT_COLOURS["agrivln"]


def test_variants_get_distinct_spare_colours():
    c = colours([run("tea_agrivln", "TEA-AgriVLN"), run("tea_agrivln", "TEA-AgriVLN, tau+ = 0.3"),
                 run("tea_agrivln", "TEA-AgriVLN, tau+ = 0.7"), run(None, "my run")])
    spare = [c["TEA-AgriVLN, tau+ = 0.3"], c["TEA-AgriVLN, tau+ = 0.7"], c["my run"]]
    assert spare == list(SPARE[:3]) and not set(spare) & set(EXPERIMENT_COLOURS.values())


def test_all_figures_of_one_call_share_one_palette(monkeypatch, tmp_path):
    seen = []
    monkeypatch.setattr(figures, "load_runs", lambda paths: [run("agrivln", "AgriVLN"), run("tea_agrivln", "TEA")])
    for name in ("group_figure", "alarm_figure"):
        monkeypatch.setattr(figures, name, lambda *a, **k: seen.append(a[-1]) or [])
    figures.make_figures([tmp_path], tmp_path / "out")
    assert len(seen) == 3 and all(p is seen[0] for p in seen) and seen[0]["AgriVLN"] == EXPERIMENT_COLOURS["agrivln"]
