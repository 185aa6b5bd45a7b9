"""Content digests: one sha256 over length-prefixed parts, what every cache key and derived image digest is made of."""

from __future__ import annotations

import hashlib
import inspect
from typing import Any


def key_of(*parts: str | bytes) -> str:
    return key_hasher(*parts).hexdigest()


def key_hasher(*parts: str | bytes, base=None):
    """The sha256 object of ``key_of(*parts)``; with ``base`` (such an object, not changed) it continues from it:
    ``key_hasher(*b, base=key_hasher(*a)).hexdigest() == key_of(*a, *b)`` (keys sharing a prefix hash it once)."""
    h = hashlib.sha256() if base is None else base.copy()
    for p in parts:
        b = p.encode("utf-8") if isinstance(p, str) else p
        h.update(len(b).to_bytes(8, "little"))
        h.update(b)
    return h


def source_version(*code: Any) -> str:
    """A short digest of the source text of ``code`` (functions, classes, modules, or source strings), computed
    where a cache's entries depend on what that code does: any edit of it changes the version, so an entry written
    by other code is never read (no hand-bumped version numbers)."""
    return key_of(*(c if isinstance(c, str) else inspect.getsource(c) for c in code))[:16]
