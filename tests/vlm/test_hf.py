"""The real transformers path, offline: a tiny random Qwen2.5-VL saved as checkpoints/<name> and loaded back."""

import os

import numpy as np
import pytest

from tea.vlm.base import ChatRequest, GenerationConfig, Message
from tea.vlm.hf import HFChatModel, MissingWeightsError, checkpoint_name

pytestmark = pytest.mark.slow

NAME = "Qwen2.5-VL-tiny-test"
MODEL_ID = f"tea-test/{NAME}"
SPECIAL = ["<|endoftext|>", "<|im_start|>", "<|im_end|>", "<|vision_start|>", "<|vision_end|>",
           "<|image_pad|>", "<|video_pad|>"]
# A Qwen-style template of our own: ChatML turns; an image part becomes the vision placeholder the processor expands.
TEMPLATE = (
    "{% for m in messages %}<|im_start|>{{ m['role'] }}\n"
    "{% if m['content'] is string %}{{ m['content'] }}{% else %}{% for p in m['content'] %}"
    "{% if p['type'] == 'image' %}<|vision_start|><|image_pad|><|vision_end|>"
    "{% elif p['type'] == 'text' %}{{ p['text'] }}{% endif %}{% endfor %}{% endif %}<|im_end|>\n{% endfor %}"
    "{% if add_generation_prompt %}<|im_start|>assistant\n{% endif %}"
)
SMALL = 28 * 28 * 4  # pixel bounds: a 640x360 frame becomes a handful of patches
LARGE = 28 * 28 * 16


def _build_tiny(folder):
    import torch
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
    from transformers import (PreTrainedTokenizerFast, Qwen2_5_VLConfig, Qwen2_5_VLForConditionalGeneration,
                              Qwen2_5_VLProcessor, Qwen2VLImageProcessor)
    from transformers.models.qwen2_vl.video_processing_qwen2_vl import Qwen2VLVideoProcessor

    tok = Tokenizer(models.BPE())
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    corpus = ["You are an agricultural robot. Subtask NO.1 changes from pending to doing. [FORWARD] [STOP]",
              "<thought> the path is clear </thought> <action>[LEFT ROTATE]</action> traversable segments 1, 2"]
    trainer = trainers.BpeTrainer(vocab_size=300, special_tokens=SPECIAL,
                                  initial_alphabet=pre_tokenizers.ByteLevel.alphabet())
    tok.train_from_iterator(corpus * 10, trainer)
    ids = {s: tok.token_to_id(s) for s in SPECIAL}
    fast = PreTrainedTokenizerFast(tokenizer_object=tok, eos_token="<|im_end|>", pad_token="<|endoftext|>",
                                   additional_special_tokens=SPECIAL[1:])
    processor = Qwen2_5_VLProcessor(
        image_processor=Qwen2VLImageProcessor(min_pixels=SMALL, max_pixels=LARGE),
        tokenizer=fast,
        video_processor=Qwen2VLVideoProcessor(),
        chat_template=TEMPLATE,
    )
    config = Qwen2_5_VLConfig(
        text_config=dict(
            vocab_size=tok.get_vocab_size(), hidden_size=32, intermediate_size=64, num_hidden_layers=2,
            num_attention_heads=2, num_key_value_heads=1, max_position_embeddings=2048,
            rope_parameters={"rope_type": "default", "rope_theta": 10000.0, "mrope_section": [2, 3, 3]},
            bos_token_id=ids["<|endoftext|>"], eos_token_id=ids["<|im_end|>"], pad_token_id=ids["<|endoftext|>"],
        ),
        vision_config=dict(depth=2, hidden_size=32, intermediate_size=64, num_heads=2, out_hidden_size=32,
                           fullatt_block_indexes=[1], window_size=56),
        image_token_id=ids["<|image_pad|>"], video_token_id=ids["<|video_pad|>"],
        vision_start_token_id=ids["<|vision_start|>"], vision_end_token_id=ids["<|vision_end|>"],
    )
    torch.manual_seed(0)
    model = Qwen2_5_VLForConditionalGeneration(config)
    model.generation_config.eos_token_id = ids["<|im_end|>"]
    model.generation_config.pad_token_id = ids["<|endoftext|>"]
    model.save_pretrained(folder)
    processor.save_pretrained(folder)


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
