"""The no-op base of a callback: subclass it and override the hooks you need (see ``tea.runtime.context``).

Add one with a class and a YAML file in conf/callbacks/ (then ``callbacks=[default,NAME]``), or on the command
line: ``python run.py +callbacks.NAME._target_=my_module.MyCallback``. No runner edit.
"""

from __future__ import annotations

from tea.runtime.context import EpisodeContext, RunContext
from tea.types import StepRecord


class Callback:
    def preflight(self) -> None:
        """Check what this callback needs before the first episode (raise ``tea.errors.PreflightError``)."""

    def on_run_start(self, run: RunContext) -> None:
        pass

    def on_episode_start(self, run: RunContext, episode: EpisodeContext) -> None:
        pass

    def on_step(self, run: RunContext, episode: EpisodeContext, step: StepRecord) -> None:
        pass

    def on_episode_end(self, run: RunContext, episode: EpisodeContext) -> None:
        pass

    def on_run_end(self, run: RunContext) -> None:
        pass

    def on_exception(self, run: RunContext, exc: BaseException) -> None:
        pass
