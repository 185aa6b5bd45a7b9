"""The callbacks config group: a callback from outside the package receives every hook in order; the older keys
map onto the built-in callbacks; a callback that raises stops the run by name and keeps finished episodes."""

from __future__ import annotations

import json
from collections import Counter

import pytest

from tea.callbacks.evidence import EvidenceImages
from tea.callbacks.progress import ProgressBar
from tea.callbacks.tracker import TrackerCallback
from tea.runtime.context import CallbackError
from tea.runtime.runner import Runner
from tea.runtime.app import main
from tea.runtime.runner import build_callbacks
from tests.callbacks.probe import Probe
from tests.conftest import compose_run_cfg


def test_probe_receives_every_hook_once_in_order(synth_split, tmp_path):
    out = tmp_path / "probe"
    # the default run's config (tea_agrivln, heuristic stand-in) on the shared synthetic split
    s = Runner(compose_run_cfg(synth_split, out, "+callbacks.probe._target_=tests.callbacks.probe.Probe")).run()
    ev = Probe.events
    hooks = Counter(h for h, _ in ev)
    assert ev[0] == ("on_run_start", None) and ev[-1] == ("on_run_end", None)
    assert hooks["on_run_start"] == 1 and hooks["on_run_end"] == 1
    assert hooks["on_episode_start"] == hooks["on_episode_end"] == s["count"] == 2
    assert hooks["on_step"] == s["agent_steps"] > 0  # once per agent step: the summary's step count
    for eid in ("farm_1", "village_1"):
        mine = [h for h, e in ev if e == eid]
        assert mine[0] == "on_episode_start" and mine[-1] == "on_episode_end"
        assert set(mine[1:-1]) == {"on_step"}
        assert len(mine) - 2 == json.loads((out / eid / "episode.json").read_text())["steps"]


def test_older_keys_map_onto_the_callbacks(synth_split, tmp_path):
    cfg = compose_run_cfg(synth_split, tmp_path / "x", "progress=false", "evidence.save=tea",
                          "evidence.max_per_episode=3", "tracker._target_=tests.runtime.test_run.CaptureTracker")
    cbs = build_callbacks(cfg)
    assert list(cbs) == ["progress", "evidence", "gt_metrics", "tracker", "topdown", "segmenter_health"]
    assert isinstance(cbs["progress"], ProgressBar) and cbs["progress"].enabled is False
    assert isinstance(cbs["evidence"], EvidenceImages) and (cbs["evidence"].save, cbs["evidence"].max) == ("tea", 3)
    assert isinstance(cbs["tracker"], TrackerCallback)
    assert type(cbs["tracker"].tracker.inner).__name__ == "CaptureTracker"
    assert build_callbacks(compose_run_cfg(synth_split, tmp_path / "y", "callbacks=none")) == {}
    off = build_callbacks(compose_run_cfg(synth_split, tmp_path / "z", "callbacks.evidence=null"))
    assert "evidence" not in off and "progress" in off
    both = build_callbacks(compose_run_cfg(synth_split, tmp_path / "w", "callbacks=[default,case_study]"))
    assert list(both)[-1] == "case_study"


def test_a_callback_off_writes_nothing_of_its_own(synth_split, tmp_path):
    out = tmp_path / "noev"
    Runner(compose_run_cfg(synth_split, out, "segmenter=zone", "evidence.save=tea", "callbacks.evidence=null",
                           "callbacks.gt_metrics=null")).run()
    assert (out / "farm_1" / "evaluate.json").exists()
    assert not list(out.glob("*/evidence")) and not list(out.glob("*/tea_metrics.json"))


@pytest.mark.parametrize("hook", ["on_step", "on_episode_start", "on_episode_end"])
def test_a_callback_that_raises_stops_the_run_by_name(synth_split, tmp_path, hook):
    out = tmp_path / hook
    cfg = compose_run_cfg(synth_split, out, "experiment=fixed", "+callbacks.boom._target_=tests.callbacks.probe.Boom",
                          f"+callbacks.boom.hook={hook}", "+callbacks.boom.episode_id=village_1")
    with pytest.raises(CallbackError, match=f"callback 'boom' failed in {hook}: ValueError: probe failure"):
        Runner(cfg).run()
    assert (out / "farm_1" / "evaluate.json").is_file()  # finished before: intact
    assert not (out / "village_1").exists() and not list(out.glob(".*tmp*"))
    s = json.loads((out / "summary.json").read_text())
    assert s["interrupted"] is True and s["count"] == 1
    with pytest.raises(SystemExit) as info:  # the app: exit 1 with the one line
        main(cfg)
    assert info.value.code == 1


def test_a_failing_writer_job_is_the_callbacks_failure(synth_split, tmp_path):
    out = tmp_path / "job"
    cfg = compose_run_cfg(synth_split, out, "experiment=fixed",
                          "+callbacks.disk._target_=tests.callbacks.probe.WriterJobBoom")
    with pytest.raises(CallbackError, match="callback 'disk' failed in a writer job: OSError: disk full"):
        Runner(cfg).run()
    assert not list(out.glob("*/evaluate.json")) and not list(out.glob(".*tmp*"))


def test_a_callback_that_does_not_build_is_a_preflight_error(synth_split, tmp_path):
    from tea.core.errors import PreflightError

    with pytest.raises(PreflightError, match="could not build callback 'nope'"):
        Runner(compose_run_cfg(synth_split, tmp_path / "n", "+callbacks.nope._target_=tests.callbacks.probe.Nope"))


def test_the_opt_in_case_study_figure(synth_split, tmp_path):
    out = tmp_path / "case"
    Runner(compose_run_cfg(synth_split, out, "segmenter=zone", "evidence.save=tea", "evidence.max_per_episode=2",
                           "callbacks=[default,case_study]", "callbacks.case_study.alarm_only=false")).run()
    assert (out / "case_study.png").stat().st_size > 10_000
