"""Compose the real config: every experiment file, every option of every group."""

from pathlib import Path

import pytest
from omegaconf import OmegaConf

from tea.runtime.build import role_configs, tea_config
from tests.conftest import compose_shipped

CONF = Path(__file__).resolve().parent.parent / "conf"
EXPERIMENTS = sorted(p.stem for p in (CONF / "experiment").glob("*.yaml"))


def compose_cfg(*overrides):
    return compose_shipped(*overrides)


def test_default_is_tea_agrivln_with_paper_hyperparameters():
    cfg = compose_cfg()
    assert cfg.agent._target_ == "tea.method.agent.AgriVLNAgent" and cfg.agent.tea is True
    t = tea_config(cfg)
    assert (t.tau_a, t.t_z, t.b_z, t.h_z) == (0.02, 0.32, 0.4, 0.1)
    from tea.method.alarm import Bidirectional
    from tea.runtime.build import alarm_rule

    assert alarm_rule(cfg.alarm) == Bidirectional(tau_plus=0.5, tau_minus=0.1)
    assert t.c_u == (210, 210, 255) and t.c_plus == (185, 225, 255) and t.c_minus == (210, 210, 255)
    assert cfg.generation.temperature == pytest.approx(1e-4)
    assert cfg.protocol == "a2a" and cfg.mode == "online"


@pytest.mark.parametrize("exp", EXPERIMENTS)
def test_every_experiment_composes(exp):
    cfg = compose_cfg(f"experiment={exp}")
    OmegaConf.to_container(cfg, resolve=False)
    # every agent is the method's, but the remote one, whose decisions come from a tea-serve server
    assert cfg.agent._target_.startswith("tea.serve.client." if exp == "remote" else "tea.method.agent.")


def test_paper_ablations_change_what_they_should():
    assert compose_cfg("experiment=agrivln").agent.tea is False
    assert compose_cfg("experiment=tea_no_seg").segmenter._target_.endswith("ZoneSegmenter")
    assert compose_cfg("experiment=tea_no_cls").tea.robot_identity == ""
    assert compose_cfg("experiment=random").agent._target_ == "tea.method.agent.RandomAgent"
    assert compose_cfg("experiment=fixed").agent.action == "[FORWARD]"
    assert compose_cfg("experiment=oracle").agent._target_ == "tea.method.agent.OracleAgent"


@pytest.mark.parametrize("group", ["vlm", "segmenter", "alarm", "dataset", "llm", "classifier"])
def test_every_group_option_composes(group):
    for p in sorted((CONF / group).glob("*.yaml")):
        cfg = compose_cfg(f"{group}={p.stem}")
        assert cfg is not None


def test_roles_default_to_the_vlm():
    cfg = compose_cfg()
    roles = role_configs(cfg)
    assert roles["planner"] is roles["decider"] and roles["classifier"] is roles["decider"]
    cfg = compose_cfg("llm=gpt41")
    assert role_configs(cfg)["planner"].model == "gpt-4.1"


def test_alarm_groups():
    from tea.method.alarm import Bidirectional, ForwardOnly, Never, StopOnly
    from tea.runtime.build import alarm_rule

    for option, cls in [("bidirectional", Bidirectional), ("forward_only", ForwardOnly), ("stop_only", StopOnly),
                        ("never", Never)]:
        assert type(alarm_rule(compose_cfg(f"alarm={option}").alarm)) is cls
    assert alarm_rule(compose_cfg("alarm.tau_plus=0.3").alarm) == Bidirectional(0.3, 0.1)
