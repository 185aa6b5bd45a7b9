"""The segment cache's keys of the shipped sam2 and zone segmenters: byte for byte what their hand lists made (users'
segment caches stay valid), for the shipped configs and variants of each."""

import functools
from pathlib import Path

import hydra.utils
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from tea.segment.base import make_config_key
from tea.segment.sam2 import local_weights_fingerprint, resolve_device, resolve_dtype

CONF = Path(__file__).resolve().parents[2] / "conf"
SAM2_KEYED = ("model", "points_per_side", "pred_iou_thresh", "stability_score_thresh", "stability_score_offset",
              "mask_threshold", "box_nms_thresh", "crop_n_layers", "crop_nms_thresh", "crop_overlap_ratio",
              "crop_n_points_downscale_factor", "min_mask_region_area", "multimask_output", "max_masks")


def _sam2_hand_list(s):
    key = {k: getattr(s, k) for k in SAM2_KEYED} | {"dtype": resolve_dtype(s.dtype, resolve_device(s.device))}
    if local_weights_fingerprint(s.model) is not None:
        key["weights"] = local_weights_fingerprint(s.model)
    return make_config_key("sam2", 1, key)


def _zone_hand_list(s):
    return make_config_key("zone", 1, {"t_z": s.t_z, "b_z": s.b_z, "h_z": s.h_z})


@functools.cache
def _shipped(name):
    """The resolved segmenter node of ``segmenter=<name>`` as a run composes it."""
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose(config_name="config", overrides=["name=t", "out_dir=/tmp/unused", f"segmenter={name}"])
    return OmegaConf.to_container(cfg.segmenter, resolve=True)


def _built(name, change):
    return hydra.utils.instantiate({**_shipped(name), **change}, _convert_="all")


def test_the_sam2_key_is_the_hand_lists(tmp_path):
    folder = tmp_path / "ft"
    folder.mkdir()
    (folder / "model.safetensors").write_bytes(b"weights")
    for change in ({}, {"dtype": "float16"}, {"device": "cpu", "points_per_batch": 8}, {"max_masks": 5},
                   {"checkpoints_dir": None, "allow_download": True, "encoder_batch_size": 1,
                    "encoder_max_wait_ms": 0.0}, {"model": str(folder)}, {"crop_n_layers": 1, "pred_iou_thresh": 0.7}):
        s = _built("sam2", change)
        assert s.config_key() == _sam2_hand_list(s), change


def test_the_zone_key_is_the_hand_lists():
    for change in ({}, {"t_z": 0.5}, {"b_z": 0.3, "h_z": 0.2}):
        s = _built("zone", change)
        assert s.config_key() == _zone_hand_list(s), change


def test_a_new_segmenter_setting_is_keyed_by_its_declaration_alone():
    """A setting added to a segmenter's constructor is in its config key unless marked NEUTRAL or UNKEYED."""
    from typing import Annotated

    from tea.core.params import NEUTRAL, UNKEYED
    from tea.segment.zone import ZoneSegmenter

    def with_knob(tp):
        class Knobbed(ZoneSegmenter):
            def __init__(self, t_z: float = 0.32, b_z: float = 0.4, h_z: float = 0.1, knob: tp = 0):
                super().__init__(t_z, b_z, h_z)
                self.knob = knob

        return Knobbed

    base = ZoneSegmenter().config_key()
    zone = {"t_z": 0.32, "b_z": 0.4, "h_z": 0.1}
    assert with_knob(int)().config_key() == make_config_key("zone", 1, {**zone, "knob": 0})
    assert with_knob(int)(knob=1).config_key() == make_config_key("zone", 1, {**zone, "knob": 1})
    for tp in (Annotated[int, UNKEYED], Annotated[int, NEUTRAL]):
        assert with_knob(tp)(knob=1).config_key() == base, tp


def test_the_superpixel_key_is_the_hand_lists():
    common = ("algorithm", "iterations", "scale", "blur", "merge_threshold", "texture_weight", "min_region_frac",
              "max_regions")
    own = {"seeds": ("num_superpixels", "seeds_levels", "seeds_prior", "seeds_histogram_bins")}
    for change in ({}, {"algorithm": "seeds"}, {"algorithm": "slico", "ruler": 3.0}, {"num_superpixels": 9},
                   {"max_regions": 40, "scale": 1.0}):
        s = _built("superpixel", change)
        names = common + own.get(s.algorithm, ("region_size", "ruler", "min_element_size"))
        assert s.config_key() == make_config_key("superpixel", 1, {k: getattr(s, k) for k in names}), change
