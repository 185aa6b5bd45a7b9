"""Local Hugging Face vision-language model through transformers (default Qwen2.5-VL-7B-Instruct).

Transport only: our messages -> the processor's chat template -> ``generate`` -> text. Weights are found in this
order: ``model`` itself if it is a local folder; ``<checkpoints_dir>/<name>`` (name = last component of the model
id); the Hugging Face cache; the hub only when ``allow_download=True`` (never with ``HF_HUB_OFFLINE=1``), the same
rule as SAM 2. Nothing heavy happens until the first call or ``load()``, so building a config is cheap.
"""

from __future__ import annotations

import copy
import hashlib
import json
import logging
import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np

from tea.core.errors import require_extra
from tea.core.params import NEUTRAL, NONNEG, ONE_UP, TORCH_DTYPES, UNKEYED, cache_key
from tea.vlm.base import BaseChatModel, ChatReply, ChatRequest, GenerationConfig, Message

log = logging.getLogger(__name__)

REPO_ROOT = Path(__file__).resolve().parents[2]
GREEDY_BELOW = 1e-3  # temperature at or below this decodes greedily (the paper's 1e-4 included)


class MissingWeightsError(FileNotFoundError):
    """The model's weights are in none of the places we look; the message says where to put them."""


def hub_offline() -> bool:
    # Read the variable directly too: huggingface_hub reads it once at import time.
    if os.environ.get("HF_HUB_OFFLINE", "").strip().lower() in ("1", "true", "yes", "on"):
        return True
    from huggingface_hub import constants  # an extra the constructor requires

    return bool(constants.HF_HUB_OFFLINE)


def checkpoint_name(model: str) -> str:
    """``Qwen/Qwen2.5-VL-7B-Instruct`` -> ``Qwen2.5-VL-7B-Instruct``."""
    return model.rstrip("/\\").replace("\\", "/").split("/")[-1]


def _torch_dtype(dtype: Any) -> Any:
    """A ``TORCH_DTYPES`` name (the config schema checks it) -> torch dtype; ``auto`` stays ``auto``."""
    if dtype is None or dtype == "auto":
        return "auto"
    import torch

    return getattr(torch, {"bf16": "bfloat16", "fp16": "float16", "fp32": "float32"}.get(dtype, dtype))


