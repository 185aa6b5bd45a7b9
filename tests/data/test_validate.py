"""The validator: a corpus of broken episodes, each with its message asserted, plus dataset-level checks."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from tea.data import a2a, validate as V
from tea.data.a2a import EpisodeError, load_episode
from tea.data.validate import Problem, main, validate_dataset, validate_episode

# --------------------------------------------------------------------------- mutation helpers


def _json(path: Path, obj) -> None:
    path.write_text(json.dumps(obj, indent=2))


def _info(ep: Path) -> dict:
    return json.loads((ep / "info.json").read_text())


def _labels(ep: Path) -> list:
    return json.loads((ep / "label.json").read_text())


def set_info(**changes):
    def mutate(ep):
        d = _info(ep)
        for k, v in changes.items():
            if v is DROP:
                d.pop(k)
            else:
                d[k] = v
        _json(ep / "info.json", d)

    return mutate


def edit_labels(fn):
    def mutate(ep):
        _json(ep / "label.json", fn(_labels(ep)))

    return mutate


def write_text(rel: str, text: str):
    def mutate(ep):
        (ep / rel).write_text(text)

    return mutate


def write_bytes(rel: str, data_fn):
    def mutate(ep):
        p = ep / rel
        p.write_bytes(data_fn(p))

    return mutate


def remove(rel: str):
    def mutate(ep):
        p = ep / rel
        shutil.rmtree(p) if p.is_dir() else p.unlink()

    return mutate


def jpeg(w: int, h: int) -> bytes:
    return cv2.imencode(".jpg", np.zeros((h, w, 3), np.uint8))[1].tobytes()


def png(w: int, h: int) -> bytes:
    return cv2.imencode(".png", np.zeros((h, w, 3), np.uint8))[1].tobytes()


DROP = object()
F0 = "frames/frame_0'0.jpg"
F3 = "frames/frame_0'6.jpg"  # tick 3, needed (label stop is tick 15)


def seg(i, **kw):
    def fn(labels):
        labels[i].update(kw)
        return labels

    return fn


# A2A's own format (strict: dataset.strict=true, tea-validate --strict): what other groups publish is refused too.
# (kind, mutation, offending path relative to the episode, expected message fragments, reader also rejects?)
CORPUS = [
    ("info missing", remove("info.json"), "info.json", ["missing file"], True),
    ("info invalid json", write_text("info.json", '{\n  "episode_id": "farm_1",\n  "length": 6.5,,\n}'),
     "info.json", ["invalid JSON at line 3 column 17", "Expecting property name"], True),
    ("info not utf8", write_bytes("info.json", lambda p: b'{"episode_id": "\xff"}'), "info.json", ["not UTF-8"], True),
    ("info not object", write_text("info.json", "[1, 2]"), "info.json", ["expected a JSON object, got list"], True),
    ("info missing key", set_info(instruction=DROP), "info.json", ["missing required key 'instruction'"], True),
    ("length not number", set_info(length="6.5 m"), "info.json", ["'length' must be a number, got '6.5 m'"], True),
    ("length is bool", set_info(length=True), "info.json", ["'length' must be a number, got True"], True),
    ("length NaN", write_text("info.json", '{"episode_id": "farm_1", "instruction": "go", "length": NaN}'),
     "info.json", ["'length' must be finite"], True),
    ("empty instruction", set_info(instruction="  "), "info.json", ["'instruction' is empty"], True),
    ("id wrong type", set_info(episode_id=12), "info.json", ["'episode_id' must be a non-empty string, got 12"], True),
    ("id mismatch", set_info(episode_id="farm_2"), "info.json",
     ["episode_id 'farm_2' does not match folder name 'farm_1'"], True),
    ("label missing", remove("label.json"), "label.json", ["missing file"], True),
    ("label invalid json", write_text("label.json", '[{"time_range": [0.0, 999], "action": "[STOP]"}'),
     "label.json", ["invalid JSON at line 1 column 48"], True),
    ("label not list", write_text("label.json", '{"time_range": [0, 999]}'), "label.json",
     ["expected a JSON list of segments, got dict"], True),
    ("label empty", write_text("label.json", "[]"), "label.json", ["no segments"], True),
    ("segment not object", edit_labels(lambda L: L[:1] + ["[FORWARD]"] + L[1:]), "label.json",
     ["segments[1]: expected an object, got str"], True),
    ("segment missing action", edit_labels(lambda L: [{"time_range": L[0]["time_range"]}] + L[1:]),
     "label.json", ["segments[0]: missing key 'action'"], True),
    ("unknown action", edit_labels(seg(1, action="[JUMP]")), "label.json",
     ["segments[1]: unknown action '[JUMP]'", "[WAIT]"], True),
    ("lowercase action", edit_labels(seg(1, action="forward")), "label.json", ["unknown action 'forward'"], True),
    ("time_range three numbers", edit_labels(seg(2, time_range=[1.3, 2.0, 2.4])), "label.json",
     ["segments[2]: 'time_range' must be a list of two numbers"], True),
    ("time_range strings", edit_labels(seg(2, time_range=["1.3", "2.4"])), "label.json",
     ["segments[2]: 'time_range' must be a list of two numbers"], True),
    ("negative start", edit_labels(seg(0, time_range=[-0.4, 0.6])), "label.json",
     ["segments[0]: negative start time -0.4"], True),
    ("gap", edit_labels(seg(2, time_range=[1.4, 2.4])), "label.json",
     ["segments[2] starts at 1.4 but segments[1] ends at 1.3", "gap"], True),
    ("overlap", edit_labels(seg(2, time_range=[1.2, 2.4])), "label.json",
     ["segments[2] starts at 1.2 but segments[1] ends at 1.3", "overlap"], True),
    ("unordered segments", edit_labels(lambda L: [L[0], L[2], L[1]] + L[3:]), "label.json",
     ["segments[1] starts at 1.3 but segments[0] ends at 0.6"], True),
    ("start not before end", edit_labels(lambda L: L[:1] + [{"time_range": [0.6, 0.6], "action": "[FORWARD]"}] + L[1:]),
     "label.json", ["segments[1]: start 0.6 is not before end 0.6"], True),
    ("last not stop", edit_labels(seg(-1, action="[FORWARD]")), "label.json",
     ["last segment is '[FORWARD]', expected '[STOP]'"], True),
    ("last not 999", edit_labels(seg(-1, time_range=[3.0, 20.0])), "label.json",
     ["last segment ends at 20, expected 999"], True),
    ("frames folder missing", remove("frames"), "frames", ["missing frames folder"], True),
    ("frames missing", lambda ep: [(ep / f"frames/frame_{s}.jpg").unlink() for s in ("1'0", "1'2", "1'4", "2'4")],
     "frames", ["missing 4 of 16 frames needed up to the label stop t=3 s",
                "frame_1'0.jpg..frame_1'4.jpg, frame_2'4.jpg"], True),
    ("last needed frame missing", remove("frames/frame_3'0.jpg"), "frames",
     ["missing 1 of 16 frames", "(last needed frame_3'0.jpg): frame_3'0.jpg"], True),
    ("wrong size", write_bytes(F3, lambda p: jpeg(320, 180)), F3, ["frame size 320x180, expected 640x360"], False),
    ("portrait frame", write_bytes(F3, lambda p: jpeg(360, 640)), F3, ["frame size 360x640, expected 640x360"], False),
    ("not jpeg", write_bytes(F3, lambda p: png(640, 360)), F3, ["not JPEG data"], False),
    ("empty frame", write_bytes(F0, lambda p: b""), F0, ["empty file"], False),
    ("truncated jpeg", write_bytes(F3, lambda p: p.read_bytes()[:500]), F3,
     ["truncated JPEG (no end-of-image marker)"], False),
    ("undecodable jpeg", write_bytes(F3, lambda p: b"\xff\xd8" + b"\x00" * 100 + b"\xff\xd9"), F3,
     ["damaged JPEG (no frame header before the image data)"], False),
    ("odd tenths frame name", write_bytes("frames/frame_1'3.jpg", lambda p: jpeg(640, 360)), "frames/frame_1'3.jpg",
     ["bad frame name", "not on the 0.2 s grid"], True),
    ("two frames one tick", write_bytes("frames/frame_01'0.jpg", lambda p: jpeg(640, 360)), "frames/frame_1'0.jpg",
     ["same tick as frame_01'0.jpg"], True),
]


def test_corpus_is_large_enough():
    assert len({kind for kind, *_ in CORPUS}) >= 15


@pytest.mark.parametrize("kind,mutate,rel,fragments,reader_rejects", CORPUS, ids=[c[0] for c in CORPUS])
def test_broken_episode(copy_episode, kind, mutate, rel, fragments, reader_rejects):
    ep = copy_episode("farm_1")
    assert validate_episode(ep, strict=True) == []  # the copy starts good
    mutate(ep)
    problems = [p for p in validate_episode(ep, strict=True) if p.level == V.ERROR]
    target = ep / rel
    hits = [p for p in problems if p.path == target and all(f in p.reason for f in fragments)]
    assert hits, f"{kind}: expected {fragments} on {rel}, got {[str(p) for p in problems]}"
    assert str(hits[0]) == f"{target}: {hits[0].reason}"
    if reader_rejects:
        # The reader raises the same message (it shares the checks), on the same file.
        with pytest.raises(EpisodeError) as ei:
            load_episode(ep, check_frames=True)
        assert ei.value.path == target and all(f in ei.value.reason for f in fragments), str(ei.value)
    else:
        load_episode(ep, check_frames=True)  # decoding problems are the validator's alone


def test_bad_folder_names(copy_episode, tmp_path):
    root = tmp_path / "data"
    for name, frag in [("orchard_1", "unknown scene 'orchard'"), ("farm1", "is not of the form {scene}_{n}"),
                       ("farm_01", "without leading zeros"), ("farm_0", "positive integer")]:
        ep = copy_episode(name, root)
        msgs = [str(p) for p in validate_episode(ep, strict=True)]
        assert any(m.startswith(f"{ep}: ") and frag in m for m in msgs), msgs
        with pytest.raises(EpisodeError, match=frag.replace("{", r"\{").replace("}", r"\}").replace("(", r"\(")):
            load_episode(ep)
    assert [p.level for p in validate_episode(root / "orchard_1")] == [V.WARNING]  # by default: its own scene


def test_several_problems_in_one_episode_are_all_reported(copy_episode):
    ep = copy_episode("farm_1")
    set_info(length=DROP, instruction=3)(ep)
    edit_labels(lambda L: [seg for seg in L if seg["action"] != "[LEFT ROTATE]"] + [{"time_range": [9, 8], "action": "x"}])(ep)
    write_bytes(F3, lambda p: jpeg(10, 10))(ep)
    reasons = [p.reason for p in validate_episode(ep, strict=True)]
    assert "missing required key 'length'" in reasons
    assert "'instruction' must be a string, got int" in reasons
    assert any("segments[2] starts at 2.4 but segments[1] ends at 1.3" in r for r in reasons)
    assert any("segments[4]: unknown action 'x'" in r for r in reasons)
    assert any("frame size 10x10" in r for r in reasons)


def test_warnings_do_not_fail(copy_episode, tmp_path, capsys):
    ep = copy_episode("farm_1")
    (ep / "frames" / "Thumbs.db").write_bytes(b"x")
    edit_labels(seg(0, time_range=[0.2, 0.6]))(ep)
    ps = validate_episode(ep)
    assert {p.level for p in ps} == {V.WARNING}
    assert any(p.kind == a2a.W_IGNORED and "Thumbs.db" in p.reason and p.path.name == "frames" for p in ps)
    assert any(p.kind == a2a.W_FIRST_START and "first segment starts at 0.2 s" in p.reason for p in ps)
    assert main([str(tmp_path / "data")]) == 0
    out = capsys.readouterr().out
    assert f"warning: {a2a.W_IGNORED}: 1 episode(s): farm_1" in out
    assert out.strip().endswith("1 episodes, 0 with problems, 2 warnings")
    assert main([str(tmp_path / "data"), "--strict"]) == 1


# --------------------------------------------------------------------------- datasets and the CLI


def test_dataset_with_broken_episodes_reports_and_continues(copy_episode, tmp_path, capsys):
    root = tmp_path / "data"
    for name in ("farm_1", "farm_2", "village_2", "village_10"):
        copy_episode(name, root)
    remove("info.json")(root / "farm_2")
    write_bytes(F3, lambda p: jpeg(320, 180))(root / "village_10")
    (root / "README.txt").write_text("not an episode")  # files in root are ignored

    rc = main([str(root), "--strict"])
    out = capsys.readouterr().out.splitlines()
    assert rc == 1
    assert f"{root / 'farm_2' / 'info.json'}: missing file" in out
    assert f"{root / 'village_10' / F3}: frame size 320x180, expected 640x360" in out
    assert out[-1] == "4 episodes, 2 with problems"
    assert main([str(root), "--no-frames", "--strict"]) == 1
    assert capsys.readouterr().out.splitlines()[-1] == "4 episodes, 1 with problems"
    assert main([str(root), "--size", "320x180", "--scene", "village", "--limit", "1", "--strict"]) == 1
    assert "frame size 640x360, expected 320x180" in capsys.readouterr().out  # village_2 is 640x360
    assert main([str(root)]) == 1  # by default the other size is resized: one warning for the episode
    out = capsys.readouterr().out.splitlines()
    assert [line for line in out if "village_10" in line] == [
        f"{root / 'village_10' / 'frames'}: warning: frames of 320x180 (e.g. frame_0'6.jpg): resized to 640x360 "
        "when read (dataset.frame_size)"]


def test_crash_in_one_episode_does_not_stop_the_run(copy_episode, tmp_path, monkeypatch):
    root = tmp_path / "data"
    copy_episode("farm_1", root)
    copy_episode("farm_2", root)
    real = V.check_episode

    def flaky(path, *a, **kw):
        if path.name == "farm_1":
            raise RuntimeError("boom")
        return real(path, *a, **kw)

    monkeypatch.setattr(V, "check_episode", flaky)
    rep = validate_dataset(root)
    assert [str(p) for p in rep.problems] == [f"{root / 'farm_1'}: internal error while checking: RuntimeError: boom"]
    assert rep.episodes[root / "farm_2"] == []


def test_duplicate_ids(copy_episode, tmp_path):
    root = tmp_path / "data"
    copy_episode("farm_1", root)
    copy_episode("farm_2", root)
    set_info(episode_id="farm_1")(root / "farm_2")
    assert not validate_dataset(root, decode=False).errors  # by default the folder name is the id
    rep = validate_dataset(root, decode=False, strict=True)
    msgs = [str(p) for p in rep.errors]
    assert f"{root / 'farm_1' / 'info.json'}: duplicate episode_id 'farm_1' (also claimed by farm_2)" in msgs
    assert f"{root / 'farm_2' / 'info.json'}: duplicate episode_id 'farm_1' (also claimed by farm_1)" in msgs
    assert len(rep.bad_episodes) == 2


def test_empty_and_missing_root(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    assert main([str(tmp_path / "empty")]) == 1
    out = capsys.readouterr().out.splitlines()
    assert out == [f"{tmp_path / 'empty'}: no episodes found", "0 episodes, 0 with problems, 1 dataset-level"]
    assert main([str(tmp_path / "nope")]) == 1
    assert f"{tmp_path / 'nope'}: dataset root does not exist" in capsys.readouterr().out


def test_selection_and_unknown_ids(copy_episode, tmp_path, capsys):
    root = tmp_path / "data"
    copy_episode("farm_1", root)
    copy_episode("orchard_1", root)  # bad name: reported without a selection, outside any selection
    rep = validate_dataset(root, decode=False, strict=True)
    assert [p.reason for p in rep.errors] == ["unknown scene 'orchard' in folder name 'orchard_1' (expected one of "
                                              "farm, greenhouse, forest, mountain, garden, village)"]
    rep = validate_dataset(root, ids=["farm_1", "farm_9"], decode=False)
    assert [str(p) for p in rep.problems] == [f"{root / 'farm_9'}: requested episode not found"]
    assert main([str(root), "--scene", "orchard", "--strict"]) == 2


def test_ground_file_problems(copy_episode, tmp_path):
    root = tmp_path / "data"
    copy_episode("farm_1", root)
    _json(root / "ground_categories.json", {"farm_1": "gravel"})
    rep = validate_dataset(root, decode=False)
    assert [str(p) for p in rep.errors] == [
        f"{root / 'ground_categories.json'}: unknown ground category 'gravel' for 'farm_1' "
        "(expected one of paved_road, dirt, meadow, sparse_plant)"
    ]
    _json(root / "ground_categories.json", {"farm_1": "dirt", "farm_7": "meadow"})
    rep = validate_dataset(root, decode=False)
    assert rep.errors == [] and [p.reason for p in rep.warnings] == ["1 entries for episodes not in the dataset: farm_7"]


def test_problem_str():
    assert str(Problem(Path("a/b.json"), "bad")) == "a/b.json: bad"
    assert str(Problem(Path("a"), "odd", V.WARNING)) == "a: warning: odd"


def test_size_option_parsing():
    assert V._parse_size("640x360") == (640, 360)
    with pytest.raises(SystemExit):
        V.build_parser().parse_args(["root", "--size", "640by360"])


def test_python_dash_m(copy_episode, tmp_path):
    root = tmp_path / "data"
    copy_episode("garden_3", root)
    r = subprocess.run([sys.executable, "-m", "tea.data.validate", str(root)], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr
    assert r.stdout.strip() == "1 episodes, 0 with problems"


def test_cli_id_selection(copy_episode, tmp_path, capsys):
    root = tmp_path / "data"
    copy_episode("farm_1", root)
    copy_episode("farm_2", root)
    remove("label.json")(root / "farm_2")
    assert main([str(root), "--id", "farm_1"]) == 0
    assert capsys.readouterr().out.strip() == "1 episodes, 0 with problems"
    assert main([str(root), "--id", "farm_2", "--no-frames"]) == 1
    out = capsys.readouterr().out.splitlines()
    assert out == [f"{root / 'farm_2' / 'label.json'}: missing file", "1 episodes, 1 with problems"]
