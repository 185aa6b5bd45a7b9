"""Compose the real config with every option of every group, every experiment and every sweep config (the
sweep configs' search spaces must name keys that exist), and the app's own --help."""

from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from tests.conftest import compose_shipped

CONF = Path(__file__).resolve().parent.parent / "conf"
GROUPS = sorted(p.name for p in CONF.iterdir() if p.is_dir() and p.name not in ("hydra", "sweep", "finetune", "__pycache__"))  # finetune: its own app
OPTIONS = [(g, p.stem) for g in GROUPS for p in sorted((CONF / g).glob("*.yaml"))]
SWEEPS = sorted(p.stem for p in (CONF / "sweep").glob("*.yaml"))


def compose_cfg(*overrides, hydra_cfg=False):
    if not hydra_cfg:
        return compose_shipped(*overrides)
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="config", overrides=["name=t", "out_dir=/tmp/unused", *overrides],
                       return_hydra_config=hydra_cfg)


def test_every_group_is_covered():
    assert {"experiment", "dataset", "vlm", "llm", "classifier", "segmenter", "alarm", "agent", "tracker"} <= set(GROUPS)
    assert {"alarm_thresholds", "tau_a", "zone", "robot_identity", "ablations"} <= set(SWEEPS)


@pytest.mark.parametrize("group", GROUPS)
def test_every_option_composes(group):
    options = [o for g, o in OPTIONS if g == group]
    assert options
    for option in options:  # composed once per session (tests/test_config.py composes them too)
        cfg = compose_shipped(f"{group}={option}")
        OmegaConf.to_container(cfg, resolve=False)
        if group != "experiment":
            assert cfg.get(group) is not None or option == "same", (group, option)  # `same`: empty on purpose


@pytest.mark.parametrize("sweep", SWEEPS)
def test_every_sweep_config_composes_with_a_valid_search_space(sweep):
    cfg = compose_cfg(f"+sweep={sweep}", hydra_cfg=True)
    assert cfg.sweep_name == sweep
    sweeper = cfg.hydra.sweeper
    if "optuna" in str(sweeper._target_).lower():
        pytest.importorskip("hydra_plugins.hydra_optuna_sweeper")
        assert sweeper.direction == "maximize" and sweeper.n_trials > 0
    params = sweeper.params or {}
    assert params, f"{sweep}: no search space"
    for key in params:
        if key in GROUPS:  # a config group swept by option name
            for opt in str(params[key]).split(","):
                assert (CONF / key / f"{opt.strip()}.yaml").is_file(), (sweep, key, opt)
        else:
            assert OmegaConf.select(cfg, key) is not None, f"{sweep}: {key} is not a config key"


def test_objective_and_callback_are_configured():
    cfg = compose_cfg(hydra_cfg=True)
    assert cfg.objective == "SR"
    assert cfg.hydra.callbacks.sweep_summary._target_ == "tea.experiments.sweep.SweepSummary"
    assert {"sweep", "objective", "dataset.root", "cache.dir"} <= set(cfg.hydra.job.config.override_dirname.exclude_keys)


def test_app_help_lists_groups_and_commands(run_py_help):
    for needle in ("== Config groups", "experiment   the paper row", "segmenter", "+sweep=alarm_thresholds",
                   "tea-report html", "Common commands", "sweep        with -m: +sweep=alarm_thresholds"):
        assert needle in run_py_help, needle
    assert "Powered by Hydra" not in run_py_help
