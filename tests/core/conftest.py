"""Fixtures shared with the data tests (frames are read from episode folders)."""

from tests.data.conftest import copy_episode, template_episode  # noqa: F401  (pytest fixtures)
