"""A prepared GPU check (issue 20): the local-model paths' speed and memory on one GPU, with random weights in the
real architectures, so nothing is downloaded. One command, under 8 minutes on one H100:

    python scripts/gpu_check.py                     # on a GPU machine (cuda:0)
    python scripts/gpu_check.py --json out.json     # the same, every number also in a JSON file
    python scripts/gpu_check.py --tiny --device cpu # the same code path with tiny configs (the CPU test runs this)

Without a GPU (and no ``--device``), it says so and exits 0 having measured nothing.

Cases, each through the package's own code path:

1. **hf VLM**: Qwen2.5-VL-7B's architecture (``Qwen2_5_VLConfig`` with the 7B sizes: 28 decoder layers of 3584,
   GQA 28/4, vocabulary 152,064, the 32-block 1280-wide vision tower) in bf16, random weights, driven through
   ``tea.vlm.hf.HFChatModel`` (prepare / collate / generate / decode) by 16 threads: unbatched (every request its
   own ``generate``) and through the dynamic-batching scheduler (``tea.vlm.scheduler.ScheduledChatModel``) with
   batch 8 and 16: requests/s, and whether every reply is identical under greedy decoding. The tokenizer is a
   byte-level one of the real vocabulary size whose every id decodes to its own text, so equal replies mean equal
   tokens (prompts are one token per byte, so about 2x as many text tokens as Qwen's own tokenizer gives; the image
   tokens, most of a prompt, are the real count for a 640x360 frame).
2. **SAM 2.1 mask generation**: hiera-large (``tea.finetune.app.save_random_arch_sam2``: the real 1024 px
   architecture, random weights) through ``tea.segment.sam2.Sam2Segmenter`` with the shipped defaults (32 x 32 point
   grid), bf16 on a GPU: frames/s on 640x360 frames. Random weights give few masks past the quality filters, so the
   post-processing share is smaller than with real weights (the masks per frame are shown).
3. **Segmenter fine-tuning**: the same model through ``tea.finetune`` (``Sam2FinetuneModule`` + ``Trainer``), frozen
   encoder with its embeddings cached (``cache_embeddings=true``, the default) vs the encoder run every step,
   bf16 mixed precision vs fp32: training images/s after warm-up steps (caching time shown apart).

Peak GPU memory (``torch.cuda.max_memory_allocated``) is measured per row. Prints one table, then one
machine-readable last line: ``gpu_check key=value ...``. A case that fails is reported in the table and makes the
exit status 1; the other cases still run.
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import sys
import tempfile
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")
HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(1, str(HERE))  # bench_hf: the request set and the threaded driver

import numpy as np  # noqa: E402

# Qwen2.5-VL-7B-Instruct's config.json (text and vision sizes); the token ids come from our tokenizer.
QWEN_7B_TEXT = dict(hidden_size=3584, intermediate_size=18944, num_hidden_layers=28, num_attention_heads=28,
                    num_key_value_heads=4, vocab_size=152064, max_position_embeddings=128000, rms_norm_eps=1e-6,
                    tie_word_embeddings=False, rope_parameters={"rope_type": "default", "rope_theta": 1000000.0,
                                                                "mrope_section": [16, 24, 24]})
QWEN_7B_VISION = dict(depth=32, hidden_size=1280, intermediate_size=3420, num_heads=16, out_hidden_size=3584,
                      patch_size=14, spatial_merge_size=2, temporal_patch_size=2, window_size=112,
                      fullatt_block_indexes=[7, 15, 23, 31], tokens_per_second=2)
QWEN_7B_REGULAR_TOKENS = 151643  # the real tokenizer's ids before its special tokens
# The tiny sizes (tea.vlm.standins.tiny's model): the same code, seconds on a CPU.
QWEN_TINY_TEXT = dict(hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=2,
                      num_key_value_heads=1, vocab_size=600, max_position_embeddings=2048,
                      rope_parameters={"rope_type": "default", "rope_theta": 10000.0, "mrope_section": [2, 3, 3]})
QWEN_TINY_VISION = dict(depth=2, hidden_size=32, intermediate_size=64, num_heads=2, out_hidden_size=32,
                        fullatt_block_indexes=[1], window_size=56)
QWEN_TINY_REGULAR_TOKENS = 512
BATCH_SIZES = (8, 16)


@dataclass
class Row:
    case: str
    setting: str
    value: float | None = None
    unit: str = ""
    peak_gib: float | None = None
    note: str = ""
    key: str = ""  # name in the last line
    extra: dict = field(default_factory=dict)


# --------------------------------------------------------------------------- device helpers


def _sync(device: str) -> None:
    import torch

    if device.startswith("cuda"):
        torch.cuda.synchronize()


def _reset_peak(device: str) -> None:
    import torch

    if device.startswith("cuda"):
        gc.collect()  # the previous setting's tensors, before the peak is measured afresh
        torch.cuda.empty_cache()
        torch.cuda.reset_peak_memory_stats()


def _peak_gib(device: str) -> float | None:
    import torch

    if not device.startswith("cuda"):
        return None
    return torch.cuda.max_memory_allocated() / 2**30


# --------------------------------------------------------------------------- 1. hf VLM


def qwen_tokenizer(n_regular: int):
    """A byte-level BPE tokenizer with ``n_regular`` ids before Qwen's special tokens: the 256 byte symbols (all a
    prompt is encoded into: no merges), then filler tokens ``t<id>`` so that every id decodes to its own text."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers
    from transformers import PreTrainedTokenizerFast

    from tea.vlm.standins.tiny import SPECIAL

    alphabet = sorted(pre_tokenizers.ByteLevel.alphabet())
    vocab = {ch: i for i, ch in enumerate(alphabet)}
    for i in range(len(vocab), n_regular):
        vocab[f"t{i}"] = i
    for s in SPECIAL:
        vocab[s] = len(vocab)
    tok = Tokenizer(models.BPE(vocab=vocab, merges=[]))
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    tok.add_special_tokens(SPECIAL)
    return PreTrainedTokenizerFast(tokenizer_object=tok, eos_token="<|im_end|>", pad_token="<|endoftext|>",
                                   additional_special_tokens=SPECIAL[1:])


