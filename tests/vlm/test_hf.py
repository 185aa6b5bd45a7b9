"""The real transformers path, offline: a tiny random Qwen2.5-VL saved as checkpoints/<name> and loaded back."""

import os

import numpy as np
import pytest

from tea.vlm.base import ChatRequest, GenerationConfig, Message
from tea.vlm.hf import HFChatModel, MissingWeightsError, checkpoint_name
from tea.vlm.standins.tiny import LARGE, MODEL_ID, NAME, SMALL, save_tiny_random_qwen

pytestmark = pytest.mark.slow


def _build_tiny(folder):
    save_tiny_random_qwen(folder)


@pytest.fixture(scope="module")
def ckpt_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("checkpoints")
    _build_tiny(root / NAME)
    return root


@pytest.fixture(autouse=True)
def offline(monkeypatch):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")


@pytest.fixture(scope="module")
def model(ckpt_root):
    return HFChatModel(MODEL_ID, checkpoints_dir=ckpt_root, dtype="float32", device_map="cpu",
                       attn_implementation="sdpa", batch_size=8, min_pixels=SMALL, max_pixels=LARGE)


def _frame(seed=0):
    return np.random.default_rng(seed).integers(0, 256, (360, 640, 3), dtype=np.uint8)


def _msgs(text="Which action?", n_images=1):
    return [Message.text("system", "You are an agricultural robot."),
            Message("user", [*(_frame(i) for i in range(n_images)), text])]


def test_lazy_load_and_chat_with_image(ckpt_root):
    assert checkpoint_name(MODEL_ID) == NAME
    model = HFChatModel(MODEL_ID, checkpoints_dir=ckpt_root, dtype="float32", device_map="cpu",
                        min_pixels=SMALL, max_pixels=LARGE)
    assert not model.loaded  # constructing is cheap; weights load on first call
    r = model.chat(_msgs(), GenerationConfig(max_tokens=6))
    assert model.loaded and model.source == "checkpoints"
    assert isinstance(r.text, str) and 1 <= r.completion_tokens <= 6
    assert r.prompt_tokens > 10 and r.latency_s > 0 and r.model == MODEL_ID
    assert model.name == f"hf:{MODEL_ID}"
    again = model.chat(_msgs(), GenerationConfig(max_tokens=6))
    assert again.text == r.text  # greedy at the paper's temperature 1e-4


def test_chat_batch_one_generate_call_left_padded(model):
    model.load()
    alone = model.chat(_msgs("short"), GenerationConfig(max_tokens=4))
    before = model.stats["generate_calls"]
    reqs = [
        ChatRequest(_msgs("short"), GenerationConfig(max_tokens=4)),
        ChatRequest([Message.text("user", "a longer question without any image at all, several words")],
                    GenerationConfig(max_tokens=4)),
        ChatRequest(_msgs("two frames", n_images=2), GenerationConfig(max_tokens=4)),
    ]
    out = model.chat_batch(reqs)
    assert model.stats["generate_calls"] == before + 1  # one generate() for the whole batch
    assert len(out) == 3 and all(isinstance(r.text, str) for r in out)
    assert out[0].prompt_tokens == alone.prompt_tokens  # padding is not counted as prompt
    assert out[2].prompt_tokens > out[0].prompt_tokens  # the second image added its visual tokens
    assert model.processor.tokenizer.padding_side == "left"
    # Different settings cannot share one generate(): grouped, and batch_size chunks each group.
    mixed = [ChatRequest(_msgs(), GenerationConfig(max_tokens=3)), ChatRequest(_msgs(), GenerationConfig(max_tokens=5))]
    before = model.stats["generate_calls"]
    model.chat_batch(mixed)
    assert model.stats["generate_calls"] == before + 2


def test_sampling_path_runs(model):
    r = model.chat(_msgs(), GenerationConfig(temperature=0.9, top_p=0.9, seed=1, max_tokens=4))
    assert isinstance(r.text, str) and r.completion_tokens >= 1


def test_pixel_bounds_change_visual_tokens(ckpt_root, model):
    small = HFChatModel(MODEL_ID, checkpoints_dir=ckpt_root, dtype="float32", device_map="cpu",
                        min_pixels=SMALL, max_pixels=SMALL)
    a = small.chat(_msgs(), GenerationConfig(max_tokens=2))
    b = model.chat(_msgs(), GenerationConfig(max_tokens=2))
    assert a.prompt_tokens < b.prompt_tokens


def test_weight_resolution_order(ckpt_root, tmp_path, monkeypatch):
    import huggingface_hub

    # A local folder given as the model is used as is.
    assert HFChatModel(str(ckpt_root / NAME)).resolve_weights() == ("path", str(ckpt_root / NAME))
    # A relative checkpoints_dir is looked up from the working directory (then the repo root).
    monkeypatch.chdir(ckpt_root.parent)
    m = HFChatModel(MODEL_ID, checkpoints_dir=ckpt_root.name)
    assert m.resolve_weights()[0] == "checkpoints"
    # checkpoints/<name> wins over the HF cache; the cache comes next; the hub is skipped offline.
    fake_cfg = tmp_path / "config.json"
    fake_cfg.write_text("{}")
    monkeypatch.setattr(huggingface_hub, "try_to_load_from_cache", lambda repo, fn, **kw: str(fake_cfg))
    assert m.resolve_weights()[0] == "checkpoints"
    assert HFChatModel(MODEL_ID, checkpoints_dir=tmp_path / "empty").resolve_weights() == ("cache", MODEL_ID)
    monkeypatch.setattr(huggingface_hub, "try_to_load_from_cache", lambda repo, fn, **kw: None)
    monkeypatch.setenv("HF_HUB_OFFLINE", "0")
    monkeypatch.setattr(huggingface_hub.constants, "HF_HUB_OFFLINE", False)
    # the hub only when downloads are allowed (the same rule as SAM 2): no silent minutes of hub retries
    assert HFChatModel(MODEL_ID, checkpoints_dir=tmp_path / "empty", allow_download=True).resolve_weights() == ("hub", MODEL_ID)
    with pytest.raises(MissingWeightsError, match="allow_download"):
        HFChatModel(MODEL_ID, checkpoints_dir=tmp_path / "empty").resolve_weights()