class HFChatModel(BaseChatModel):
    """A local image-text-to-text model (``AutoModelForImageTextToText`` + ``AutoProcessor``).

    Built through the registry, its ``chat()`` calls from all episodes in flight go through one dynamic-batching
    scheduler (``dynamic_batching``; see ``tea.vlm.scheduler``): prepared in each caller's thread, generated in
    left-padded batches of up to ``batch_size``. Greedy replies are the same batched or one by one (tested).

    Settings are documented in conf/vlm/qwen.yaml; beyond that: ``model`` is a hub id or a local folder; a relative
    ``checkpoints_dir`` is tried against the current directory, then the repository root; ``temperature`` and
    ``max_tokens`` are the defaults of a call without a ``GenerationConfig``; ``name`` (result label): ``hf:<model>``.
    """

    def __init__(
        self,
        model: str = "Qwen/Qwen2.5-VL-7B-Instruct",
        checkpoints_dir: Annotated[str | os.PathLike, UNKEYED] | None = "checkpoints",
        dtype: Literal[TORCH_DTYPES] = "auto",
        device_map: Annotated[str | dict[str, int | str], NEUTRAL] = "auto",  # "auto" or module -> device
        attn_implementation: Literal["sdpa", "flash_attention_2", "flash_attention_3", "eager"] | None = "sdpa",
        batch_size: Annotated[int, ONE_UP, UNKEYED] = 8,
        max_wait_ms: Annotated[float, NONNEG, UNKEYED] = 50.0,
        min_pixels: Annotated[int, ONE_UP] | None = None,
        max_pixels: Annotated[int, ONE_UP] | None = None,
        temperature: Annotated[float, NONNEG, UNKEYED] = 1e-4,
        max_tokens: Annotated[int, ONE_UP, UNKEYED] = 1024,
        trust_remote_code: bool = False,
        name: Annotated[str, UNKEYED] | None = None,
        allow_download: Annotated[bool, UNKEYED] = False,
        revision: str | None = None,
    ) -> None:
        require_extra(f"a local Hugging Face model ({model})", "hf", "torch", "transformers", "huggingface_hub")
        self.model_id = str(model)
        self.checkpoints_dir = None if checkpoints_dir is None else Path(checkpoints_dir)
        self.dtype = dtype
        self.device_map = device_map
        self.attn_implementation = attn_implementation
        self.batch_size = max(1, int(batch_size))
        self.min_pixels = min_pixels
        self.max_pixels = max_pixels
        self.default_gen = GenerationConfig(temperature=temperature, max_tokens=max_tokens)
        self.trust_remote_code = bool(trust_remote_code)
        self.allow_download = bool(allow_download)
        self.revision = revision
        self.name = name or f"hf:{self.model_id}"
        self.stats: dict[str, int] = {"calls": 0, "generate_calls": 0, "prompt_tokens": 0, "completion_tokens": 0}
        # Where the weights came from, once loaded: "path" | "checkpoints" | "cache" | "hub".
        self.source: str | None = None
        self.processor: Any = None
        self.hf_model: Any = None
        self.max_wait_ms = float(max_wait_ms)
        self._lock = threading.RLock()  # loading
        self._generate_lock = threading.Lock()  # generate(): one at a time on the model
        self._stats_lock = threading.Lock()

    dynamic_batching = True  # the registry puts a BatchScheduler in front (vlm.batching=false: off)

    def __repr__(self) -> str:
        return (f"HFChatModel(model={self.model_id!r}, dtype={self.dtype!r}, device_map={self.device_map!r}, "
                f"loaded={self.loaded})")

    @property
    def loaded(self) -> bool:
        return self.hf_model is not None

    # ------------------------------------------------------------------ weights

    def checkpoint_candidates(self) -> list[Path]:
        if self.checkpoints_dir is None:
            return []
        name = checkpoint_name(self.model_id)
        d = self.checkpoints_dir.expanduser()
        if d.is_absolute():
            return [d / name]
        return list(dict.fromkeys([Path.cwd() / d / name, REPO_ROOT / d / name]))

    def resolve_weights(self) -> tuple[str, str]:
        """-> (source, what to pass to ``from_pretrained``). Raises ``MissingWeightsError`` when nowhere."""
        local = Path(self.model_id).expanduser()
        if local.is_dir():
            return "path", str(local)
        candidates = self.checkpoint_candidates()
        for c in candidates:
            if (c / "config.json").is_file():
                return "checkpoints", str(c)
        try:
            from huggingface_hub import try_to_load_from_cache

            hit = try_to_load_from_cache(self.model_id, "config.json")
        except Exception:  # an id that is not a valid repo name, etc.
            hit = None
        if isinstance(hit, str) and os.path.isfile(hit):
            return "cache", self.model_id
        if hub_offline():
            raise MissingWeightsError(self._missing_message(candidates, "HF_HUB_OFFLINE=1, so the hub was not tried"))
        if not self.allow_download:
            raise MissingWeightsError(self._missing_message(
                candidates, "the hub was not tried (allow_download=false; set vlm.allow_download=true to fetch)"))
        return "hub", self.model_id

    def _missing_message(self, candidates: list[Path], why: str) -> str:
        where = candidates[0] if candidates else Path("checkpoints") / checkpoint_name(self.model_id)
        looked = ", ".join(str(c) for c in candidates) or "(no checkpoints_dir)"
        return (
            f"weights for {self.model_id!r} not found. Looked in: {looked}; the Hugging Face cache; {why}. "
            f"Put the model folder (config.json, *.safetensors, tokenizer and processor files) at {where}, "
            f"e.g. `hf download {self.model_id} --local-dir {where}`, or point checkpoints_dir "
            f"(env TEA_CHECKPOINTS) at the folder that holds {checkpoint_name(self.model_id)}/."
        )

    def load(self) -> "HFChatModel":
        """Load processor and model (idempotent, thread-safe)."""
        if self.hf_model is not None:  # the common case: no lock taken per request
            return self
        with self._lock:
            if self.hf_model is not None:
                return self
            source, src = self.resolve_weights()
            from transformers import AutoModelForImageTextToText, AutoProcessor

            common = {"local_files_only": source != "hub", "trust_remote_code": self.trust_remote_code}
            if self.revision is not None:
                common["revision"] = self.revision
            t0 = time.perf_counter()
            log.info("%s: loading from %s (%s)", self.name, src, source)
            try:
                processor = AutoProcessor.from_pretrained(src, **common)
                model_kw: dict[str, Any] = {"dtype": _torch_dtype(self.dtype)}
                if self.device_map is not None:
                    model_kw["device_map"] = self.device_map
                if self.attn_implementation:
                    model_kw["attn_implementation"] = self.attn_implementation
                model = AutoModelForImageTextToText.from_pretrained(src, **common, **model_kw)
            except OSError as exc:
                if source == "hub":
                    raise MissingWeightsError(
                        self._missing_message(self.checkpoint_candidates(), f"the hub failed ({exc})")
                    ) from exc
                raise
            model.eval()
            tok = processor.tokenizer
            tok.padding_side = "left"  # decoder-only batching: prompts end where generation starts
            if tok.pad_token_id is None:
                tok.pad_token = tok.eos_token
            tok("warm up")  # settle the fast tokenizer's padding state before threads share it
            self.processor, self.hf_model, self.source = processor, model, source
            log.info("%s: loaded in %.1fs", self.name, time.perf_counter() - t0)
        return self

    def identity(self) -> dict[str, Any]:
        """What manifest.json records: the checkpoint, where it was loaded from, and the SHA-256 of the chat
        template the processor applied (None before the model is loaded, or when it has none)."""
        template = None
        if self.processor is not None:
            template = getattr(self.processor, "chat_template", None) or getattr(
                getattr(self.processor, "tokenizer", None), "chat_template", None)
        if isinstance(template, dict):  # several named templates: hash them all, in key order
            template = json.dumps(template, sort_keys=True)
        return {"model": self.model_id, "revision": self.revision, "source": self.source,
                "chat_template_sha256": hashlib.sha256(template.encode()).hexdigest() if isinstance(template, str) else None}

    def cache_identity(self) -> str:
        """The reply-cache key part: every setting that changes what the model sees or answers, read from the
        constructor's annotations (``tea.core.params.CacheKey``)."""
        return json.dumps(cache_key(self, model=self.model_id, dtype=str(self.dtype)), sort_keys=True)

    # ------------------------------------------------------------------ generation

    @staticmethod
    def _conversation(messages: list[Message]) -> tuple[list[dict[str, Any]], list[Any]]:
        """Our messages -> chat-template conversation + images in order (BGR arrays -> RGB PIL)."""
        from PIL import Image

        conv: list[dict[str, Any]] = []
        images: list[Any] = []
        for m in messages:
            parts: list[dict[str, Any]] = []
            for p in m.content:
                if isinstance(p, str):
                    parts.append({"type": "text", "text": p})
                else:
                    p = getattr(p, "array", p)  # a tea.core.types.Frame: its pixels, decoded once
                    rgb = p[..., 2::-1] if p.ndim == 3 else p  # BGR (an alpha channel dropped) -> RGB; grayscale
                    images.append(Image.fromarray(np.ascontiguousarray(rgb)).convert("RGB"))
                    parts.append({"type": "image"})
            conv.append({"role": m.role, "content": parts})
        return conv, images

    def _image_kwargs(self) -> dict[str, Any]:
        if self.min_pixels is None and self.max_pixels is None:
            return {}
        size = getattr(self.processor.image_processor, "size", None) or {}
        get = size.get if isinstance(size, dict) else lambda k: getattr(size, k, None)
        return {
            "size": {
                "shortest_edge": self.min_pixels if self.min_pixels is not None else get("shortest_edge"),
                "longest_edge": self.max_pixels if self.max_pixels is not None else get("longest_edge"),
            }
        }

    def _generation_config(self, gen: GenerationConfig) -> Any:
        gc = copy.deepcopy(self.hf_model.generation_config)
        gc.max_new_tokens = int(gen.max_tokens)
        if gen.temperature <= GREEDY_BELOW:
            # Greedy: clear the checkpoint's sampling knobs so generate() does not warn or half-sample.
            gc.do_sample = False
            gc.temperature = gc.top_p = gc.top_k = None
        else:
            gc.do_sample = True
            gc.temperature = float(gen.temperature)
            if gen.top_p is not None:
                gc.top_p = float(gen.top_p)
        if gc.pad_token_id is None:
            gc.pad_token_id = self.processor.tokenizer.pad_token_id
        return gc

    def _eos_ids(self, gc: Any) -> set[int]:
        eos = gc.eos_token_id
        ids = set(eos if isinstance(eos, (list, tuple)) else ([] if eos is None else [eos]))
        if self.processor.tokenizer.eos_token_id is not None:
            ids.add(self.processor.tokenizer.eos_token_id)
        return {int(i) for i in ids}

    # A request in two halves (see tea.vlm.scheduler): ``prepare`` (template, tokens, image preprocessing) in the
    # caller's thread, no lock held; ``run_prepared`` pads prepared requests into one batch under the generate lock.

    def prepare(self, request: ChatRequest) -> "PreparedRequest":
        """Processor inputs (batch of one, on the CPU) for one request. Thread-safe; holds no lock."""
        self.load()
        conv, images = self._conversation(request.messages)
        text = self.processor.apply_chat_template(conv, tokenize=False, add_generation_prompt=True)
        inputs = self.processor(text=[text], images=images or None, return_tensors="pt", **self._image_kwargs())
        return PreparedRequest(request.gen or self.default_gen, dict(inputs))

    def collate(self, items: list["PreparedRequest"]) -> dict[str, Any]:
        """One left-padded batch from prepared requests: what the processor gives for the same texts and images
        with ``padding=True`` (tested), without preprocessing anything again."""
        return collate_left_padded([it.inputs for it in items], self.processor.tokenizer.pad_token_id)

    def run_prepared(self, items: list["PreparedRequest"]) -> list[ChatReply]:
        """One ``generate`` call for prepared requests sharing one generation config."""
        import torch

        if not items:
            return []
        gen = items[0].gen
        if any(it.gen != gen for it in items):
            raise ValueError("run_prepared: one batch must share one GenerationConfig")
        gc = self._generation_config(gen)
        batch = self.collate(items)
        with self._generate_lock:  # one model, one generate at a time; preprocessing stays outside
            t0 = time.perf_counter()
            inputs = {k: v.to(self.hf_model.device) for k, v in batch.items()}
            if gen.seed is not None and gc.do_sample:
                torch.manual_seed(int(gen.seed))
            with torch.inference_mode():
                out = self.hf_model.generate(**inputs, generation_config=gc)
            out = out.cpu()
            latency = time.perf_counter() - t0
        prompt_len = batch["input_ids"].shape[1]
        prompt_counts = batch["attention_mask"].sum(dim=1).tolist()
        eos_ids = self._eos_ids(gc)
        replies = []
        for row, n_prompt in zip(out[:, prompt_len:].tolist(), prompt_counts):
            n = next((j + 1 for j, t in enumerate(row) if t in eos_ids), len(row))  # the end token counts as generated
            text = self.processor.tokenizer.decode(row[:n], skip_special_tokens=True)
            # latency: the batch's wall time (every request in it waited that long)
            replies.append(ChatReply(text, int(n_prompt), n, latency, model=self.model_id))
        with self._stats_lock:
            self.stats["calls"] += len(items)
            self.stats["generate_calls"] += 1
            self.stats["prompt_tokens"] += sum(r.prompt_tokens for r in replies)
            self.stats["completion_tokens"] += sum(r.completion_tokens for r in replies)
        return replies

    def chat(self, messages: list[Message], gen: GenerationConfig | None = None) -> ChatReply:
        return self.chat_batch([ChatRequest(messages, gen or self.default_gen)])[0]

    def chat_batch(self, requests: list[ChatRequest]) -> list[ChatReply]:
        if not requests:
            return []
        self.load()
        out: list[ChatReply | None] = [None] * len(requests)
        # generate() takes one config, so group by settings; then chunk by batch_size.
        groups: dict[GenerationConfig, list[int]] = {}
        for i, r in enumerate(requests):
            groups.setdefault(r.gen or self.default_gen, []).append(i)
        for gen, idx in groups.items():
            for s in range(0, len(idx), self.batch_size):
                chunk = idx[s : s + self.batch_size]
                prepared = [self.prepare(ChatRequest(requests[i].messages, gen)) for i in chunk]
                for i, rep in zip(chunk, self.run_prepared(prepared)):
                    out[i] = rep
        return out  # type: ignore[return-value]