def qwen_processor(tokenizer, tiny: bool):
    from transformers import Qwen2_5_VLProcessor, Qwen2VLImageProcessor
    from transformers.models.qwen2_vl.video_processing_qwen2_vl import Qwen2VLVideoProcessor

    from tea.vlm.standins.tiny import LARGE, SMALL, TEMPLATE

    image = Qwen2VLImageProcessor(min_pixels=SMALL, max_pixels=LARGE) if tiny else Qwen2VLImageProcessor()
    return Qwen2_5_VLProcessor(image_processor=image, tokenizer=tokenizer, video_processor=Qwen2VLVideoProcessor(),
                               chat_template=TEMPLATE)


def random_qwen(tokenizer, tiny: bool, device: str, dtype: str, seed: int = 0):
    """Qwen2.5-VL with random weights, made directly on ``device`` (no 16 GB written to disk and read back)."""
    import torch
    from transformers import Qwen2_5_VLConfig, Qwen2_5_VLForConditionalGeneration

    ids = {s: tokenizer.convert_tokens_to_ids(s) for s in
           ("<|endoftext|>", "<|im_end|>", "<|image_pad|>", "<|video_pad|>", "<|vision_start|>", "<|vision_end|>")}
    text = dict(QWEN_TINY_TEXT if tiny else QWEN_7B_TEXT)
    if len(tokenizer) > text["vocab_size"]:
        raise ValueError(f"tokenizer has {len(tokenizer)} ids, the model's vocabulary {text['vocab_size']}")
    text.update(bos_token_id=ids["<|endoftext|>"], eos_token_id=ids["<|im_end|>"], pad_token_id=ids["<|endoftext|>"])
    config = Qwen2_5_VLConfig(
        text_config=text, vision_config=dict(QWEN_TINY_VISION if tiny else QWEN_7B_VISION),
        image_token_id=ids["<|image_pad|>"], video_token_id=ids["<|video_pad|>"],
        vision_start_token_id=ids["<|vision_start|>"], vision_end_token_id=ids["<|vision_end|>"],
    )
    torch.manual_seed(seed)
    with torch.device(device):
        model = Qwen2_5_VLForConditionalGeneration._from_config(config, dtype=getattr(torch, dtype),
                                                                attn_implementation="sdpa")
    model.eval()
    model.generation_config.eos_token_id = ids["<|im_end|>"]
    model.generation_config.pad_token_id = ids["<|endoftext|>"]
    return model


