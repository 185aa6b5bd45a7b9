"""A tiny random Qwen2.5-VL for tests and benchmarks: the real transformers path, offline, in seconds.

Shared by tests/vlm/test_hf.py and scripts/bench_hf.py. Needs ``tokenizers`` (installed with transformers).
"""

from __future__ import annotations

import os
from pathlib import Path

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


def save_tiny_random_qwen(folder: str | os.PathLike, hidden: int = 32, layers: int = 2, seed: int = 0) -> Path:
    """Write a tiny randomly initialised Qwen2.5-VL (model + processor, transformers format) to ``folder``.

    For tests and benchmarks only (its replies are noise): a 300-token byte-level BPE, ``layers`` decoder layers of
    width ``hidden``, a 2-block vision tower. Load it through the real path with
    ``HFChatModel(MODEL_ID, checkpoints_dir=<parent of folder>, min_pixels=SMALL, max_pixels=LARGE)`` when the
    folder is named ``NAME``.
    """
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
            vocab_size=tok.get_vocab_size(), hidden_size=hidden, intermediate_size=2 * hidden, num_hidden_layers=layers,
            num_attention_heads=2, num_key_value_heads=1, max_position_embeddings=2048,
            rope_parameters={"rope_type": "default", "rope_theta": 10000.0, "mrope_section": [2, 3, 3]},
            bos_token_id=ids["<|endoftext|>"], eos_token_id=ids["<|im_end|>"], pad_token_id=ids["<|endoftext|>"],
        ),
        vision_config=dict(depth=2, hidden_size=32, intermediate_size=64, num_heads=2, out_hidden_size=32,
                           fullatt_block_indexes=[1], window_size=56),
        image_token_id=ids["<|image_pad|>"], video_token_id=ids["<|video_pad|>"],
        vision_start_token_id=ids["<|vision_start|>"], vision_end_token_id=ids["<|vision_end|>"],
    )
    torch.manual_seed(seed)
    model = Qwen2_5_VLForConditionalGeneration(config)
    model.generation_config.eos_token_id = ids["<|im_end|>"]
    model.generation_config.pad_token_id = ids["<|endoftext|>"]
    folder = Path(folder)
    model.save_pretrained(folder)
    processor.save_pretrained(folder)
    return folder
