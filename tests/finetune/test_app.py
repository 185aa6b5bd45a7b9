"""The Hydra app end to end on a hand-written synthetic split: smoke fine-tune, eval_only, superpixel fit, errors."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
CONF = ROOT / "conf"


def compose_ft(*overrides):
    from hydra import compose, initialize_config_dir

    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="finetune", overrides=[f"hydra.searchpath=[file://{CONF / 'finetune'}]", *overrides])


def test_groups_compose_and_stay_out_of_run_config():
    cfg = compose_ft("name=t", "out_dir=/tmp/unused")
    assert cfg.model.kind == "sam2" and cfg.model.path == "facebook/sam2.1-hiera-large" and cfg.model.freeze_encoder
    assert cfg.data.ground == "sparse_plant" and cfg.model.loss.focal == 20.0 and cfg.tracker._target_ == "tea.callbacks.trackers.NullTracker"
    smoke = compose_ft("preset=smoke", "name=t", "out_dir=/tmp/unused")
    assert smoke.model.init == "tiny_random" and smoke.trainer.max_steps == 30 and smoke.trainer.device == "cpu"
    assert compose_ft("model=superpixel", "name=t", "out_dir=/x").model.kind == "superpixel"
    assert compose_ft("data=coco", "name=t", "out_dir=/x").data.source == "coco"
    assert compose_ft("tracker=wandb", "name=t", "out_dir=/x").tracker._target_ == "tea.callbacks.trackers.WandbTracker"
    # run.py's own composition has no data / model / trainer / preset groups
    assert not any((CONF / g).exists() for g in ("data", "model", "trainer", "preset"))


def _smoke(fake_split, out, *extra):
    return compose_ft("preset=smoke", "name=smoke-test", f"out_dir={out}", f"data.root_dir={fake_split}",
                      "data.heldout_ids=[mountain_1]", "data.max_frames_per_episode=2", "trainer.max_steps=3",
                      "trainer.log_every=1", "model.tiny_image_size=128", "eval.max_frames=1", "eval.examples=1",
                      "eval.segmenter.points_per_side=4", "progress=false", *extra)


@pytest.mark.slow
def test_smoke_finetune_then_eval_only(fake_split, tmp_path, caplog):
    pytest.importorskip("transformers")
    import logging

    from tea.finetune.app import main

    caplog.set_level(logging.INFO, logger="tea.finetune")

    out = tmp_path / "checkpoints" / "smoke-test"
    res = main(_smoke(fake_split, out, "trainer.eval_every_epochs=1"))
    m = json.loads((out / "metrics.json").read_text())
    assert set(m) >= {"before", "after", "loss", "split", "train"}
    for part in ("before", "after"):
        assert 0.0 <= m[part]["miou"] <= 1.0 and 0.0 <= m[part]["recall"] <= 1.0
        assert 0.0 <= m[part]["zone_accuracy"] <= 1.0 and m[part]["frames"] == 1
    assert m["split"] == {"train": ["forest_1"], "heldout": ["mountain_1"], "train_frames": 2, "heldout_frames": 1}
    assert m["loss"]["first_step"] == 1 and m["loss"]["last_step"] == 3 and m["train"]["cached_encoder"] is True
    assert m["train"]["views"] == 4  # 2 frames x 2 views (the frame + one augmentation), each encoded once
    assert res["after"] == m["after"]
    for f in ("config.json", "model.safetensors", "finetune_config.yaml", "train_log.jsonl"):
        assert (out / f).is_file(), f
    assert len(list((out / "examples").glob("*.png"))) == 2
    table = caplog.text
    assert "before" in table and "after" in table and "miou" in table and "segmenter.model=" in table
    assert "epoch 1 step 2: held-out miou" in table  # 4 views / batch 2: the per-epoch evaluation ran once

    ev = main(_smoke(fake_split, tmp_path / "ev", "eval_only=true", "model.init=pretrained", f"model.path={out}"))
    e = json.loads((tmp_path / "ev" / "eval.json").read_text())
    assert e["eval"] == ev["eval"] and e["eval"]["miou"] == pytest.approx(m["after"]["miou"])
    assert not (tmp_path / "ev" / "model.safetensors").exists()


@pytest.mark.slow
def test_superpixel_fit_writes_a_loadable_segmenter_config(fake_split, tmp_path, caplog):
    pytest.importorskip("optuna")
    import logging
    import shlex

    caplog.set_level(logging.INFO)
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    from tea.finetune.app import main
    from tea.segment.superpixel import SuperpixelSegmenter

    before = sorted(p.name for p in (CONF / "segmenter").iterdir())
    res = main(compose_ft("model=superpixel", "name=sp", f"out_dir={tmp_path / 'sp'}", f"data.root_dir={fake_split}",
                          "data.heldout_ids=[mountain_1]", "model.n_trials=4", f"model.base_config={CONF}/segmenter/superpixel.yaml",
                          "eval.examples=0"))
    seg_yaml = tmp_path / "sp" / "conf" / "segmenter" / "sp.yaml"  # a config group inside the output folder
    assert sorted(p.name for p in (CONF / "segmenter").iterdir()) == before  # the checkout's conf/ is untouched
    assert res["fit"]["segmenter_config"] == str(seg_yaml)
    m = json.loads((tmp_path / "sp" / "metrics.json").read_text())
    assert m["fit"]["trials"] == 4 and set(m["fit"]["params"]) == {"merge_threshold", "texture_weight", "region_size",
                                                                   "min_region_frac"}
    assert 0 <= m["before"]["miou"] <= 1 and 0 <= m["after"]["miou"] <= 1 and res["fit"] == m["fit"]
    seg = instantiate(OmegaConf.load(seg_yaml))
    assert isinstance(seg, SuperpixelSegmenter)
    assert seg.merge_threshold == pytest.approx(m["fit"]["params"]["merge_threshold"])
    assert seg.region_size == m["fit"]["params"]["region_size"]
    base = OmegaConf.load(CONF / "segmenter" / "superpixel.yaml")
    assert seg.algorithm == base.algorithm and seg.scale == base.scale  # untouched arguments keep the run's values
    assert "setup plugin" not in caplog.text  # optuna's alembic import is quiet
    # the printed command works as printed (from the folder it was printed in)
    from tea.finetune.app import use_command

    printed = use_command(tmp_path / "sp", "sp")
    assert printed in caplog.text
    args = shlex.split(printed)[2:]
    p = subprocess.run([sys.executable, str(CONF.parent / "run.py"), *args, "--cfg", "job"], capture_output=True,
                       text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    job = OmegaConf.create(p.stdout)
    assert job.segmenter.merge_threshold == pytest.approx(seg.merge_threshold) and job.segmenter.region_size == seg.region_size


@pytest.mark.parametrize("override, message", [
    ("data.source=nope", "data.source must be synthetic or coco"),
    ("data.heldout_ids=[nope_1]", "not in the selected data"),
    ("data.ground=paved_road", "no synthetic episode"),
    ("model.init=weird", "model.init must be"),
])
def test_config_mistakes_exit_2_with_one_line(fake_split, tmp_path, capsys, override, message):
    from tea.finetune.app import hydra_main

    cfg = _smoke(fake_split, tmp_path / "x", override)
    with pytest.raises(SystemExit) as e:
        hydra_main(cfg)
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert message in err and err.count("\n") == 0 and not (tmp_path / "x" / "model.safetensors").exists()


def test_missing_weights_stop_before_training(fake_split, tmp_path, capsys):
    from tea.finetune.app import hydra_main

    cfg = _smoke(fake_split, tmp_path / "x", "model.init=pretrained", "model.path=facebook/sam2.1-hiera-large",
                 f"model.checkpoints_dir={tmp_path / 'none'}")
    with pytest.raises(SystemExit):
        hydra_main(cfg)
    assert "sam2.1-hiera-large" in capsys.readouterr().err


def test_module_composes_from_any_folder(tmp_path):
    r = subprocess.run([sys.executable, "-m", "tea.finetune", "preset=smoke", "model=superpixel",
                        "--cfg", "job"], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "kind: superpixel" in r.stdout and "init: tiny_random" in r.stdout


@pytest.mark.slow
def test_app_shows_a_loss_bar_and_writes_its_log(fake_split, tmp_path):
    """The console app end to end: a progress bar with the loss on stderr, finetune.log with every step."""
    pytest.importorskip("transformers")
    out = tmp_path / "ck"
    args = ["preset=smoke", "name=t", f"out_dir={out}", f"data.root_dir={fake_split}", "data.heldout_ids=[mountain_1]",
            "data.max_frames_per_episode=2", "trainer.max_steps=3", "trainer.log_every=1", "model.tiny_image_size=128",
            "eval.max_frames=1", "eval.examples=0", "eval.segmenter.points_per_side=4"]
    r = subprocess.run([sys.executable, "-m", "tea.finetune", *args], cwd=tmp_path, capture_output=True, text=True,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "train: 100%" in r.stderr and "loss=" in r.stderr and "3/3" in r.stderr
    assert "miou" in r.stdout and "[INFO]" not in r.stdout  # plain lines on the console
    assert "step 1/3" not in r.stdout + r.stderr  # the per-step lines are the log file's (DEBUG)
    text = (out / "finetune.log").read_text()
    assert "[tea.finetune][INFO] - data: " in text and "loss: first" in text and "miou" in text
    assert "step 3/3 epoch" in text and "[DEBUG]" in text


def test_help_lists_only_the_fine_tuning_groups():
    p = subprocess.run([sys.executable, "-m", "tea.finetune", "--help"], capture_output=True, text=True, timeout=120,
                       cwd=ROOT)
    assert p.returncode == 0, p.stderr
    block = p.stdout.split("== Config groups (group=option) ==")[1].split("== Keys")[0]
    groups = [ln.split()[0] for ln in block.splitlines() if ln.strip()]
    assert groups == ["data", "model", "trainer", "preset", "tracker"]  # not run.py's experiment, segmenter, ...
