"""The project's vocabulary: plain dataclasses and constants shared by every module.

Times: the A2A benchmark runs at 5 FPS. Internally every moment of the agent's clock is an integer
*tick* k (t = 0.2 k seconds). Label times are hand-annotated floats; they are compared against ticks in
integer milliseconds (``to_ms``), so 0.6 s or 12.4 s never miss because of float rounding.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np

# --------------------------------------------------------------------------- actions


class Action(str, Enum):
    """The agent's action space. Values are the exact strings of the A2A files."""

    FORWARD = "[FORWARD]"
    LEFT = "[LEFT ROTATE]"
    RIGHT = "[RIGHT ROTATE]"
    STOP = "[STOP]"

    def __str__(self) -> str:  # so f-strings and json dumps give the A2A string
        return self.value


AGENT_ACTIONS: tuple[str, ...] = tuple(a.value for a in Action)
WAIT = "[WAIT]"  # appears in labels only: either neighbouring action is right
LABEL_ACTIONS: tuple[str, ...] = AGENT_ACTIONS + (WAIT,)

SCENES: tuple[str, ...] = ("farm", "greenhouse", "forest", "mountain", "garden", "village")
GROUND_CATEGORIES: tuple[str, ...] = ("paved_road", "dirt", "meadow", "sparse_plant")
SUBTASK_STATES: tuple[str, ...] = ("pending", "doing", "done")

# --------------------------------------------------------------------------- time

FPS = 5
STEP_S = 0.2
STEP_MS = 200
LABEL_END_SENTINEL = 999.0  # the last [STOP] segment ends here


def to_ms(t: float) -> int:
    """Seconds -> integer milliseconds (labels are compared rounded to 3 decimals)."""
    return int(round(float(t) * 1000.0))


def tick_ms(k: int) -> int:
    return STEP_MS * int(k)


def tick_time(k: int) -> float:
    """Tick -> seconds. ``k / 5`` is the correctly rounded double of the decimal, equal to the JSON literal."""
    return int(k) / FPS


def time_to_tick(t: float) -> int:
    """Seconds on the 0.2 s grid -> tick. Raises if ``t`` is not on the grid (within 1 ms)."""
    ms = to_ms(t)
    k, rem = divmod(ms, STEP_MS)
    if rem == 0:
        return k
    if rem >= STEP_MS - 1:
        return k + 1
    if rem <= 1:
        return k
    raise ValueError(f"time {t!r} s is not on the 0.2 s grid")


def ticks_until(t: float) -> int:
    """The last tick whose time is <= t (float-safe)."""
    return to_ms(t) // STEP_MS


_TIME_STR = re.compile(r"^(\d+)'(\d)$")


def format_time(k: int) -> str:
    """Tick -> the A2A time string ``S'D``: tick 62 -> ``12'4``."""
    tenths = 2 * int(k)
    return f"{tenths // 10}'{tenths % 10}"


def parse_time(s: str) -> int:
    """The A2A time string ``S'D`` (also the file stem part of ``frame_S'D.jpg``) -> tick."""
    m = _TIME_STR.match(s.strip())
    if not m:
        raise ValueError(f"not an A2A time string (S'D): {s!r}")
    tenths = int(m.group(1)) * 10 + int(m.group(2))
    if tenths % 2:
        raise ValueError(f"A2A time {s!r} is not on the 0.2 s grid (tenths must be even)")
    return tenths // 2


def frame_name(k: int) -> str:
    return f"frame_{format_time(k)}.jpg"


# --------------------------------------------------------------------------- episodes


@dataclass(frozen=True)
class LabelSpan:
    """One segment of ``label.json``: ``action`` holds on [start, end)."""

    start: float
    end: float
    action: str

    @property
    def start_ms(self) -> int:
        return to_ms(self.start)

    @property
    def end_ms(self) -> int:
        return to_ms(self.end)


