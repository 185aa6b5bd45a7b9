"""tea-report rerun: one .rrd per episode that the Rerun SDK reads back, with the frames on the tick timeline, the
actions, subtask states, TEA's S+ / S- / alarm and, for closed-loop runs, the top-down pose and path."""

import json
import shutil
from collections import Counter

import pytest

rr = pytest.importorskip("rerun", reason="needs the [viewer] extra (rerun-sdk)")

from tea.report.cli import main as report_main  # noqa: E402
from tea.report.episodes import read_steps  # noqa: E402


def entity_rows(path):
    """entity path -> rows logged, read back through the SDK's RRD reader."""
    reader = rr.chunk.RrdReader(str(path))
    assert [s.application_id for s in reader.recordings()] == ["tea-agrivln"]
    assert [s.application_id for s in reader.blueprints()] == ["tea-agrivln"]  # the layout the viewer opens with
    rows = Counter()
    for chunk in reader.stream().to_chunks():
        rows[chunk.entity_path] += chunk.num_rows
    return rows


def test_an_episode_recording_holds_every_step(tea_run_dir, tmp_path, capsys):
    out = tmp_path / "rrd"
    assert report_main(["rerun", str(tea_run_dir), "--episode", "farm_1", "--out", str(out)]) == 0
    assert "farm_1:" in capsys.readouterr().out
    assert sorted(p.name for p in out.iterdir()) == ["farm_1.rrd"]
    steps = read_steps(tea_run_dir / "farm_1")
    rows = entity_rows(out / "farm_1.rrd")
    n = len(steps)
    assert rows["/camera/frame"] == n and rows["/camera/zone"] == n  # a frame per step, the zone over it
    assert rows["/action/predicted"] == n and rows["/action/label"] == n and rows["/subtasks/state"] == n
    assert rows["/action/code/predicted"] == n
    tea_steps = sum(1 for s in steps if s.get("s_minus") is not None)
    assert tea_steps and rows["/tea/s_plus"] == rows["/tea/s_minus"] == rows["/tea/alarm"] == tea_steps
    assert rows["/tea/rethink"] == sum(1 for s in steps if s.get("rethink"))
    evidence = len(list((tea_run_dir / "farm_1" / "evidence").glob("*/map.png")))
    assert evidence and rows["/tea/overlay"] == rows["/tea/overlay/zone"] == evidence  # the map, the zone over it
    assert not any(k.startswith("/world") for k in rows)  # an open-loop run has no top-down view


def test_closed_loop_episodes_get_the_pose_and_path(tea_run_dir, tmp_path):
    run = tmp_path / "run"
    shutil.copytree(tea_run_dir, run, ignore=shutil.ignore_patterns("rerun", "report"))
    n = len(read_steps(run / "farm_1"))
    poses = [[0.1 * i, 0.0, 90.0] for i in range(n + 1)]
    (run / "farm_1" / "trajectory.json").write_text(json.dumps(
        {"poses": poses, "gt_path": [[0, 0], [5, 0]], "goal": [5.0, 0.0]}))
    assert report_main(["rerun", str(run), "--episode", "farm_1"]) == 0
    rows = entity_rows(run / "rerun" / "farm_1.rrd")  # the default: RUN/rerun/ID.rrd
    assert rows["/world/pose"] == rows["/world/path"] == n and rows["/world/gt_path"] == 1 and rows["/world/goal"] == 1
    # what the agent saw was rendered by the simulator, not the dataset's frames: only the saved evidence images
    evidence = len(list((run / "farm_1" / "evidence").glob("*/image.jpg")))
    assert evidence and rows["/camera/frame"] == rows["/camera/zone"] == evidence < n
    assert "/action/label" not in rows and "/action/code/label" not in rows


def test_an_unknown_episode_is_one_line_and_exit_2(tea_run_dir, tmp_path, capsys):
    assert report_main(["rerun", str(tea_run_dir), "--episode", "nope_9", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "no finished episode nope_9" in err and len(err.strip().splitlines()) == 1