def hf_chat_model(processor, model, device: str, dtype: str, tiny: bool):
    """A ``tea.vlm.hf.HFChatModel`` holding the random model, set up as its ``load()`` sets up a loaded one (left
    padding; ``load()`` is then a no-op): every request goes through the backend's own prepare / collate /
    generate / decode."""
    from tea.vlm.hf import HFChatModel
    from tea.vlm.standins.tiny import LARGE, SMALL

    hf = HFChatModel("gpu-check/Qwen2.5-VL-7B-random", checkpoints_dir=None, dtype=dtype, device_map=device,
                     batch_size=max(BATCH_SIZES), min_pixels=SMALL if tiny else None,
                     max_pixels=LARGE if tiny else None)
    tok = processor.tokenizer
    tok.padding_side = "left"
    tok("warm up")
    hf.processor, hf.hf_model, hf.source = processor, model, "random"
    return hf


def case_hf(a, device: str) -> list[Row]:
    from bench_hf import drive, requests

    from tea.core.batching import InFlight
    from tea.vlm.scheduler import ScheduledChatModel

    dtype = "bfloat16" if device.startswith("cuda") else "float32"
    _reset_peak(device)
    t0 = time.perf_counter()
    tok = qwen_tokenizer(QWEN_TINY_REGULAR_TOKENS if a.tiny else QWEN_7B_REGULAR_TOKENS)
    processor = qwen_processor(tok, a.tiny)
    model = random_qwen(tok, a.tiny, device, dtype)
    hf = hf_chat_model(processor, model, device, dtype, a.tiny)
    n_params = sum(p.numel() for p in model.parameters())
    reqs = requests(a.requests, a.max_tokens)
    first = hf.chat(*reqs[0])  # warm-up: first-call costs out of the timing
    _sync(device)
    setup_s = time.perf_counter() - t0
    arch = "tiny Qwen2.5-VL" if a.tiny else "Qwen2.5-VL-7B arch"
    note = (f"{n_params / 1e9:.2f} B params {dtype}, {a.requests} req x {a.max_tokens} tokens greedy, "
            f"{first.prompt_tokens} prompt tokens, {a.threads} threads")
    print(f"hf: {arch} ready in {setup_s:.1f}s ({note})", flush=True)

    rows, texts = [], {}
    _reset_peak(device)
    g0 = hf.stats["generate_calls"]
    wall, texts["unbatched"] = drive(hf.chat, reqs, a.threads)
    rows.append(Row("hf VLM", "unbatched", a.requests / wall, "req/s", _peak_gib(device),
                    f"{hf.stats['generate_calls'] - g0} generate calls; {note}", "hf_unbatched_rps"))
    print(f"hf unbatched: {a.requests / wall:.2f} req/s", flush=True)
    for b in BATCH_SIZES:
        _reset_peak(device)
        inflight = InFlight()
        sched = ScheduledChatModel(hf, batch_size=b, max_wait_ms=a.max_wait_ms, expected=inflight)
        g0 = hf.stats["generate_calls"]
        try:
            wall, texts[f"batch{b}"] = drive(sched.chat, reqs, a.threads, inflight)
            st = sched.scheduler.stats
        finally:
            sched.close()
        rows.append(Row("hf VLM", f"batched {b}", a.requests / wall, "req/s", _peak_gib(device),
                        f"{hf.stats['generate_calls'] - g0} generate calls, mean batch {st.mean_batch:.1f}",
                        f"hf_batch{b}_rps"))
        print(f"hf batched {b}: {a.requests / wall:.2f} req/s", flush=True)
    base = texts["unbatched"]
    differ = {k: sum(x != y for x, y in zip(base, v)) for k, v in texts.items() if k != "unbatched"}
    same = not any(differ.values())
    rows.append(Row("hf VLM", "identical replies", float(same), "bool", None,
                    "all equal" if same else ", ".join(f"{k}: {n} of {a.requests} differ" for k, n in differ.items()),
                    "hf_identical", {"differ": differ}))
    for r in rows[1:-1]:
        r.extra["speedup"] = r.value / rows[0].value
        r.note += f"; {r.extra['speedup']:.2f}x unbatched"
    del hf, model
    return rows


