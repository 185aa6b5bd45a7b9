"""A disk cache of replies, shared across runs and safe for concurrent processes.

Key: ``messages_digest(messages, extra=<model name> + <its cache_identity()> + <generation settings as JSON>)``, so
it covers the backend, the model and every setting of it that changes what it sees or answers (pixel limits,
dtype, attention implementation, image encoding and detail, ...), every role/text/image byte, and the sampling
settings; transport settings (timeouts, retries, base_url) are not in it. Only deterministic settings are cached by
default (sampling at temperature > 1e-3 without a seed should give fresh answers). Only replies the model returned
are stored (a service fault raises and is never cached), with known secrets scrubbed (``tea.core.secrets.scrub``).
A reply in another model's name than the configured one (``answered_identity`` of the backend) is stored under the
key that model would have, never served as the configured model's.

Layout: a ``tea.core.cache.Store`` for ``<cache_dir>`` (one SQLite database, ``<cache_dir>/cache.sqlite3``, shared by
concurrent processes; each reply a JSON record named ``<key>.json``, checked by CRC on read). A record that cannot
be read or parsed is a miss and is superseded by the next write, never an error. Older cache formats are not read.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import logging
import os
import threading
import time
from pathlib import Path
from typing import Any

from tea.core.cache import Store, store_for
from tea.core.secrets import scrub
from tea.vlm.base import BaseChatModel, ChatModel, ChatReply, ChatRequest, GenerationConfig, Message, messages_digest

log = logging.getLogger(__name__)

CACHE_FORMAT = 1


def model_identity(model: ChatModel) -> str:
    """The model's name plus its ``cache_identity()`` (every setting that changes its input or output: pixel limits,
    dtype, image encoding, ...) when the backend has one."""
    ident = getattr(model, "cache_identity", None)
    return model.name + ("\x00" + ident() if callable(ident) else "")


@functools.lru_cache(maxsize=256)
def _gen_dict(gen: GenerationConfig) -> dict[str, Any]:
    # GenerationConfig is frozen (hashable) and a run uses a handful: converted once each, not per call
    return dataclasses.asdict(gen)  # shared: only ever serialised, never changed


@functools.lru_cache(maxsize=256)
def gen_settings_json(gen: GenerationConfig) -> str:
    return json.dumps(_gen_dict(gen), sort_keys=True)


class CachedChatModel(BaseChatModel):
    """Wraps a ``ChatModel``; hits return the stored reply with ``cached=True``.

    Args:
        inner: the model that answers misses.
        cache_dir: folder for the cache (created on first write).
        enabled: ``False`` makes this a pass-through.
        deterministic_only: cache only calls whose ``GenerationConfig.deterministic`` is true.

    ``name`` is the inner model's name (results are labelled by what really answered). ``.stats`` counts hits,
    misses, writes, corrupt files and bypassed (non-deterministic) calls (the inner model's own counters stay at
    ``.inner.stats``). Other attributes this wrapper lacks (``load``, ``model``, ...) come from the inner model.
    """

    def __init__(
        self,
        inner: ChatModel,
        cache_dir: str | os.PathLike,
        enabled: bool = True,
        deterministic_only: bool = True,
    ) -> None:
        self.inner = inner
        self.cache_dir = Path(cache_dir)
        self.enabled = bool(enabled)
        self.deterministic_only = bool(deterministic_only)
        self.name = inner.name
        self.stats: dict[str, int] = {"hits": 0, "misses": 0, "writes": 0, "corrupt": 0, "bypassed": 0}
        self._lock = threading.Lock()
        self._store: Store | None = None

    def __repr__(self) -> str:
        return f"CachedChatModel({self.inner!r}, cache_dir={str(self.cache_dir)!r}, enabled={self.enabled})"

    def __getattr__(self, item: str) -> Any:
        # Only called for attributes this wrapper lacks: expose the inner model's (load(), model, ...).
        if item in ("inner", "__getstate__", "__setstate__") or item.startswith("__"):
            raise AttributeError(item)
        return getattr(self.inner, item)

    # ------------------------------------------------------------------ keys and files

    def key(self, messages: list[Message], gen: GenerationConfig) -> str:
        # Images enter by content digest (each frame hashed once per step, whatever the number of roles and retries);
        # the backend's cache_identity() names its image encoding, so a reply to lossy bytes is never served for
        # lossless ones.
        return messages_digest(messages, extra=model_identity(self.inner) + "\x00" + gen_settings_json(gen))

    @property
    def store(self) -> Store:
        if self._store is None:
            self._store = store_for(self.cache_dir)
        return self._store

    def _usable(self, gen: GenerationConfig) -> bool:
        return self.enabled and (gen.deterministic or not self.deterministic_only)

    def _count(self, what: str) -> None:
        with self._lock:
            self.stats[what] += 1

    def get(self, key: str) -> ChatReply | None:
        raw, damaged = self.store.read(f"{key}.json")
        if raw is None:
            if damaged:
                self._count("corrupt")
            return None
        try:
            d = json.loads(raw.decode("utf-8"))
            if not isinstance(d, dict) or d.get("key") != key or not isinstance(d.get("text"), str):
                raise ValueError("not a reply record for this key")
            return ChatReply(d["text"], int(d.get("prompt_tokens", 0)), int(d.get("completion_tokens", 0)),
                             float(d.get("latency_s", 0.0)), str(d.get("model", "")), cached=True)
        except (ValueError, TypeError) as exc:  # JSONDecodeError and UnicodeDecodeError are ValueErrors
            log.warning("reply cache %s: corrupt entry %s (%s); treating as a miss", self.cache_dir, key, exc)
            self._count("corrupt")
            return None

    def _answered_key(self, req: ChatRequest, key: str, reply: ChatReply) -> str:
        """Where ``reply`` is kept: ``key``, unless the backend says another model answered
        (``answered_identity``): then under that model's identity, so it is never served as the configured
        model's reply."""
        fn = getattr(self.inner, "answered_identity", None)
        ident = fn(reply) if callable(fn) else None
        if ident is None:
            return key
        return messages_digest(req.messages, extra=self.inner.name + "\x00" + ident + "\x00" + gen_settings_json(req.gen))

    def put(self, key: str, reply: ChatReply, gen: GenerationConfig) -> None:
        # scrub: a key a model echoes is never stored (steps.jsonl is redacted alike)
        record = {"format": CACHE_FORMAT, "key": key, "name": self.inner.name, "gen": _gen_dict(gen),
                  "text": scrub(reply.text), "prompt_tokens": reply.prompt_tokens,
                  "completion_tokens": reply.completion_tokens, "latency_s": reply.latency_s, "model": reply.model,
                  "created": time.time()}
        # dumps: the C encoder (json.dump is pure Python). A cache that cannot be written never stops a run (the
        # store warns once and stops writing); the reply is still returned.
        if self.store.put(f"{key}.json", json.dumps(record, ensure_ascii=False).encode("utf-8")):
            self._count("writes")

    # ------------------------------------------------------------------ protocol

    def chat(self, messages: list[Message], gen: GenerationConfig | None = None) -> ChatReply:
        # No settings given: the inner model's defaults, made explicit so the key states what was used.
        gen = gen or getattr(self.inner, "default_gen", None) or GenerationConfig()
        return self.chat_batch([ChatRequest(messages, gen)])[0]

    def chat_batch(self, requests: list[ChatRequest]) -> list[ChatReply]:
        out: list[ChatReply | None] = [None] * len(requests)
        # Each entry: the request to send, its cache key (None when bypassed), the slots it answers.
        # Identical cacheable misses in one batch are sent once.
        sends: list[tuple[ChatRequest, str | None, list[int]]] = []
        by_key: dict[str, int] = {}
        for i, r in enumerate(requests):
            gen = r.gen or GenerationConfig()
            if not self._usable(gen):
                self._count("bypassed")
                sends.append((ChatRequest(r.messages, gen), None, [i]))
                continue
            k = self.key(r.messages, gen)
            hit = self.get(k)
            if hit is not None:
                self._count("hits")
                out[i] = hit
                continue
            self._count("misses")
            if k in by_key:
                sends[by_key[k]][2].append(i)
            else:
                by_key[k] = len(sends)
                sends.append((ChatRequest(r.messages, gen), k, [i]))
        if sends:
            reqs = [s[0] for s in sends]
            replies = self.inner.chat_batch(reqs) if len(reqs) > 1 else [self.inner.chat(reqs[0].messages, reqs[0].gen)]
            if len(replies) != len(reqs):
                raise RuntimeError(f"{self.name}: chat_batch returned {len(replies)} replies for {len(reqs)} requests")
            for (req, k, slots), rep in zip(sends, replies):
                if k is not None:
                    self.put(self._answered_key(req, k, rep), rep, req.gen)
                for i in slots:
                    out[i] = rep
        return out  # type: ignore[return-value]
