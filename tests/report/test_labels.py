"""Run labels: from the experiment and the overrides, never the folder path."""

import json

from tea.report.labels import label_for, main, run_label, run_meta


def test_experiment_names_are_the_papers():
    assert label_for("tea_agrivln") == "TEA-AgriVLN"
    assert label_for("tea_no_seg") == "w/o segmentation"
    assert label_for("tea_no_cls") == "w/o classification"
    assert label_for("agrivln") == "AgriVLN"
    assert label_for("my_method") == "my_method" and label_for(None) == "run"


def test_swept_keys_label_a_sweep_and_plumbing_is_left_out():
    ov = {"alarm.tau_plus": "0.30000000000000004", "experiment": "tea_agrivln", "dataset.limit": "2"}
    assert label_for("tea_agrivln", ov, vary=["alarm.tau_plus"]) == "tau+ = 0.3"
    assert label_for("tea_agrivln", ov, vary=["experiment"]) == "TEA-AgriVLN"
    assert label_for("tea_agrivln", ov, vary=["experiment", "alarm.tau_plus"]) == "TEA-AgriVLN, tau+ = 0.3"
    # on its own: method overrides shown, where / how much it ran not
    assert label_for("tea_agrivln", ov) == "TEA-AgriVLN, tau+ = 0.3"
    assert label_for("tea_agrivln", {"dataset.limit": "2", "tracker": "wandb", "seed": "1"}) == "TEA-AgriVLN"
    assert label_for("tea_agrivln", {"seed": "1"}, vary=["seed"]) == "seed = 1"  # a seed sweep is about seeds
    assert label_for("x", {"+segmenter": "zone"}, vary=["segmenter"]) == "segmenter = zone"
    assert label_for("tea_agrivln", {"alarm.tau_minus": "5"}, vary=["alarm.tau_minus"]) == "tau- = 5"
    # a grid that also varied result-neutral settings: they stay out of the label
    assert label_for("tea_agrivln", {"alarm.tau_plus": "0.36044278952248554", "progress": "False"},
                     vary=["alarm.tau_plus", "progress"]) == "tau+ = 0.36"


def test_every_result_neutral_key_of_the_config_hash_is_plumbing():
    from tea.report.labels import _plumbing
    from tea.runtime.settings import neutral_keys

    assert [k for k in sorted(neutral_keys()) if not _plumbing(k)] == []
    assert _plumbing("vlm.timeout_s") and _plumbing("tea.pool_workers") and not _plumbing("tea.tau_a")


def test_run_meta_from_job_json_run_json_or_name(tmp_path):
    job = tmp_path / "ablations" / "dataset.limit=2,experiment=tea_no_cls"
    job.mkdir(parents=True)
    (job / "job.json").write_text(json.dumps({"num": 2, "overrides": ["dataset.limit=2", "experiment=tea_no_cls"]}))
    assert run_meta(job) == {"experiment": "tea_no_cls", "overrides": {"dataset.limit": "2", "experiment": "tea_no_cls"}}
    assert run_label(job) == "w/o classification"
    run = tmp_path / "whatever"
    run.mkdir()
    (run / "run.json").write_text(json.dumps({"name": "x", "choices": {"experiment": "agrivln"},
                                              "argv": ["alarm.tau_plus=0.7", "--multirun"]}))
    assert run_label(run) == "AgriVLN, tau+ = 0.7"
    old = tmp_path / "fixed-synthetic-heuristic"
    old.mkdir()
    (old / "summary.json").write_text("{}")
    assert run_label(old) == "Fixed"  # a folder from before run.json: its name's prefix


def test_cli(tmp_path, capsys):
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "summary.json").write_text(json.dumps({"name": "tea_agrivln-x"}))
    assert main([str(tmp_path / "r")]) == 0 and capsys.readouterr().out.startswith("TEA-AgriVLN\t")
    assert main([str(tmp_path / "nope")]) == 2 and "not a run folder" in capsys.readouterr().err
