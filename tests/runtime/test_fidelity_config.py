"""The fidelity options are checked by the config schema, and the preset and the SAM2 config say what docs/fidelity.md says."""

import pytest
from omegaconf import OmegaConf

from tea.runtime.config import problems

from tests.conftest import CONF_DIR
from tests.runtime.test_config import quick_cfg


@pytest.mark.parametrize("override, key", [
    ("tea.zone_raster=pixel", "tea.zone_raster"),
    ("tea.filter_order=random", "tea.filter_order"),
    ("tea.filter_iou=1.5", "tea.filter_iou"),
    ("tea.frame_size=screen", "tea.frame_size"),
    ("tea.round_to=-1", "tea.round_to"),
    ("tea.label=letters", "tea.label"),
    ("tea.map_style=layered", "tea.map_style"),
    ("tea.classifier_tags=both", "tea.classifier_tags"),
    ("decider.action_parser=lenient", "decider.action_parser"),
    ("decider.statement_tag=status", "decider.statement_tag"),
    ("decider.statement_rules=any", "decider.statement_rules"),
    ("loop.horizon=late", "loop.horizon"),
    ("loop.states_logged_at=later", "loop.states_logged_at"),
])
def test_fidelity_options_are_checked(override, key):
    assert [e.key for e in problems(quick_cfg(override))] == [key]


def test_the_preset_and_the_defaults_pass_the_schema():
    assert problems(quick_cfg("experiment=tea_agrivln_released")) == []
    assert problems(quick_cfg("tea.filter_iou=null", "tea.round_to=null")) == []
    assert problems(quick_cfg("vlm=gpt41mini", "vlm.sampling=[seed]")) == []
    assert [e.key for e in problems(quick_cfg("vlm=gpt41mini", "vlm.sampling=[top_k]"))] == ["vlm.sampling"]


def test_sam2_config_has_the_released_generator_settings():
    c = OmegaConf.load(CONF_DIR / "segmenter" / "sam2.yaml")
    assert (c.points_per_side, c.pred_iou_thresh, c.box_nms_thresh) == (96, 0.5, 0.9)
    assert c.model.endswith("sam2.1-hiera-large")
