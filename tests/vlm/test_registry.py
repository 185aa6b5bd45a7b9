import numpy as np
import pytest
from omegaconf import OmegaConf

from tea.vlm.base import Message
from tea.vlm.cache import CachedChatModel
from tea.vlm.hf import HFChatModel
from tea.vlm.openai_backend import OpenAIChatModel
from tea.vlm.registry import build_models
from tea.vlm.standins.scripted import ScriptedChatModel

QWEN = {"_target_": "tea.vlm.hf.HFChatModel", "model": "Qwen/Qwen2.5-VL-7B-Instruct", "batch_size": 4}


def test_equal_configs_share_one_instance():
    cfgs = {
        "decider": OmegaConf.create(QWEN),
        "classifier": dict(QWEN),  # a plain dict equal to the DictConfig
        "planner": {**QWEN, "batch_size": 2},  # differs: its own instance
    }
    models = build_models(cfgs)
    # a local model gets one dynamic-batching scheduler in front, shared by the roles that share the instance
    assert isinstance(models["decider"].inner, HFChatModel)
    assert models["decider"] is models["classifier"]
    assert models["planner"] is not models["decider"]
    assert not models["decider"].loaded  # building a config loads no weights


def test_interpolations_resolve_before_comparison(monkeypatch):
    monkeypatch.setenv("TEA_TEST_MODEL", "Qwen/Qwen2.5-VL-3B-Instruct")
    root = OmegaConf.create(
        {
            "vlm": {"_target_": "tea.vlm.hf.HFChatModel", "model": "${oc.env:TEA_TEST_MODEL}"},
            "llm": {"_target_": "tea.vlm.hf.HFChatModel", "model": "Qwen/Qwen2.5-VL-3B-Instruct"},
        }
    )
    models = build_models({"decider": root.vlm, "planner": root.llm})
    assert models["decider"] is models["planner"]
    assert models["decider"].model_id == "Qwen/Qwen2.5-VL-3B-Instruct"


def test_cache_wrapping_and_aliases(tmp_path):
    s = {"_target_": "tea.vlm.standins.scripted.ScriptedChatModel", "replies": ["r1", "r2"], "name": "scripted:t"}
    models = build_models(
        {"decider": s, "classifier": "decider", "planner": {**s, "cache": False}, "other": None},
        cache_dir=tmp_path,
    )
    assert "other" not in models
    d = models["decider"]
    assert isinstance(d, CachedChatModel) and models["classifier"] is d
    assert d.cache_dir == tmp_path / "replies"
    assert isinstance(models["planner"], ScriptedChatModel)
    assert models["planner"] is d.inner  # same backend config: one instance, cached for one role only
    msgs = [Message("user", [np.zeros((2, 2, 3), np.uint8), "hi"])]
    assert d.chat(msgs).text == "r1" and d.chat(msgs).cached


def test_no_cache_dir_means_no_wrapper_and_ready_instances_pass_through():
    ready = ScriptedChatModel(["x"])
    models = build_models({"a": ready, "b": {"_target_": "tea.vlm.standins.scripted.ScriptedChatModel"}})
    assert models["a"] is ready and isinstance(models["b"], ScriptedChatModel)
    with pytest.raises(KeyError, match="nowhere"):
        build_models({"a": "nowhere"})
    with pytest.raises(ValueError, match="_target_"):
        build_models({"a": {"model": "x"}})


def test_every_shipped_backend_config_instantiates(monkeypatch):
    """The conf/vlm and conf/llm files build without network, keys or weights (all lazy)."""
    from pathlib import Path

    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    conf = Path(__file__).resolve().parents[2] / "conf"
    names = ["vlm/gpt41mini", "vlm/gpt41", "vlm/vllm", "vlm/ollama_qwen", "vlm/ollama_qwen3vl", "vlm/qwen",
             "vlm/scripted", "llm/gpt41", "llm/ollama_deepseek"]
    cfgs = {n: OmegaConf.load(conf / f"{n}.yaml") for n in names}
    for c in cfgs.values():
        assert "api_key" not in c  # only the variable's name is ever configured
    models = build_models(cfgs)
    # as the planner GPT-4.1 sends no sampling fields, as a VLM temperature only (the released code): two instances
    assert models["vlm/gpt41"] is not models["llm/gpt41"] and models["llm/gpt41"].sampling == ()
    assert models["vlm/ollama_qwen3vl"].model == "qwen3-vl:8b"
    assert isinstance(models["vlm/gpt41mini"], OpenAIChatModel) and models["vlm/gpt41mini"].model == "gpt-4.1-mini"
    assert models["vlm/gpt41mini"].api_key_env == "OPENAI_API_KEY"
    assert models["vlm/vllm"].base_url == "http://127.0.0.1:8000/v1" and models["vlm/vllm"].api_key_env is None
    assert models["vlm/vllm"].name.startswith("vllm:")
    assert models["vlm/ollama_qwen"].model == "qwen2.5vl:32b"
    assert models["llm/ollama_deepseek"].base_url == "http://127.0.0.1:11434/v1"
    q = models["vlm/qwen"]
    assert isinstance(q.inner, HFChatModel) and q.model_id == "Qwen/Qwen2.5-VL-7B-Instruct" and not q.loaded
