"""Model stand-ins that stall, for the stop tests (selected with vlm=scripted vlm.fn=tests.runtime.stubs.NAME)."""

from __future__ import annotations

import os
import time
from pathlib import Path


def stall_on_blue(messages):
    """Heuristic replies, but a request for an instruction mentioning "blue" never comes back while
    ``TEA_TEST_STALL`` is set (it names a file touched when the stall begins)."""
    from tea.vlm.standins.heuristic import HeuristicVLM

    mark = os.environ.get("TEA_TEST_STALL")
    if mark and any("blue" in m.joined_text() for m in messages):
        Path(mark).touch()
        time.sleep(3600)
    return HeuristicVLM().chat(messages).text


class SlowEnd:
    """A callback whose ``on_episode_end`` takes an hour (the episode is being written: a stop waits for it up to
    ``stop_grace_s``); touches ``mark`` when it begins."""

    def __init__(self, mark: str):
        self.mark = mark

    def on_episode_end(self, run, episode):
        Path(self.mark).touch()
        time.sleep(3600)