@dataclass
class Episode:
    """One A2A episode. Frames load lazily from ``frames``: tick -> file path."""

    episode_id: str
    scene: str
    instruction: str
    length: float  # metres; <= 0 means unknown
    labels: tuple[LabelSpan, ...]
    frames: dict[int, Path] = field(default_factory=dict, repr=False)
    path: Path | None = None
    ground: str | None = None  # optional annotation: one of GROUND_CATEGORIES
    extra: dict[str, Any] = field(default_factory=dict, repr=False)  # unknown info.json keys, kept

    @property
    def label_stop_time(self) -> float:
        return self.labels[-1].start

    @property
    def label_stop_tick(self) -> int:
        """The last tick at or before the label stop time."""
        return ticks_until(self.label_stop_time)

    @property
    def last_frame_tick(self) -> int:
        return max(self.frames) if self.frames else -1

    def frame_path(self, k: int) -> Path:
        try:
            return self.frames[k]
        except KeyError:
            raise KeyError(f"{self.episode_id}: no frame for t={format_time(k)} ({frame_name(k)})") from None

    def load_frame(self, k: int) -> np.ndarray:
        """The frame at tick k as a BGR uint8 array (h, w, 3), decoded strictly: a truncated or unreadable file
        raises ``tea.data.a2a.EpisodeError`` naming it (``tea.data.a2a.decode_frame``)."""
        from tea.data.a2a import decode_frame  # lazy: the data layer imports this module

        return decode_frame(self.frame_path(k))


# --------------------------------------------------------------------------- plans and decisions


@dataclass
class Subtask:
    step: int
    subtask: str
    start_condition: str
    end_condition: str

    def to_dict(self) -> dict[str, Any]:
        return {
            "step": self.step,
            "subtask": self.subtask,
            "start_condition": self.start_condition,
            "end_condition": self.end_condition,
        }


@dataclass
class Decision:
    """One decision-maker reply, parsed. ``action`` is None when no action tag could be read."""

    action: str | None
    thought: str = ""
    state_statement: str = ""
    raw: str = ""
    attempts: int = 1  # model calls spent, repair retries included
    fallback: bool = False  # True when the action is the configured fallback, not the model's
    error: str | None = None  # parse problem, if any
    prompt_tokens: int = 0
    completion_tokens: int = 0
    latency_s: float = 0.0


# --------------------------------------------------------------------------- segmentation and traversability


@dataclass
class Segment:
    """One instance mask from a segmenter."""

    mask: np.ndarray  # bool (h, w)
    score: float = 1.0
    label: str | None = None  # class name when the segmenter knows one

    @property
    def area(self) -> int:
        return int(np.count_nonzero(self.mask))


@dataclass
class TraversabilityMap:
    """Stage-two output: masks split into traversable (G+) and non-traversable (G-), 1-based numbers."""

    segments: list[Segment]
    positive: list[int]  # G+
    negative: list[int]  # G-
    thought: str = ""
    raw: str = ""
    image: np.ndarray | None = field(default=None, repr=False)  # the overlay O (BGR)

    def union(self, numbers: list[int], shape: tuple[int, int]) -> np.ndarray:
        out = np.zeros(shape, dtype=bool)
        for n in numbers:
            out |= self.segments[n - 1].mask
        return out


@dataclass
class StepRecord:
    """Everything that happened at one tick; serialised into the run folder's step records."""

    tick: int
    action: str | None  # the final action (after rethinking)
    decision: Decision
    rethink: Decision | None = None
    alarm: bool | None = None  # None: TEA did not run (rotation, or TEA off)
    s_plus: float | None = None
    s_minus: float | None = None
    tea_thought: str = ""
    positive: list[int] | None = None  # G+ / G- / m' of this step's traversability map (TEA steps only)
    negative: list[int] | None = None
    n_segments: int | None = None
    states: list[str] = field(default_factory=list)  # subtask states after this step
    timings: dict[str, float] = field(default_factory=dict)
    tea_result: Any = field(default=None, repr=False)  # the TEAResult: in memory for one step only (evidence)

    @property
    def time(self) -> str:
        return format_time(self.tick)
