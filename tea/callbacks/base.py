"""The no-op base of a callback: subclass it and override the hooks you need (see ``tea.runtime.context``).

Add one with a class and a YAML file in conf/callbacks/ (then ``callbacks=[default,NAME]``), or on the command
line: ``python run.py +callbacks.NAME._target_=my_module.MyCallback``. No runner edit.
"""

from __future__ import annotations

from tea.runtime.context import EpisodeContext, RunContext
from tea.core.types import StepRecord


def _noop(fn):
    fn.__tea_noop__ = True  # the runner calls a hook only on callbacks that override it (on_step: every step)
    return fn


class Callback:
    @_noop
    def preflight(self) -> None:
        """Check what this callback needs before the first episode (raise ``tea.core.errors.PreflightError``)."""

    @_noop
    def on_run_start(self, run: RunContext) -> None:
        pass

    @_noop
    def on_episode_start(self, run: RunContext, episode: EpisodeContext) -> None:
        pass

    @_noop
    def on_step(self, run: RunContext, episode: EpisodeContext, step: StepRecord) -> None:
        pass

    @_noop
    def on_episode_end(self, run: RunContext, episode: EpisodeContext) -> None:
        pass

    @_noop
    def on_run_end(self, run: RunContext) -> None:
        pass

    @_noop
    def on_exception(self, run: RunContext, exc: BaseException) -> None:
        pass
