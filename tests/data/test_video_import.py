"""tea-import: camera videos at any rate -> A2A episodes on the 0.2 s grid, each tick the frame shown at its time."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from tea.data import validate as V
from tea.data.a2a import load_dataset
from tea.data.video_import import main, import_video, ticks_of
from tea.runtime.runner import Runner
from tests.conftest import compose_run_cfg


def colour_of(i: int) -> tuple[int, int, int]:
    """Frame i's colour: its decimal digits as levels 40, 60, ..., 220 in B, G, R (robust to JPEG and resizing)."""
    return (40 + (i % 10) * 20, 40 + (i // 10 % 10) * 20, 40 + (i // 100) * 20)


def index_of(img: np.ndarray) -> int:
    b, g, r = (int(round((float(c) - 40) / 20)) for c in img[img.shape[0] // 2, img.shape[1] // 2])
    return b + 10 * g + 100 * r


def make_video(path: Path, fps: float, seconds: float = 10.0, size=(320, 240)) -> Path:
    w = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), fps, size)
    assert w.isOpened()
    for i in range(int(round(seconds * fps))):
        w.write(np.full((size[1], size[0], 3), colour_of(i), np.uint8))
    w.release()
    return path


def shown_at(t_ms: int, fps: float) -> int:
    """The frame on screen at t for a constant-rate video: the last i with i / fps <= t."""
    return int(np.floor(t_ms * fps / 1000 + 1e-9))


@pytest.fixture(scope="module")
def videos(tmp_path_factory):
    d = tmp_path_factory.mktemp("videos")
    return {fps: make_video(d / f"walk_{fps:g}fps.avi", fps) for fps in (14.3, 30.0)}


def test_ticks_follow_timestamps_at_any_rate():
    for fps in (14.3, 25.0, 30.0, 60.0, 7.0):
        n = int(round(10 * fps))
        ticks = list(ticks_of(((i * 1000 / fps, i) for i in range(n)), fps))
        assert [k for k, _ in ticks] == list(range(50)), fps  # 10 s: t = 0 .. 9.8, none twice, none skipped
        assert [i for _, i in ticks] == [shown_at(200 * k, fps) for k in range(50)], fps
    # a variable rate: the frame shown is the last one with a timestamp <= t
    ts = [0, 150, 180, 650, 700, 1010]
    assert [i for _, i in ticks_of(((t, j) for j, t in enumerate(ts)), 30.0)] == [0, 2, 2, 2, 4, 4]  # ends at 1043 ms


def test_import_two_videos(videos, tmp_path, capsys):
    root = tmp_path / "mine"
    (root / "garden_1").mkdir(parents=True)  # an existing episode: numbering continues, it is never touched
    (root / "garden_1" / "keep.txt").write_text("mine")
    assert main([str(videos[14.3]), str(videos[30.0]), "--out", str(root), "--place", "garden", "--no-progress"]) == 0
    assert (root / "garden_1" / "keep.txt").read_text() == "mine" and len(list((root / "garden_1").iterdir())) == 1
    assert sorted(p.name for p in root.iterdir()) == ["garden_1", "garden_2", "garden_3"]  # no temp folder left
    for name, fps in (("garden_2", 14.3), ("garden_3", 30.0)):
        frames = sorted((root / name / "frames").iterdir())
        assert len(frames) == 50, name
        for k in range(50):
            f = root / name / "frames" / f"frame_{2 * k // 10}'{2 * k % 10}.jpg"
            img = cv2.imread(str(f))
            assert img.shape == (360, 640, 3)
            assert index_of(img) == shown_at(200 * k, fps), (name, k)
        info = json.loads((root / name / "info.json").read_text())
        assert info["episode_id"] == name and info["length"] == -1
    # the validator names exactly what is left to fill in
    rep = V.validate_dataset(root, ids=["garden_2", "garden_3"])
    assert sorted((p.path.name, p.reason.split(":")[0]) for p in rep.errors) == sorted(
        [("info.json", "'instruction' is still tea-import's placeholder"),
         ("label.json", "still tea-import's template")] * 2)


def test_filled_in_it_validates_and_runs(videos, tmp_path):
    root = tmp_path / "mine"
    ep = import_video(videos[30.0], root, "garden", progress=False).episode
    info = json.loads((ep / "info.json").read_text())
    info["instruction"] = "Walk along the bed and stop at the water butt."
    (ep / "info.json").write_text(json.dumps(info))
    (ep / "label.json").write_text(json.dumps([
        {"time_range": [0.0, 1.0], "action": "[WAIT]"}, {"time_range": [1.0, 7.4], "action": "[FORWARD]"},
        {"time_range": [7.4, 999], "action": "[STOP]"}]))
    assert V.main([str(root)]) == 0
    s = Runner(compose_run_cfg(root, tmp_path / "run", "experiment=oracle", name="mine")).run()
    assert s["count"] == 1 and s["SR"] == 1.0 and s["breakdown"]["scene"]["garden"]["count"] == 1


def test_ctrl_c_leaves_no_partial_episode(videos, tmp_path):
    root = tmp_path / "mine"
    import_video(videos[14.3], root, "farm", progress=False)

    def interrupt(k):
        if k == 20:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        import_video(videos[30.0], root, "farm", progress=False, on_tick=interrupt)
    assert sorted(p.name for p in root.iterdir()) == ["farm_1"]
    assert load_dataset(root, check_frames=False).errors  # farm_1 is a template still, but whole
    assert len(list((root / "farm_1" / "frames").iterdir())) == 50


def test_bad_input_is_one_line(tmp_path, capsys):
    (tmp_path / "not_a_video.avi").write_text("nope")
    assert main([str(tmp_path / "not_a_video.avi"), "--out", str(tmp_path / "r"), "--place", "farm"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not_a_video.avi" in err
    assert main([str(tmp_path / "x.avi"), "--out", str(tmp_path / "r"), "--place", "../x"]) == 2
