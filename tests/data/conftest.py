"""Fixtures that write small, valid A2A episodes with the project's own writer."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from tea.data.writer import write_episode
from tea.core.types import LabelSpan, ticks_until
from tests.conftest import blank_frames

# WAIT first, hand-annotated times off the 0.2 s grid, label stop at 3.0 s (tick 15).
GOOD_LABELS = (
    LabelSpan(0.0, 0.6, "[WAIT]"),
    LabelSpan(0.6, 1.3, "[FORWARD]"),
    LabelSpan(1.3, 2.4, "[LEFT ROTATE]"),
    LabelSpan(2.4, 3.0, "[FORWARD]"),
    LabelSpan(3.0, 999.0, "[STOP]"),
)


def write_good(root: Path, episode_id: str = "farm_1", labels=GOOD_LABELS, extra_frames: int = 2, **kw) -> Path:
    """A valid episode with frames for every tick up to the label stop (+ a few after, as in A2A)."""
    last = ticks_until(labels[-1].start) + extra_frames
    return write_episode(
        root, episode_id, kw.pop("instruction", "Walk along the furrow and stop at the tree."),
        kw.pop("length", 6.5), labels, frames=blank_frames(last), **kw
    )


@pytest.fixture(scope="session")
def template_episode(tmp_path_factory) -> Path:
    """One good episode written once; tests copy it (writing JPEGs is the slow part)."""
    root = tmp_path_factory.mktemp("template")
    return write_good(root, "farm_1")


@pytest.fixture
def copy_episode(tmp_path, template_episode):
    """copy_episode(name, root=tmp_path) -> a fresh good episode folder named ``name``."""

    def make(name: str = "farm_1", root: Path | None = None) -> Path:
        root = Path(root or tmp_path / "data")
        dst = root / name
        shutil.copytree(template_episode, dst)
        info = (dst / "info.json").read_text().replace('"farm_1"', f'"{name}"')
        (dst / "info.json").write_text(info)
        return dst

    return make
