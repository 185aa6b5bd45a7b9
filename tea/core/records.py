"""The records a run writes and the tools read back (``ErrorRecord``: errors.json and summary.json's error rows,
``EpisodeRow``: a table's row, ``RunSummary``: summary.json): one class per thing, one key name per field.

``to_json`` writes each field under one key, in the order the fields are declared, and leaves out what is None
(a row only carries what is known about it). ``from_json`` also reads the keys older run folders used, so they
still load: an error row's ``episode_id`` (rescoring wrote it) is read as ``episode``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any, Mapping, Sequence


def _present(obj: Any, names: Sequence[str] | None = None) -> dict[str, Any]:
    """The fields ``names`` (default: all) of ``obj`` that are not None, in that order."""
    names = [f.name for f in fields(obj)] if names is None else names
    return {k: getattr(obj, k) for k in names if getattr(obj, k) is not None}


@dataclass
class ErrorRecord:
    """An episode that was not scored, and why: a row of errors.json and of summary.json's ``errors``, ``skipped``
    and ``ignored``.

    kind: data (a broken episode), run (the agent failed), infrastructure (the model service failed: the episode
    is left for a rerun); stage: ``load`` when the dataset refused it before the first episode ran; calls: the
    model calls made before it failed; source: what rescoring could not read (dataset | run)."""

    episode: str | None
    path: str | None = None
    reason: str | None = None
    kind: str | None = None
    stage: str | None = None
    calls: int | None = None
    source: str | None = None

    LEGACY_KEYS = {"episode_id": "episode"}  # older folders' name -> the field

    def to_json(self) -> dict[str, Any]:
        return _present(self)

    @classmethod
    def from_json(cls, d: Mapping[str, Any]) -> ErrorRecord:
        names = {f.name for f in fields(cls)}
        kw = {k: v for k, v in d.items() if k in names}
        for old, new in cls.LEGACY_KEYS.items():
            if kw.get(new) is None and d.get(old) is not None:
                kw[new] = d[old]
        kw.setdefault("episode", None)
        return cls(**kw)

    @property
    def skipped(self) -> ErrorRecord:
        """The row summary.json lists under ``skipped``: the episode, its file and the rule."""
        return ErrorRecord(self.episode, self.path, self.reason)


def error_rows(rows: Sequence[Mapping[str, Any] | ErrorRecord]) -> list[ErrorRecord]:
    """Rows read from a file or built by a writer, as records (dict rows may use a legacy key)."""
    return [r if isinstance(r, ErrorRecord) else ErrorRecord.from_json(r) for r in rows]


@dataclass
class EpisodeRow:
    """One finished episode as the tables show it (``tea.report.episodes.EPISODE_COLUMNS`` are its fields), derived
    from its folder's files and never read back."""

    id: str
    scene: str | None = None
    ground: str | None = None
    subtasks: int | None = None
    type: str | None = None
    SR: int | None = None
    NE: float | None = None
    ISR_done: int | None = None
    ISR_total: int | None = None
    ISR: float | None = None
    calls: int | None = None
    steps: int | None = None
    alarms: int = 0
    tea_steps: int = 0
    rethinks: int = 0
    flips: int = 0
    error: Any = None

    def to_json(self) -> dict[str, Any]:
        # every column, None included: a table needs each cell
        return {f.name: getattr(self, f.name) for f in fields(self)}


@dataclass
class RunSummary:
    """summary.json: who ran (``context``), the run's counts, the protocol's means (``scores``), what is missing
    or was not scored, the breakdowns, then what some runs add (TEA's map accuracy, the simulator's metrics, the
    scope of the figures).

    ``context`` holds the caller's first keys (name, agent, models, stand_in, mode; rescoring: data_root,
    run_dir) and ``scores`` the protocol's aggregate (count, SR, NE, ISR, ...), each written in its own order;
    ``extra`` what a writer adds at the end (rescoring keeps what only the run knew). When read back, the keys
    this record does not name go to ``context``."""

    protocol: dict[str, Any]
    context: dict[str, Any] = field(default_factory=dict)
    model_calls: int | None = None
    agent_steps: int | None = None
    infra_errors: int | None = None
    plan_failed_ids: list[str] | None = None
    interrupted: bool | None = None
    scores: dict[str, Any] = field(default_factory=dict)
    missing_ids: list[str] = field(default_factory=list)
    unknown_ids: list[str] = field(default_factory=list)
    errors: list[ErrorRecord] = field(default_factory=list)
    breakdown: dict[str, Any] = field(default_factory=dict)
    speculative_discarded: int | None = None  # classifications started with the frame, dropped on a rotation
    ignored: list[ErrorRecord] | None = None  # finished folders that could not be trusted
    traversability: dict[str, Any] | None = None
    closed_loop: dict[str, Any] | None = None  # the simulator's keys (tea.sim.closed_loop_summary), merged in
    scope: str | None = None  # folder | selection
    selection: dict[str, int] | None = None
    selection_label: str | None = None
    folder_episodes: int | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def skipped(self) -> list[ErrorRecord]:
        """The episodes the dataset refused before the first one ran, with the file and the rule."""
        return [e.skipped for e in self.errors if e.stage == "load"]

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"protocol": self.protocol, **self.context,
                               **_present(self, ("model_calls", "agent_steps", "infra_errors"))}
        if self.plan_failed_ids is not None:
            out["plan_failed"] = len(self.plan_failed_ids)
            out["plan_failed_ids"] = list(self.plan_failed_ids)
        if self.interrupted is not None:
            out["interrupted"] = bool(self.interrupted)
        out.update(self.scores)
        out.update(missing=len(self.missing_ids), missing_ids=list(self.missing_ids),
                   unknown_ids=list(self.unknown_ids), errors=[e.to_json() for e in self.errors],
                   skipped=[e.to_json() for e in self.skipped], breakdown=self.breakdown)
        out.update(_present(self, ("speculative_discarded",)))
        if self.ignored is not None:
            out["ignored"] = [e.to_json() for e in self.ignored]
        out.update(_present(self, ("traversability",)))
        out.update(self.closed_loop or {})
        out.update(_present(self, ("scope", "selection", "selection_label", "folder_episodes")))
        out.update(self.extra)
        return out

    @classmethod
    def from_json(cls, d: Mapping[str, Any], score_keys: Sequence[str] = ()) -> RunSummary:
        """Read summary.json's object; ``score_keys`` (the protocol's aggregate keys) go to ``scores``."""
        simple = ("model_calls", "agent_steps", "infra_errors", "plan_failed_ids", "interrupted",
                  "missing_ids", "unknown_ids", "breakdown", "speculative_discarded", "traversability",
                  "scope", "selection", "selection_label", "folder_episodes")
        derived = ("missing", "plan_failed", "skipped")
        kw: dict[str, Any] = {k: d[k] for k in simple if k in d}
        kw["errors"] = error_rows(d.get("errors") or [])
        if d.get("ignored") is not None:
            kw["ignored"] = error_rows(d["ignored"])
        taken = {"protocol", "errors", "ignored", *simple, *derived}
        kw["scores"] = {k: d[k] for k in score_keys if k in d and k not in taken}
        taken |= set(kw["scores"])
        kw["context"] = {k: v for k, v in d.items() if k not in taken}
        return cls(protocol=dict(d.get("protocol") or {}), **kw)