# --------------------------------------------------------------------------- 2. SAM 2.1 mask generation


def sam_folder(tmp: Path, tiny: bool) -> Path:
    if tiny:
        from tea.segment.sam2 import save_tiny_random_sam2

        return save_tiny_random_sam2(tmp / "tiny-random-sam2", image_size=256)
    from tea.finetune.app import save_random_arch_sam2

    return save_random_arch_sam2(tmp / "random-sam2.1-hiera-large", "large")


def frames(n: int, seed: int = 0) -> list[np.ndarray]:
    """640x360 BGR frames with some structure (coloured blocks on noise), so masks have edges to follow."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        img = rng.integers(0, 60, (360, 640, 3), dtype=np.uint8)
        for _ in range(6):
            y, x = rng.integers(0, 300), rng.integers(0, 580)
            img[y : y + rng.integers(20, 120), x : x + rng.integers(20, 200)] = rng.integers(60, 256, 3)
        out.append(img)
    return out


def case_sam(a, device: str, folder: Path) -> list[Row]:
    from tea.segment.sam2 import Sam2Segmenter

    dtype = "bfloat16" if device.startswith("cuda") else "float32"
    _reset_peak(device)
    seg = Sam2Segmenter(model=str(folder), checkpoints_dir=None, device=device, dtype=dtype,
                        points_per_side=4 if a.tiny else 32).load()
    imgs = frames(a.sam_frames + 1)
    seg.segment(imgs[0])  # warm-up
    _sync(device)
    t0 = time.perf_counter()
    counts = [len(seg.segment(im)) for im in imgs[1:]]
    _sync(device)
    wall = time.perf_counter() - t0
    seg.encoder_scheduler().close()  # its worker thread holds the segmenter (and its weights) otherwise
    fps = len(counts) / wall
    print(f"sam2: {fps:.2f} frames/s", flush=True)
    grid = seg.points_per_side
    row = Row("SAM 2.1 masks", f"{'tiny' if a.tiny else 'hiera-large'} {dtype}", fps, "frames/s", _peak_gib(device),
              f"{grid}x{grid} points, {len(counts)} frames 640x360, {np.mean(counts):.1f} masks/frame", "sam2_fps")
    del seg
    return [row]


# --------------------------------------------------------------------------- 3. segmenter fine-tuning


def training_samples(n: int, seed: int = 0):
    """Frames with four rectangular GT instances each (the fine-tuning data type, ``tea.finetune.data.Sample``)."""
    from tea.finetune.data import Sample

    rng = np.random.default_rng(seed)
    out = []
    for i, img in enumerate(frames(n, seed)):
        masks = np.zeros((4, 360, 640), bool)
        for m in masks:
            y, x = rng.integers(0, 280), rng.integers(0, 540)
            m[y : y + rng.integers(30, 80), x : x + rng.integers(30, 100)] = True
        out.append(Sample(image=img, masks=masks, classes=["object"] * 4, episode_id="gpu_check", frame=f"{i}.jpg"))
    return out


def _rate_after(history: list[dict], warm: int) -> float:
    """Training images/s from the end of step ``warm`` to the last step (the trainer logs the images seen and the
    cumulative rate at every step, so each row's time is images / rate)."""
    a, b = history[warm - 1], history[-1]
    ta, tb = a["images"] / a["images_per_s"], b["images"] / b["images_per_s"]
    return (b["images"] - a["images"]) / max(tb - ta, 1e-9)


def case_finetune(a, device: str, folder: Path) -> list[Row]:
    from accelerate.state import AcceleratorState

    from tea.finetune.module import Sam2FinetuneModule
    from tea.finetune.trainer import Trainer
    from tea.segment.sam2 import load_sam2

    samples = training_samples(a.ft_images)
    precisions = ("bf16", "no")
    rows = []
    for precision in precisions:
        for cached in (True, False):
            _reset_peak(device)
            # accelerate keeps one process-wide state whose precision cannot change: start each setting afresh
            AcceleratorState._reset_state(reset_partial_state=True)
            loaded = load_sam2(str(folder), None, device, "float32")  # fp32 weights; bf16 is the trainer's autocast
            module = Sam2FinetuneModule(loaded, cache_embeddings=cached,
                                        cache_dtype="bfloat16" if precision == "bf16" else "float32")
            trainer = Trainer(max_steps=a.ft_warmup + a.ft_steps, batch_size=a.ft_batch, precision=precision,
                              device=device, log_every=1)
            trainer.setup(module)
            t0 = time.perf_counter()
            items = module.build_items(samples, autocast=trainer.accelerator.autocast)
            _sync(device)
            cache_s = time.perf_counter() - t0
            history = trainer.fit(module, items)
            _sync(device)
            ips = _rate_after(history, a.ft_warmup)
            name = "fp32" if precision == "no" else precision
            enc = "cached encoder" if cached else "encoder every step"
            assert (items[0].embeddings is not None) == cached
            rows.append(Row("SAM fine-tuning", f"{enc}, {name}", ips, "images/s", _peak_gib(device),
                            f"{a.ft_steps} steps x {a.ft_batch} after {a.ft_warmup} warm-up"
                            + (f"; caching {len(items)} views took {cache_s:.1f}s" if cached else ""),
                            f"ft_{'cached' if cached else 'uncached'}_{name}_ips", {"cache_s": cache_s}))
            print(f"fine-tuning, {enc}, {name}: {ips:.2f} images/s", flush=True)
            del module, trainer, loaded, items
    return rows


# --------------------------------------------------------------------------- the report


def table(rows: list[Row]) -> str:
    head = ("case", "setting", "value", "unit", "peak GPU GiB", "notes")
    body = [(r.case, r.setting, "FAILED" if r.value is None else f"{r.value:.3g}" if r.unit != "bool" else
             str(bool(r.value)).lower(), r.unit, "-" if r.peak_gib is None else f"{r.peak_gib:.2f}", r.note)
            for r in rows]
    widths = [max(len(x[i]) for x in [head, *body]) for i in range(len(head) - 1)]
    line = lambda cells: " | ".join(c.ljust(w) for c, w in zip(cells, widths)) + " | " + cells[-1]  # noqa: E731
    return "\n".join([line(head), "-+-".join("-" * w for w in widths) + "-+-" + "-" * 5, *map(line, body)])


def last_line(rows: list[Row], device: str, wall: float, failed: list[str]) -> str:
    kv = {"device": device, "ok": str(not failed).lower(), "wall_s": f"{wall:.1f}"}
    for r in rows:
        if not r.key:
            continue
        kv[r.key] = "none" if r.value is None else str(bool(r.value)).lower() if r.unit == "bool" else f"{r.value:.4g}"
        if r.peak_gib is not None:
            kv[r.key.rsplit("_", 1)[0] + "_peak_gib"] = f"{r.peak_gib:.2f}"
    if failed:
        kv["failed"] = ",".join(failed)
    return "gpu_check " + " ".join(f"{k}={v}" for k, v in kv.items())


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default=None, help="cuda | cuda:N | cpu (default: cuda:0 when there is a GPU)")
    ap.add_argument("--tiny", action="store_true", help="tiny configs (seconds on a CPU): the code path, not a speed")
    ap.add_argument("--cases", default="hf,sam,finetune", help="comma-separated subset of hf,sam,finetune")
    ap.add_argument("--requests", type=int, default=None, help="hf requests per setting (default 32; tiny 8)")
    ap.add_argument("--max-tokens", type=int, default=None, help="hf tokens per reply (default 32; tiny 4)")
    ap.add_argument("--threads", type=int, default=16, help="hf callers in flight")
    ap.add_argument("--max-wait-ms", type=float, default=50.0)
    ap.add_argument("--sam-frames", type=int, default=None, help="timed frames (default 8; tiny 1)")
    ap.add_argument("--ft-images", type=int, default=None, help="training frames (default 16; tiny 1)")
    ap.add_argument("--ft-batch", type=int, default=None, help="images per step (default 4; tiny 1)")
    ap.add_argument("--ft-steps", type=int, default=None, help="timed steps (default 8; tiny 1)")
    ap.add_argument("--ft-warmup", type=int, default=None, help="steps before timing (default 2; tiny 1)")
    ap.add_argument("--json", type=Path, default=None, help="also write every row to this JSON file")
    return ap