def test_missing_weights_say_where_to_put_them(tmp_path):
    m = HFChatModel("nobody/NoSuchModel-tea-test", checkpoints_dir=tmp_path)
    with pytest.raises(MissingWeightsError) as info:
        m.chat(_msgs())
    msg = str(info.value)
    assert str(tmp_path / "NoSuchModel-tea-test") in msg and "HF_HUB_OFFLINE" in msg
    assert isinstance(info.value, FileNotFoundError) and not m.loaded
    assert os.environ["HF_HUB_OFFLINE"] == "1"


def test_bgr_arrays_become_rgb_images():
    bgr = np.zeros((2, 3, 3), np.uint8)
    bgr[..., 0] = 255  # pure blue in OpenCV's BGR order
    conv, images = HFChatModel._conversation([Message("user", ["look", bgr])])
    assert conv == [{"role": "user", "content": [{"type": "text", "text": "look"}, {"type": "image"}]}]
    assert images[0].mode == "RGB" and images[0].size == (3, 2) and images[0].getpixel((0, 0)) == (0, 0, 255)


# --------------------------------------------------------------------------- dynamic batching


def _mixed_requests(max_tokens=10):
    g = GenerationConfig(max_tokens=max_tokens)
    return [
        ChatRequest(_msgs("short"), g),
        ChatRequest([Message.text("user", "a longer question without any image at all, several words")], g),
        ChatRequest(_msgs("two frames", n_images=2), g),
        ChatRequest(_msgs("Subtask NO.1 changes from pending to doing. [FORWARD] or [STOP]?"), g),
    ]


def test_collate_equals_the_processor_batch(model):
    """Preprocessing per request (in the callers' threads) then padding gives the processor's own batch."""
    import torch

    reqs = _mixed_requests()
    batch = model.collate([model.prepare(r) for r in reqs])
    texts, images = [], []
    for r in reqs:
        conv, imgs = model._conversation(r.messages)
        texts.append(model.processor.apply_chat_template(conv, tokenize=False, add_generation_prompt=True))
        images += imgs
    ref = model.processor(text=texts, images=images, padding=True, return_tensors="pt", **model._image_kwargs())
    assert sorted(batch) == sorted(ref.keys())
    for k in ref:
        assert torch.equal(batch[k], ref[k]), k
    assert (batch["attention_mask"][:, 0] == 0).any()  # some rows are padded, on the left


def test_greedy_batched_equals_one_by_one_through_the_scheduler(ckpt_root):
    """The must-show: the same requests, one by one vs from 4 threads through the scheduler in batches."""
    from concurrent.futures import ThreadPoolExecutor

    from tea.vlm.scheduler import ScheduledChatModel

    m = HFChatModel(MODEL_ID, checkpoints_dir=ckpt_root, dtype="float32", device_map="cpu", batch_size=4,
                    min_pixels=SMALL, max_pixels=LARGE)
    reqs = _mixed_requests(max_tokens=12)
    alone = [m.chat(r.messages, r.gen) for r in reqs]
    assert m.stats["generate_calls"] == len(reqs)
    sched = ScheduledChatModel(m, max_wait_ms=2000, expected=lambda: len(reqs))
    with ThreadPoolExecutor(len(reqs)) as pool:
        batched = list(pool.map(lambda r: sched.chat(r.messages, r.gen), reqs))
    assert sched.scheduler.stats.batches == 1 and sched.scheduler.stats.sizes == {4: 1}
    assert m.stats["generate_calls"] == len(reqs) + 1
    assert [r.text for r in batched] == [r.text for r in alone]
    assert [r.completion_tokens for r in batched] == [r.completion_tokens for r in alone]
    assert [r.prompt_tokens for r in batched] == [r.prompt_tokens for r in alone]
    assert len({r.text for r in alone}) > 1  # the requests really differ, so a mix-up would show
    sched.close()


def test_registry_puts_one_scheduler_in_front_of_hf(ckpt_root, tmp_path):
    from tea.vlm.registry import build_models
    from tea.vlm.scheduler import ScheduledChatModel

    cfg = {"_target_": "tea.vlm.hf.HFChatModel", "model": MODEL_ID, "checkpoints_dir": str(ckpt_root),
           "dtype": "float32", "device_map": "cpu", "min_pixels": SMALL, "max_pixels": LARGE}
    models = build_models({"decider": cfg, "classifier": dict(cfg), "planner": {**cfg, "batching": False}},
                          cache_dir=tmp_path)
    d = models["decider"]
    assert models["classifier"] is d and isinstance(d.inner, ScheduledChatModel)
    assert isinstance(d.inner.inner, HFChatModel) and not d.loaded  # attributes reach the backend
    assert models["planner"].inner is d.inner.inner  # one backend instance; the planner's calls skip the queue
    r = d.chat(_msgs(), GenerationConfig(max_tokens=3))
    assert d.chat(_msgs(), GenerationConfig(max_tokens=3)).cached  # cached replies never reach the scheduler
    assert d.inner.scheduler.stats.items == 1 and r.completion_tokens >= 1
