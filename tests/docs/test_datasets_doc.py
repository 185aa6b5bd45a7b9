"""docs/datasets.md's worked example, step by step: the video it imports is made here (10 s at 14.3 fps, each frame
a colour encoding its index), and every claim of the example is checked."""

from __future__ import annotations

import json
import re
from pathlib import Path

import cv2

from tea.data import validate as V
from tea.data.video_import import main as tea_import
from tea.runtime.runner import Runner
from tests.conftest import compose_run_cfg
from tests.data.test_video_import import index_of, make_video

DOC = Path(__file__).resolve().parents[2] / "docs" / "datasets.md"


def test_worked_example(tmp_path, capsys, monkeypatch):
    doc = DOC.read_text()
    monkeypatch.chdir(tmp_path)
    make_video(tmp_path / "walk.avi", 14.3)
    assert tea_import(["walk.avi", "--out", "mine", "--place", "garden", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert out.splitlines()[0] == "mine/garden_1: 50 frames (10 s) from walk.avi at 14.3 fps"
    assert out.splitlines()[0] in doc
    frames = sorted(p.name for p in Path("mine/garden_1/frames").iterdir())
    assert len(frames) == 50 and "frame_0'0.jpg\nframe_0'2.jpg\nframe_0'4.jpg" in doc
    # the frame on screen at each tick, as the doc says
    for name, index in (("frame_0'2.jpg", 2), ("frame_0'4.jpg", 5), ("frame_9'8.jpg", 140)):
        assert index_of(cv2.imread(f"mine/garden_1/frames/{name}")) == index
        assert f"`{name}` {'is source frame' if index == 2 else 'frame'} {index}" in doc

    # step 2: what is left to fill in, the two lines of the doc
    assert V.main(["mine"]) == 1
    lines = [line for line in capsys.readouterr().out.splitlines() if line.startswith("mine/")]
    documented = [line.strip() for line in doc.splitlines() if line.strip().startswith("data/mine/garden_1/")]
    assert len(documented) == 2 and [re.sub(r"^mine/", "data/mine/", line) for line in lines] == documented

    # filled in: the label.json of the doc validates, and a run scores it
    info = json.loads(Path("mine/garden_1/info.json").read_text())
    info["instruction"] = "Walk along the bed, turn left at the shed and stop at the water butt."
    Path("mine/garden_1/info.json").write_text(json.dumps(info))
    label = doc.split("```json\n")[1].split("```")[0]
    Path("mine/garden_1/label.json").write_text(label)
    assert V.main(["mine"]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == "1 episodes, 0 with problems"
    s = Runner(compose_run_cfg(tmp_path / "mine", tmp_path / "run", "experiment=oracle", name="mine")).run()
    assert s["count"] == 1 and s["SR"] == 1.0
