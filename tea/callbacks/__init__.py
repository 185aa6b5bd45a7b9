"""Callbacks of a run (Lightning-style), selected by the ``callbacks:`` config group (conf/callbacks/). The hooks
and the objects they receive are documented in ``tea.runtime.context``; ``Callback`` is the no-op base."""

from tea.callbacks.base import Callback

__all__ = ["Callback"]
