"""Errors that stop a run before (or instead of) its episodes: a user's mistake, not one episode's problem.

``tea.runtime.app.main`` turns a ``FatalError`` into one line on stderr and a non-zero exit (a single run), or a failed
job (a multirun: the sweeper must never record 0.0 for it). Per-episode problems (bad data, an unusable reply, a
transient service fault) are reported and skipped instead; they never raise one of these.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path

from tea.core.secrets import REDACTED, is_secret_key


class FatalError(RuntimeError):
    """The run cannot go on; the message is one line that says what is wrong and what to do."""


class ConfigError(FatalError, ValueError):
    """A config value of the wrong type or out of range: names the key, the value and what is allowed."""

    def __init__(self, key: str, value: object, allowed: str, more: int = 0):
        if is_secret_key(key) and value not in (None, ""):
            value = REDACTED  # the message is printed: never the key itself
        self.key, self.value, self.allowed = key, value, allowed
        extra = f" (and {more} more problem{'s' if more > 1 else ''})" if more else ""
        super().__init__(f"config error: {key}={value!r} is not allowed: {allowed}{extra}")


class PreflightError(FatalError):
    """A component the run needs cannot be built or reached (weights, key, server, dataset, tracker)."""


class RunFolderBusy(FatalError):
    """Another live process holds the run folder's lock."""


class StorageError(FatalError):
    """The run folder cannot be written (read-only, full disk, no permission): the message names the path. The run
    stops (exit 1); the episodes finished before stay on disk."""


class RunFailed(FatalError):
    """The run finished without scoring a single episode: there is no objective to report."""


class MissingExtra(PreflightError, ImportError):
    """An optional package a chosen component needs is not installed; the message names the extra to install."""


def require_extra(what: str, extra: str, *modules: str) -> None:
    """Raise ``MissingExtra`` naming ``pip install -e ".[extra]"`` when one of ``modules`` is not importable
    (checked with ``find_spec``: nothing is imported), before a raw ``ModuleNotFoundError`` deep in a load."""
    missing = []
    for m in modules:
        if m in sys.modules:  # imported already (or stood in for by a test): present
            continue
        try:
            if importlib.util.find_spec(m) is None:
                missing.append(m)
        except (ImportError, ValueError):  # a parent package missing, or a broken install
            missing.append(m)
    if missing:
        raise MissingExtra(f"{what} needs {', '.join(missing)}, not installed: pip install -e \".[{extra}]\" "
                           f"(from a checkout; or pip install \"tea-agrivln[{extra}]\")")


class EpisodeError(ValueError):
    """A broken episode (or data file): ``path`` is the offending file or folder, ``reason`` says why, ``episode``
    the id of the episode it belongs to (its folder name; None for a file of the whole dataset)."""

    def __init__(self, path: Path | str, reason: str, episode: str | None = None) -> None:
        self.path = Path(path)
        self.reason = reason
        self.episode = episode
        super().__init__(f"{self.path}: {reason}")
