"""Prompt templates as package text files, addressed by name (file stem).

Templates use ``string.Template`` placeholders (``$name``) so JSON braces in examples need no escaping.
A run records the sha256 of every template it used (``prompt_hashes``), so results can be traced to exact wording.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from importlib import resources
from string import Template


@lru_cache(maxsize=None)
def load(name: str) -> str:
    """The text of template ``name`` (e.g. ``"decide_system"``)."""
    try:
        return resources.files(__name__).joinpath(f"{name}.txt").read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FileNotFoundError(f"no prompt template {name!r} in {__name__} (expected {name}.txt)") from None


def render(name: str, **values: object) -> str:
    """Fill a template; a missing placeholder is an error (never a silently broken prompt)."""
    return _render(name, tuple(sorted((k, str(v)) for k, v in values.items())))


@lru_cache(maxsize=512)
def _render(name: str, values: tuple[tuple[str, str], ...]) -> str:
    # every step renders the same few prompts with the same values (the system prompt, a subtask list until a
    # state changes): filled once per distinct (template, values), not per call
    try:
        return Template(load(name)).substitute(dict(values))
    except KeyError as e:
        raise KeyError(f"prompt {name!r} needs a value for {e.args[0]!r}") from None


def digest(name: str) -> str:
    return hashlib.sha256(load(name).encode("utf-8")).hexdigest()


def digests(names: list[str]) -> dict[str, str]:
    return {n: digest(n) for n in names}
