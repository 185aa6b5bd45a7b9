"""The episode bar shows the running SR and NE of the episodes this run finished (issue 23)."""

from __future__ import annotations

from types import SimpleNamespace

from tea.callbacks.progress import ProgressBar


def test_the_bar_shows_running_sr_and_ne(capsys):
    bar = ProgressBar(enabled=True)
    run = SimpleNamespace(todo=[1, 2, 3])
    bar.on_run_start(run)
    bar.on_episode_end(run, SimpleNamespace(result={"SR": 1, "NE": 0.5}))
    bar.on_episode_end(run, SimpleNamespace(result=None))  # not finished: counted, not in the means
    bar.on_episode_end(run, SimpleNamespace(result={"SR": 0, "NE": 2.5}))
    assert bar.bar.n == 3 and bar.bar.postfix == "SR=0.50, NE=1.50 m"
    bar.on_run_end(run)
    assert "SR=0.50, NE=1.50 m" in capsys.readouterr().err


def test_off_or_nothing_to_run_is_no_bar():
    for enabled, todo in ((False, [1]), (True, [])):
        bar = ProgressBar(enabled=enabled)
        bar.on_run_start(SimpleNamespace(todo=todo))
        bar.on_episode_end(None, SimpleNamespace(result={"SR": 1, "NE": 0}))
        assert bar.bar is None
