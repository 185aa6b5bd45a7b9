"""The reply-cache keys of the local HF backend and the heuristic stand-in: byte for byte what their hand lists made
(users' reply caches stay valid), for every shipped config using them and variants of each."""

import functools
import hashlib
import json
from pathlib import Path

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

CONF = Path(__file__).resolve().parents[2] / "conf"


def _hf_hand_list(m):
    """The HF backend's cache identity as its hand list wrote it."""
    return json.dumps({
        "model": m.model_id, "revision": m.revision, "dtype": str(m.dtype),
        "attn_implementation": m.attn_implementation, "min_pixels": m.min_pixels,
        "max_pixels": m.max_pixels, "trust_remote_code": m.trust_remote_code,
    }, sort_keys=True)


_HEURISTIC_PLAIN = ("analysis_width", "block_frac", "c_minus", "c_plus", "centre_tol", "clear_frac", "clear_minus",
                    "colour_words", "diff_thr", "firm_factor", "horizon", "known_nouns", "label_box", "name",
                    "near_area", "near_bottom", "noise", "object_frac", "open_frac", "reach_area", "reach_bottom",
                    "rotate_tol", "see_area", "strict_bottom", "tall_frac")


def _heuristic_hand_list(m):
    """The heuristic stand-in's cache identity as it was written (its plain attributes, then the palette's)."""
    plain = {k: getattr(m, k) for k in _HEURISTIC_PLAIN}
    plain.update(zone=m.zone, colour_dist=m.palette.max_dist,
                 lightness_weight=m.palette.l_weight,
                 palette=dict(zip(m.palette.names, m.palette.bgr.reshape(-1, 3).tolist())))
    return json.dumps(plain, sort_keys=True, default=str)


DIGESTS = {"vlm/qwen": "4a8b14ae3113bceb", "classifier/qwen": "4a8b14ae3113bceb",  # sha256 of the shipped keys
           "vlm/heuristic": "b976b9da5dc308f5", "classifier/heuristic": "b976b9da5dc308f5"}
HF_VARIANTS = ({}, {"dtype": "bfloat16"}, {"revision": "abc123"}, {"min_pixels": 3136, "max_pixels": None},
               {"attn_implementation": "eager"}, {"attn_implementation": None}, {"trust_remote_code": True},
               {"model": "Qwen/Qwen2.5-VL-3B-Instruct"}, {"batch_size": 1, "device_map": "cpu", "max_wait_ms": 0.0},
               {"checkpoints_dir": None, "allow_download": True, "temperature": 0.7, "max_tokens": 7, "name": "x"})
HEURISTIC_VARIANTS = ({}, {"noise": 0.1}, {"t_z": 0.5, "h_z": 0.2}, {"label_box": [10, 12]}, {"colour_dist": 30},
                      {"lightness_weight": 1}, {"name": "heuristic:other"}, {"c_plus": [1, 2, 3]},
                      {"centre_tol": 0.2, "diff_thr": 9, "analysis_width": 160})


@functools.cache
def _shipped_nodes() -> tuple[tuple[str, dict], ...]:
    """(group/option, resolved node) of every shipped conf/vlm and conf/classifier option, as a run composes it."""
    out = []
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        for group in ("vlm", "classifier"):
            for p in sorted((CONF / group).glob("*.yaml")):
                cfg = compose(config_name="config", overrides=["name=t", "out_dir=/tmp/unused", f"{group}={p.stem}"])
                out.append((f"{group}/{p.stem}", OmegaConf.to_container(cfg[group], resolve=True)))
    return tuple(out)


def _shipped(target: str) -> list[tuple[str, dict]]:
    """The shipped options building ``target``, less the registry's own keys (taken out before instantiation)."""
    return [(name, {k: v for k, v in node.items() if k not in ("batching", "cache", "cache_dir")})
            for name, node in _shipped_nodes() if isinstance(node, dict) and node.get("_target_") == target]


@pytest.mark.parametrize("target, variants, hand_list", [
    ("tea.vlm.hf.HFChatModel", HF_VARIANTS, _hf_hand_list),
    ("tea.vlm.standins.heuristic.HeuristicVLM", HEURISTIC_VARIANTS, _heuristic_hand_list),
])
def test_the_key_is_the_hand_lists_for_every_shipped_config(target, variants, hand_list):
    import hydra.utils

    shipped = _shipped(target)
    assert [name.split("/")[0] for name, _ in shipped] == ["vlm", "classifier"]
    for name, node in shipped:
        for change in variants:
            m = hydra.utils.instantiate({**node, **change}, _convert_="all")
            assert m.cache_identity() == hand_list(m), (name, change)
            if not change:  # and the hand lists' output itself, by digest (the palette and nouns included)
                assert hashlib.sha256(m.cache_identity().encode()).hexdigest()[:16] == DIGESTS[name], name


def test_a_new_setting_is_keyed_by_its_declaration_alone():
    """A field added to a component's constructor is in its key, out of it, or in it only when set, by its marker."""
    from typing import Annotated

    from tea.core.params import KEYED_WHEN_SET, NEUTRAL, UNKEYED, cache_key

    class Component:
        def __init__(self, model: str = "m"):
            self.model = model

    def with_knob(tp):
        class Extended(Component):
            def __init__(self, model: str = "m", knob: tp = 0):
                super().__init__(model)
                self.knob = knob

        return Extended

    base = cache_key(Component())
    assert base == {"model": "m"} and cache_key(Component("n")) != base
    unmarked = with_knob(int)
    assert cache_key(unmarked()) == {"model": "m", "knob": 0} and cache_key(unmarked(knob=1)) != cache_key(unmarked())
    when_set = with_knob(Annotated[int, KEYED_WHEN_SET] | None)
    assert cache_key(when_set()) == base and cache_key(when_set(knob=1)) == {"model": "m", "knob": 1}
    for tp in (Annotated[int, UNKEYED], Annotated[int, UNKEYED] | None, Annotated[int, NEUTRAL]):
        assert cache_key(with_knob(tp)(knob=1)) == base, tp
    assert cache_key(unmarked(), knob="as stored otherwise") == {"model": "m", "knob": "as stored otherwise"}
