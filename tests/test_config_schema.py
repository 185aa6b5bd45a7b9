"""The config schema: a wrong type, choice or range stops the run before anything is built (issue 9, case 2)."""

from pathlib import Path

import pytest
from functools import lru_cache

from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from tea.config_schema import problems, validate
from tea.errors import ConfigError

CONF = Path(__file__).resolve().parent.parent / "conf"


def compose_cfg(*overrides):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="config", overrides=["name=t", "out_dir=/tmp/unused", *overrides])


@lru_cache(maxsize=None)
def _base(groups: tuple[str, ...]):
    return compose_cfg(*groups)


def quick_cfg(*overrides):
    """compose_cfg for many cases: group choices are composed once, values merged in (composing costs ~1 s here)."""
    groups = tuple(o for o in overrides if (CONF / o.split("=")[0]).is_dir())
    cfg = _base(groups).copy()
    OmegaConf.set_struct(cfg, False)
    values = [o.lstrip("+") for o in overrides if o not in groups]
    return OmegaConf.merge(cfg, OmegaConf.from_dotlist(values)) if values else cfg


@pytest.mark.parametrize("override, key, allowed", [
    ("workers=0", "workers", ">= 1"),
    ("workers=-1", "workers", ">= 1"),
    ("tea.t_z=2", "tea.t_z", "(0, 1]"),  # a zone wider than the image
    ("tea.h_z=0", "tea.h_z", "(0, 1]"),
    ("alarm.tau_plus=abc", "alarm.tau_plus", "[0, 1]"),
    ("alarm.tau_minus=1.5", "alarm.tau_minus", "[0, 1]"),
    ("alarm.rule=both", "alarm.rule", "'bidirectional'"),
    ("mode=onlin", "mode", "'online', 'reference'"),
    ("protocol=a2a_v9", "protocol", "'a2a'"),
    ("tea.unlisted=maybe", "tea.unlisted", "'unknown'"),
    ("tea.c_plus=[1,2]", "tea.c_plus", "list of 3"),
    ("resume=2", "resume", "true or false"),
    ("evidence.save=all", "evidence.save", "'alarm'"),
    ("dataset.scenes=[moon]", "dataset.scenes", "'farm'"),
])
def test_wrong_values_name_key_value_and_what_is_allowed(override, key, allowed):
    with pytest.raises(ConfigError) as info:
        validate(quick_cfg(override))
    msg = str(info.value)
    assert info.value.key == key and allowed in msg and "\n" not in msg
    assert repr(info.value.value) in msg


@pytest.mark.parametrize("overrides, key", [
    (["vlm=gpt41mini", "vlm.timeout_s=0"], "vlm.timeout_s"),
    (["vlm=gpt41mini", "vlm.image_detail=mid"], "vlm.image_detail"),
    (["vlm=qwen", "vlm.dtype=int3"], "vlm.dtype"),
    (["vlm=qwen", "vlm.min_pixels=500000"], "vlm.min_pixels"),  # above max_pixels
    (["vlm=qwen", "+vlm.max_pixel=3"], "vlm.max_pixel"),  # a typo of a known key
    (["segmenter=sam2", "segmenter.pred_iou_thresh=1.2"], "segmenter.pred_iou_thresh"),
    (["experiment=fixed", "agent.action=[JUMP]"], "agent.action"),
    (["dataset.root.workers=0"], "dataset.root.workers"),
])
def test_known_keys_of_target_leaves_are_checked(overrides, key):
    errs = problems(quick_cfg(*overrides))
    assert [e.key for e in errs] == [key], [str(e) for e in errs]


def test_every_shipped_option_passes():
    # every option of every group, several groups per composition (composing is the cost: ~1 s each here)
    groups = {g: sorted(p.stem for p in (CONF / g).glob("*.yaml"))
              for g in ("experiment", "vlm", "llm", "classifier", "segmenter", "alarm", "dataset", "tracker")}
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        for i in range(max(len(v) for v in groups.values())):
            choice = [f"{g}={opts[i % len(opts)]}" for g, opts in groups.items()]
            cfg = compose(config_name="config", overrides=["name=t", "out_dir=/tmp/unused", *choice])
            assert problems(cfg) == [], choice


def test_a_secret_value_is_never_shown():
    with pytest.raises(ConfigError) as info:
        validate(compose_cfg("vlm=gpt41mini", "+vlm.api_key=sk-should-not-print-123456"))
    assert "should-not-print" not in str(info.value) and "vlm.api_key" in str(info.value)


def test_runner_refuses_before_building_anything(tmp_path, monkeypatch):
    import tea.build
    from tea.run import Runner

    def never(*a, **k):
        raise AssertionError("built a component despite a config error")

    monkeypatch.setattr(tea.build, "build_agent", never)
    cfg = compose_cfg("workers=0")
    with pytest.raises(ConfigError, match="workers=0"):
        Runner(cfg)
