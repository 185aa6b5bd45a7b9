"""Hostile datasets (issue 28, item 6): out-of-range numbers, deep JSON, a FIFO, symlinks, a JPEG scan bomb. Each is
one episode's error (or one file's) naming the file and the rule, never a traceback or a hang; the others run."""

from __future__ import annotations

import io
import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from tea.core.errors import EpisodeError, PreflightError
from tea.core.frames import MAX_JPEG_SCANS, decode_frame
from tea.core.types import Frame
from tea.data import validate as V
from tea.data.a2a import load_dataset, load_ground_categories
from tea.runtime.runner import Runner
from tests.conftest import compose_run_cfg

DEEP = "[" * 100_000 + "]" * 100_000


def _set(ep: Path, name: str, text: str) -> None:
    (ep / name).write_text(text)


def _info(ep: Path, **kw) -> None:
    info = json.loads((ep / "info.json").read_text())
    info.update(kw)
    (ep / "info.json").write_text(json.dumps(info))


def scan_bomb(w: int = 64, h: int = 48, repeat: int = 200) -> bytes:
    """A progressive JPEG whose last scan is repeated ``repeat`` times: decodes, at ``repeat`` times the work."""
    from PIL import Image

    buf = io.BytesIO()
    rng = np.random.default_rng(0)
    Image.fromarray(rng.integers(0, 255, (h, w, 3), dtype=np.uint8)).save(buf, "JPEG", progressive=True, quality=90)
    data = buf.getvalue()
    last = data.rfind(b"\xff\xda")
    return data[:-2] + data[last:-2] * repeat + b"\xff\xd9"


# (name, mutation, offending file relative to the episode, message fragment)
CASES = [
    ("time 1e308", lambda ep: _set(ep, "label.json", json.dumps(
        [{"time_range": [0.0, 1e308], "action": "[FORWARD]"}, {"time_range": [1e308, 999], "action": "[STOP]"}])),
     "label.json", "out of range (times lie in [0, 999] s)"),
    ("time NaN", lambda ep: _set(ep, "label.json", '[{"time_range": [0.0, NaN], "action": "[STOP]"}]'),
     "label.json", "'time_range' must be finite"),
    ("length 1e308", lambda ep: _info(ep, length=1e308), "info.json", "'length' must be metres in (0, 10000]"),
    ("negative length", lambda ep: _info(ep, length=-3.5), "info.json", "or -1 (unknown), got -3.5"),
    ("deep info.json", lambda ep: _set(ep, "info.json", DEEP), "info.json", "JSON nested deeper than 64 levels"),
    ("deep label.json", lambda ep: _set(ep, "label.json", DEEP), "label.json", "JSON nested deeper than 64 levels"),
    ("huge label.json", lambda ep: _set(ep, "label.json", " " * (2 << 20) + "[]"), "label.json",
     "larger than the limit of 1,048,576 bytes"),
    ("FIFO info.json", lambda ep: ((ep / "info.json").unlink(), os.mkfifo(ep / "info.json")), "info.json",
     "not a regular file (a FIFO, socket or device)"),
    ("frames folder loops", lambda ep: (shutil.rmtree(ep / "frames"), os.symlink("frames", ep / "frames")), "frames",
     "symlink loop"),
    ("frame loops", lambda ep: ((ep / "frames" / "frame_0'4.jpg").unlink(),
                                os.symlink("frame_0'4.jpg", ep / "frames" / "frame_0'4.jpg")),
     "frames/frame_0'4.jpg", "symlink loop"),
    ("info.json leaves the episode", lambda ep: ((ep / "info.json").rename(ep.parent.parent / f"{ep.name}.json"),
                                                 os.symlink(ep.parent.parent / f"{ep.name}.json", ep / "info.json")),
     "info.json", "symlink leads outside the episode folder"),
    ("frames leave the episode", lambda ep: ((ep / "frames").rename(ep.parent.parent / f"frames-of-{ep.name}"),
                                             os.symlink(ep.parent.parent / f"frames-of-{ep.name}", ep / "frames")),
     "frames", "symlink leads outside the episode folder"),
]