def main(argv=None) -> int:
    a = build_parser().parse_args(argv)
    defaults = dict(requests=(8, 32), max_tokens=(4, 32), sam_frames=(1, 8), ft_images=(1, 16), ft_batch=(1, 4),
                    ft_steps=(1, 8), ft_warmup=(1, 2))
    for k, (tiny, full) in defaults.items():
        if getattr(a, k) is None:
            setattr(a, k, tiny if a.tiny else full)
    cases = [c.strip() for c in a.cases.split(",") if c.strip()]
    unknown = sorted(set(cases) - {"hf", "sam", "finetune"})
    if unknown:
        print(f"gpu_check: unknown case(s) {', '.join(unknown)} (expected hf, sam, finetune)", file=sys.stderr)
        return 2

    import torch

    device = a.device
    if device is None:
        if not torch.cuda.is_available():
            print("gpu_check: no GPU present (torch.cuda.is_available() is false): nothing measured. "
                  "On a GPU machine run `python scripts/gpu_check.py`; `--tiny --device cpu` checks the code path.")
            print("gpu_check device=none ok=true")
            return 0
        device = "cuda:0"
    if device.startswith("cuda") and not torch.cuda.is_available():
        print(f"gpu_check: --device {device} but no GPU present", file=sys.stderr)
        return 2
    name = torch.cuda.get_device_name(device) if device.startswith("cuda") else "cpu"
    print(f"gpu_check on {device} ({name}), torch {torch.__version__}, {'tiny configs' if a.tiny else 'real sizes'}",
          flush=True)

    t0 = time.perf_counter()
    rows: list[Row] = []
    failed: list[str] = []
    with tempfile.TemporaryDirectory(prefix="tea-gpu-check-") as tmp:
        folder = None

        def run(label, fn, *args):
            t = time.perf_counter()
            try:
                rows.extend(fn(a, device, *args))
                print(f"{label}: {time.perf_counter() - t:.1f}s", flush=True)
            except Exception as e:  # one case failing must not cost the others' numbers
                traceback.print_exc()
                failed.append(label)
                rows.append(Row(label, "failed", None, "", None, f"{type(e).__name__}: {e}"[:200]))
            finally:
                gc.collect()
                if device.startswith("cuda"):
                    torch.cuda.empty_cache()

        if "hf" in cases:
            run("hf", case_hf)
        if "sam" in cases or "finetune" in cases:
            t = time.perf_counter()
            folder = sam_folder(Path(tmp), a.tiny)
            print(f"random SAM 2.1 written in {time.perf_counter() - t:.1f}s", flush=True)
        if "sam" in cases:
            run("sam", case_sam, folder)
        if "finetune" in cases:
            run("finetune", case_finetune, folder)
    wall = time.perf_counter() - t0
    print()
    print(table(rows))
    if a.json is not None:
        a.json.write_text(json.dumps({"device": device, "name": name, "tiny": a.tiny, "wall_s": wall, "failed": failed,
                                      "rows": [r.__dict__ for r in rows]}, indent=2, default=str) + "\n")
    print(last_line(rows, device, wall, failed))
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