@dataclass
class PreparedRequest:
    """One request after the processor: its generation settings and tensors with a batch dimension of 1."""

    gen: GenerationConfig
    inputs: dict[str, Any]


def collate_left_padded(inputs: list[dict[str, Any]], pad_token_id: int | None) -> dict[str, Any]:
    """Stack per-request processor outputs into one batch, left-padded (decoder-only generation continues at the
    right edge). Token-aligned tensors (``input_ids``, ``attention_mask`` and any other ``(1, seq)`` tensor) are
    padded on the left (``input_ids`` with the pad token, the rest with 0); every other tensor (pixel values,
    image grids) is concatenated along its first dimension, in request order, as the processor does for a batch."""
    import torch

    if not inputs:
        raise ValueError("nothing to collate")
    lengths = [int(x["input_ids"].shape[1]) for x in inputs]
    width = max(lengths)
    keys = list(dict.fromkeys(k for x in inputs for k in x))
    out: dict[str, Any] = {}
    for k in keys:
        present = [x[k] for x in inputs if k in x and x[k] is not None]
        if not present or not all(isinstance(v, torch.Tensor) for v in present):
            continue
        token_aligned = all(x.get(k) is not None and x[k].dim() >= 2 and x[k].shape[0] == 1
                            and x[k].shape[1] == n for x, n in zip(inputs, lengths))
        if token_aligned:
            fill = (pad_token_id if pad_token_id is not None else 0) if k == "input_ids" else 0
            rows = []
            for x, n in zip(inputs, lengths):
                v = x[k]
                if n < width:
                    pad = torch.full((1, width - n, *v.shape[2:]), fill, dtype=v.dtype)
                    v = torch.cat([pad, v], dim=1)
                rows.append(v)
            out[k] = torch.cat(rows, dim=0)
        else:
            out[k] = torch.cat(present, dim=0)
    return out