@pytest.fixture
def split(tmp_path, copy_episode):
    root = tmp_path / "data"
    copy_episode("farm_1", root)
    copy_episode("village_1", root)
    return root


@pytest.mark.parametrize("name,mutate,rel,fragment", CASES, ids=[c[0] for c in CASES])
def test_a_hostile_episode_is_its_own_error(split, name, mutate, rel, fragment):
    bad = split / "farm_1"
    mutate(bad)
    target = bad / rel
    ds = load_dataset(split)
    assert ds.ids == ["village_1"], name  # the other episode runs
    (err,) = ds.errors
    assert err.path == target and fragment in err.reason, str(err)
    assert str(err).startswith(f"{target}: ")
    # the validator: the same verdict, the same words, no traceback
    rep = V.validate_dataset(split)
    assert rep.bad_episodes == [bad]
    assert f"{target}: {err.reason}" in [str(p) for p in rep.errors]


def test_symlinks_inside_the_episode_run(split):
    frames = split / "farm_1" / "frames"
    (frames / "frame_0'4.jpg").unlink()
    os.symlink("frame_0'2.jpg", frames / "frame_0'4.jpg")  # a repeated frame, linked
    assert load_dataset(split).ids == ["farm_1", "village_1"]
    assert not V.validate_dataset(split).errors


def test_unknown_length_convention_and_range(split):
    _info(split / "farm_1", length=-1)
    _info(split / "village_1", length=0)
    assert load_dataset(split).ids == ["farm_1", "village_1"]


def test_deep_ground_file_is_that_files_error(split, capsys):
    (split / "ground_categories.json").write_text(DEEP)
    with pytest.raises(EpisodeError, match="ground_categories.json: JSON nested deeper than 64 levels"):
        load_ground_categories(split / "ground_categories.json")
    assert V.main([str(split), "--no-frames"]) == 1
    assert f"{split / 'ground_categories.json'}: JSON nested deeper than 64 levels" in capsys.readouterr().out
    with pytest.raises(PreflightError, match="ground_categories.json: JSON nested deeper"):
        Runner(compose_run_cfg(split, split.parent / "run", "experiment=random", name="deep")).run()


def test_a_scan_bomb_is_refused_before_decoding(split, tmp_path):
    bomb = scan_bomb()
    assert bomb.count(b"\xff\xda") > MAX_JPEG_SCANS
    f = tmp_path / "bomb.jpg"
    f.write_bytes(bomb)
    with pytest.raises(EpisodeError, match=r"JPEG with \d+ scans, more than the 32 .*not decoded"):
        decode_frame(f)
    with pytest.raises(EpisodeError, match="scans"):
        Frame.from_file(f)
    # a real progressive JPEG (10 scans) passes
    good = scan_bomb(repeat=0)
    (tmp_path / "good.jpg").write_bytes(good)
    assert decode_frame(tmp_path / "good.jpg").shape == (48, 64, 3)

    # in a dataset: the validator names it; the run reports it for its episode only
    frame = split / "farm_1" / "frames" / "frame_0'6.jpg"
    frame.write_bytes(bomb)
    rep = V.validate_dataset(split)
    (p,) = rep.errors
    assert p.path == frame and "scans" in p.reason
    s = Runner(compose_run_cfg(split, tmp_path / "run", "experiment=tea_agrivln", "segmenter=zone",
                               name="bomb")).run()
    assert s["count"] == 1
    (e,) = s["errors"]
    assert e["episode"] == "farm_1" and e["path"] == str(frame) and "scans" in e["reason"]


def test_a_dataset_of_hostile_episodes_runs_the_good_one(tmp_path, copy_episode):
    """Every case at once in one split: the run starts, skips each before the first episode, scores the good one."""
    root = tmp_path / "data"
    copy_episode("village_1", root)
    for i, (_name, mutate, _rel, _frag) in enumerate(CASES, start=1):
        mutate(copy_episode(f"farm_{i}", root))
    s = Runner(compose_run_cfg(root, tmp_path / "run", "experiment=random", name="hostile")).run()
    assert s["count"] == 1 and len(s["skipped"]) == len(CASES)
