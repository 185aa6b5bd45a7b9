"""repeat=K: K normal run folders with their own seeds, a summary over them; sampled decoding gives new samples,
greedy decoding shares the reply cache and says a repeat is pointless."""

import json
import logging

from tea.runtime.app import _run_checked
from tea.runtime.repeat import pointless, repeat_config, run_repeats
from tests.conftest import compose_run_cfg


def _predictions(d):
    return {p.parent.name: p.read_text() for p in sorted(d.glob("*/predict.json"))}


def test_repeat_config_seeds_and_folders(synth_split, tmp_path):
    cfg = compose_run_cfg(synth_split, tmp_path / "r", "repeat=3", "generation.temperature=1.0", "seed=7")
    c = repeat_config(cfg, 2)
    assert c.out_dir == str(tmp_path / "r" / "repeat-2") and c.seed == 9 and c.generation.seed == 9 and c.repeat == 1
    assert not pointless(cfg)
    greedy = compose_run_cfg(synth_split, tmp_path / "g", "repeat=3")
    assert pointless(greedy) and repeat_config(greedy, 1).generation.seed is None  # greedy: the same cache keys
    assert not pointless(compose_run_cfg(synth_split, tmp_path / "x", "repeat=2", "experiment=random"))


def test_sampled_repeats_are_new_samples_and_resume(synth_split, tmp_path, capsys):
    out = tmp_path / "aa"
    cfg = compose_run_cfg(synth_split, out, "experiment=tea_no_seg", "repeat=2", "generation.temperature=1.0",
                          "vlm.noise=0.3")
    s = run_repeats(cfg, _run_checked)
    assert s["repeats"] == 2 and s["repeat_dirs"] == ["repeat-0", "repeat-1"] and not s["repeat_pointless"]
    a, b = _predictions(out / "repeat-0"), _predictions(out / "repeat-1")
    assert sorted(a) == sorted(b) == ["farm_1", "village_1"] and a != b  # the stand-in's noise, seeded per repeat
    seeds = [json.loads((out / f"repeat-{k}" / "manifest.json").read_text())["seeds"] for k in (0, 1)]
    assert [x["generation.seed"] for x in seeds] == [0, 1] and [x["seed"] for x in seeds] == [0, 1]
    parent = json.loads((out / "summary.json").read_text())
    srs = [json.loads((out / f"repeat-{k}" / "summary.json").read_text())["NE"] for k in (0, 1)]
    assert parent["NE_repeats"] == srs and abs(parent["NE"] - sum(srs) / 2) < 1e-12 and parent["NE_sd"] is not None
    assert "2 repeats of 2 episodes" in capsys.readouterr().out
    again = run_repeats(cfg, _run_checked)  # a rerun resumes every repeat: same samples, nothing recomputed
    assert again["NE_repeats"] == srs and _predictions(out / "repeat-1") == b


def test_greedy_repeats_share_the_cache_and_say_so(synth_split, tmp_path, caplog):
    out = tmp_path / "greedy"
    cfg = compose_run_cfg(synth_split, out, "experiment=tea_no_seg", "repeat=2", "vlm.noise=0.3")
    with caplog.at_level(logging.WARNING, logger="tea"):
        s = run_repeats(cfg, _run_checked)
    assert "a repeat is pointless" in caplog.text and s["repeat_pointless"]
    assert _predictions(out / "repeat-0") == _predictions(out / "repeat-1") and s["SR_sd"] == 0.0


def test_single_runs_and_repeats_never_share_a_folder(synth_split, tmp_path):
    import pytest

    from tea.core.errors import FatalError

    (tmp_path / "rep").mkdir()
    (tmp_path / "rep" / "repeats.json").write_text("{}")
    with pytest.raises(FatalError, match="holds repeats"):
        _run_checked(compose_run_cfg(synth_split, tmp_path / "rep"))
    (tmp_path / "one").mkdir()
    (tmp_path / "one" / "run.json").write_text("{}")
    with pytest.raises(FatalError, match="holds a single run"):
        run_repeats(compose_run_cfg(synth_split, tmp_path / "one", "repeat=2"), _run_checked)
