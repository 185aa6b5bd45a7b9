"""Tolerant extraction of the tagged replies of all three roles (pure functions).

Models wrap tags in code fences, change case, add spaces (``< Action >``), forget a closing tag or repeat a tag.
``tag_contents`` returns every occurrence, so a role can decide what several occurrences mean.
"""

from __future__ import annotations

import functools
import re

from tea.core.types import AGENT_ACTIONS

_FENCE = re.compile(r"```[a-zA-Z0-9_-]*")
_THINK = re.compile(r"<think>.*?(</think>|$)", re.S | re.I)  # reasoning models (DeepSeek-R1) draft answers here
_THINK_CLOSE, _THINK_OPEN = re.compile(r"</think>", re.I), re.compile(r"<think>", re.I)


def strip_fences(text: str) -> str:
    """Drop code fences and ``<think>`` blocks, which may hold drafts of the real tags. Templates that open the
    block in the prompt leave only ``</think>`` in the reply: then everything before the last one is reasoning."""
    text = text or ""
    close = list(_THINK_CLOSE.finditer(text))
    if close and not _THINK_OPEN.search(text[: close[-1].start()]):
        text = text[close[-1].end() :]
    return _FENCE.sub("", _THINK.sub("", text))


@functools.lru_cache(maxsize=64)
def _tag_regexes(name: str) -> tuple[re.Pattern, re.Pattern]:
    # compiled once per tag name; "non-traversable_seg" also matches "non traversable seg" / "non_traversable-seg"
    pat = r"[-_ ]?".join(re.escape(p) for p in re.split(r"[-_ ]", name))
    return re.compile(rf"<\s*{pat}\s*>", re.IGNORECASE), re.compile(rf"<\s*/\s*{pat}\s*>", re.IGNORECASE)


_ANY_OPENING = re.compile(r"<\s*[a-zA-Z][-_ a-zA-Z]*\s*>")


def tag_contents(text: str, name: str) -> list[str]:
    """All contents of ``<name> ... </name>``; an unclosed last tag runs to the next tag or the end."""
    t = strip_fences(text)
    opening, closing = _tag_regexes(name)
    out: list[str] = []
    pos = 0
    while True:
        m = opening.search(t, pos)
        if not m:
            break
        c = closing.search(t, m.end())
        nxt = opening.search(t, m.end())
        if c and (not nxt or c.start() < nxt.start()):
            out.append(t[m.end() : c.start()].strip())
            pos = c.end()
        else:
            # unclosed: up to the next opening tag of any kind, or the end
            other = _ANY_OPENING.search(t, m.end())
            end = other.start() if other else len(t)
            out.append(t[m.end() : end].strip())
            pos = end
    return out


def exact_tag(text: str, name: str) -> str | None:
    """The first ``<name> ... </name>`` read the way the authors' released code reads tags: exact and
    case-sensitive, both tags present, in the raw text (``<think>`` blocks and fences included), stripped."""
    m = re.search(rf"<{re.escape(name)}>\s*(.*?)\s*</{re.escape(name)}>", text or "", re.S)
    return m.group(1).strip() if m else None


def first_tag(text: str, name: str) -> str | None:
    found = tag_contents(text, name)
    return found[0] if found else None


_ACTION_WORDS = [
    # (pattern, canonical action); order matters: rotations before the bare words
    (re.compile(r"\b(left[\s_-]*rotat\w*|rotat\w*[\s_-]*left|turn(ing)?[\s_-]*left)\b", re.I), "[LEFT ROTATE]"),
    (re.compile(r"\b(right[\s_-]*rotat\w*|rotat\w*[\s_-]*right|turn(ing)?[\s_-]*right)\b", re.I), "[RIGHT ROTATE]"),
    (re.compile(r"\b(forward|move[\s_-]*ahead|go[\s_-]*straight)\b", re.I), "[FORWARD]"),
    (re.compile(r"\bstop\b", re.I), "[STOP]"),
]


def normalize_action(s: str | None) -> str | None:
    """Map a tag content like ``forward``, ``[LEFT_ROTATE]``, ``Left Rotate`` to the canonical action string.

    Returns None when no action or more than one different action is named.
    """
    if not s:
        return None
    exact = s.strip()
    if exact in AGENT_ACTIONS:
        return exact
    found = {act for pat, act in _ACTION_WORDS if pat.search(exact)}
    return found.pop() if len(found) == 1 else None


def parse_number_list(s: str | None) -> tuple[list[int], list[str]]:
    """``"1, 3 and 4"`` / ``"[1,3]"`` / ``"Segment 2; 5"`` -> ([1, 3, 4], problems). ``none``/empty -> []."""
    if s is None:
        return [], ["missing tag"]
    body = re.sub(r"\d+(?:\.\d+)?\s*%", " ", s)  # "about 40 %" is prose, not segment 40
    body = re.sub(r"(\d+)\s*(?:-|–|to)\s*(\d+)",  # "1-3" / "1 to 3": a range
                  lambda m: " ".join(str(i) for i in range(int(m.group(1)), int(m.group(2)) + 1))
                  if 0 <= int(m.group(2)) - int(m.group(1)) <= 200 else m.group(0), body)
    nums = [int(x) for x in re.findall(r"-?\d+", body)]
    problems = []
    if not nums and s.strip() and not re.search(r"\b(none|no|empty|n/?a|nothing)\b", s, re.I) and s.strip() not in "[]":
        problems.append(f"no numbers in {s[:40]!r}")
    return nums, problems
