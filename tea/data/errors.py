"""The data layer's error: one broken episode (or data file), named. Its own module so that ``tea.types`` (frames)
and ``tea.data.a2a`` (the reader, which imports ``tea.types``) can both raise it without importing each other."""

from __future__ import annotations

from pathlib import Path


class EpisodeError(ValueError):
    """A broken episode (or data file): ``path`` is the offending file or folder, ``reason`` says why, ``episode``
    the id of the episode it belongs to (its folder name; None for a file of the whole dataset)."""

    def __init__(self, path: Path | str, reason: str, episode: str | None = None) -> None:
        self.path = Path(path)
        self.reason = reason
        self.episode = episode
        super().__init__(f"{self.path}: {reason}")
