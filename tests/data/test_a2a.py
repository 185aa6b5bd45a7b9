"""The A2A reader: episode parsing, float-safe times, ground categories, selection and sorting."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tea.data.a2a import (
    Dataset,
    EpisodeError,
    label_problems,
    list_frames,
    load_dataset,
    load_episode,
    load_ground_categories,
    parse_episode_dir_name,
)
from tea.data.writer import write_episode
from tea.core.types import SCENES, LabelSpan, WAIT
from tests.conftest import blank_frames

from .conftest import GOOD_LABELS


def _ds(root: Path, names, copy_episode) -> Path:
    for n in names:
        copy_episode(n, root)
    return root


# --------------------------------------------------------------------------- one episode


def test_load_good_episode(copy_episode):
    ep_dir = copy_episode("farm_1")
    ep = load_episode(ep_dir, check_frames=True)
    assert (ep.episode_id, ep.scene, ep.length, ep.path, ep.ground) == ("farm_1", "farm", 6.5, ep_dir, None)
    assert ep.instruction.startswith("Walk along")
    assert ep.labels == GOOD_LABELS
    assert ep.labels[0].action == WAIT
    assert ep.label_stop_time == 3.0 and ep.label_stop_tick == 15
    assert sorted(ep.frames) == list(range(18))
    assert ep.frames[15] == ep_dir / "frames" / "frame_3'0.jpg"
    assert ep.load_frame(15).shape == (360, 640, 3)  # frames decode on demand only


def test_error_str_format(tmp_path):
    e = EpisodeError(tmp_path / "x.json", "missing file")
    assert str(e) == f"{tmp_path / 'x.json'}: missing file" and isinstance(e, ValueError)
    assert e.path == tmp_path / "x.json" and e.reason == "missing file"


def test_unknown_info_keys_kept_in_extra(tmp_path):
    d = write_episode(tmp_path, "village_12", "go", 14.2, GOOD_LABELS, frames=blank_frames(15),
                      extra_info={"MIa": "wrong a", "MIn": "wrong n", "MIv": "wrong v", "note": 1})
    ep = load_episode(d)
    assert ep.extra == {"MIa": "wrong a", "MIn": "wrong n", "MIv": "wrong v", "note": 1}


@pytest.mark.parametrize("length", [0.0, -1.0, 0])
def test_unknown_length_allowed(tmp_path, length):
    d = write_episode(tmp_path, "forest_1", "go", length, GOOD_LABELS)
    assert load_episode(d).length == float(length)


def test_float_safe_times(tmp_path):
    # Label stop at 12.4 s: tick 62, frame_12'4.jpg. 12.4 / 0.2 is 61.99999... in floats.
    labels = (LabelSpan(0.0, 0.6, WAIT), LabelSpan(0.6, 12.4, "[FORWARD]"), LabelSpan(12.4, 999, "[STOP]"))
    d = write_episode(tmp_path, "garden_2", "go", 9.0, labels, frames=blank_frames(62, h=8, w=8))
    ep = load_episode(d, check_frames=True)
    assert ep.label_stop_tick == 62 and ep.frames[62].name == "frame_12'4.jpg"
    assert ep.labels[1].end_ms == 12400
    (d / "frames" / "frame_12'4.jpg").unlink()
    with pytest.raises(EpisodeError, match=r"missing 1 of 63 frames .* t=12.4 s .*frame_12'4.jpg"):
        load_episode(d, check_frames=True)
    assert 62 not in load_episode(d).frames  # without check_frames the reader still loads


def test_contiguity_compared_in_ms():
    # 0.1 + 0.2 != 0.3 in floats; the segments still join (rounded to 3 decimals).
    labels = [{"time_range": [0.0, 0.1 + 0.2], "action": "[FORWARD]"}, {"time_range": [0.3, 999], "action": "[STOP]"}]
    assert label_problems(labels) == []
    labels[1]["time_range"][0] = 0.3004  # rounds to 0.300: still contiguous
    assert label_problems(labels) == []
    labels[1]["time_range"][0] = 0.302
    assert "gap" in label_problems(labels)[0]


def test_stop_allowed_elsewhere_and_wait_anywhere():
    labels = [{"time_range": [0, 1], "action": "[STOP]"}, {"time_range": [1, 2], "action": WAIT},
              {"time_range": [2, 999], "action": "[STOP]"}]
    assert label_problems(labels) == []
    assert label_problems([{"time_range": [0, 999], "action": "[STOP]"}]) == []
    assert label_problems([{"time_range": [0, 999.0], "action": "[STOP]", "note": "extra keys are fine"}]) == []


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(tenths=st.lists(st.integers(1, 40), min_size=1, max_size=8))
def test_label_times_round_trip(tmp_path_factory, tenths):
    # Hand-annotated times at 0.1 s resolution, written with the project's writer, read back exactly.
    bounds, t = [0], 0
    for d in tenths:
        t += d
        bounds.append(t)
    times = [b / 10 for b in bounds]
    labels = [LabelSpan(a, b, "[FORWARD]") for a, b in zip(times, times[1:])] + [LabelSpan(times[-1], 999, "[STOP]")]
    d = write_episode(tmp_path_factory.mktemp("rt"), "mountain_1", "go", 3.0, labels)
    ep = load_episode(d)
    assert [s.start_ms for s in ep.labels] == [b * 100 for b in bounds]
    assert ep.label_stop_tick == (bounds[-1] * 100) // 200


def test_frame_listing(tmp_path):
    fr = tmp_path / "frames"
    fr.mkdir()
    for name in ["frame_0'0.jpg", "frame_12'4.jpg", "frame_1'0.jpg", "frame_01'0.jpg", "frame_1'3.jpg",
                 "notes.txt", "frame_2'0.png", "frame_2'0.JPG"]:
        (fr / name).write_bytes(b"")
    listing = list_frames(fr)
    assert listing.frames == {0: fr / "frame_0'0.jpg", 5: fr / "frame_01'0.jpg", 62: fr / "frame_12'4.jpg"}
    assert listing.duplicates == [(fr / "frame_1'0.jpg", fr / "frame_01'0.jpg")]
    assert [p.name for p, _ in listing.bad_names] == ["frame_1'3.jpg"]
    assert sorted(p.name for p in listing.ignored) == ["frame_2'0.JPG", "frame_2'0.png", "notes.txt"]
    assert list_frames(tmp_path / "absent").frames == {}


def test_missing_frames_folder_only_with_check(copy_episode):
    import shutil

    d = copy_episode("farm_1")
    shutil.rmtree(d / "frames")
    assert load_episode(d).frames == {}
    with pytest.raises(EpisodeError, match="missing frames folder") as ei:
        load_episode(d, check_frames=True)
    assert ei.value.path == d / "frames"


def test_not_an_episode_folder(tmp_path):
    with pytest.raises(EpisodeError, match="missing episode folder"):
        load_episode(tmp_path / "farm_1")
    (tmp_path / "farm_2").write_text("")
    with pytest.raises(EpisodeError, match="not an episode folder"):
        load_episode(tmp_path / "farm_2")


@pytest.mark.parametrize("name,expected", [("village_12", ("village", 12)), ("farm_1", ("farm", 1)),
                                           ("greenhouse_205", ("greenhouse", 205))])
def test_parse_dir_name(name, expected):
    assert parse_episode_dir_name(name) == expected


@pytest.mark.parametrize("name", ["village", "village_", "village_x", "orchard_1", "Farm_1", "farm_01", "farm_0",
                                  "farm_1_2", "farm-1"])
def test_parse_dir_name_rejects(name):
    with pytest.raises(ValueError):
        parse_episode_dir_name(name)


# --------------------------------------------------------------------------- ground categories


def test_ground_json_and_csv(tmp_path):
    j = tmp_path / "g.json"
    j.write_text(json.dumps({"farm_1": "paved_road", "farm_2": "Sparse plant", "farm_3": "dirt"}))
    assert load_ground_categories(j) == {"farm_1": "paved_road", "farm_2": "sparse_plant", "farm_3": "dirt"}
    c = tmp_path / "g.csv"
    c.write_text("episode_id,category\nfarm_1, meadow\n\nfarm_2,paved-road\n")
    assert load_ground_categories(c) == {"farm_1": "meadow", "farm_2": "paved_road"}
    c.write_text("farm_1,dirt\n")  # no header
    assert load_ground_categories(c) == {"farm_1": "dirt"}


@pytest.mark.parametrize("name,text,fragment", [
    ("g.json", '{"farm_1": "gravel"}', "unknown ground category 'gravel' for 'farm_1'"),
    ("g.json", '["farm_1"]', "expected a JSON object"),
    ("g.json", '{"farm_1": ', "invalid JSON at line 1 column 12"),
    ("g.csv", "farm_1,gravel\n", "line 1: unknown ground category 'gravel'"),
    ("g.csv", "farm_1,dirt,extra\n", "line 1: expected 2 columns"),
    ("g.csv", "farm_1,dirt\nfarm_1,meadow\n", "line 2: episode 'farm_1' listed twice"),
])
def test_ground_file_errors_name_the_file(tmp_path, name, text, fragment):
    p = tmp_path / name
    p.write_text(text)
    with pytest.raises(EpisodeError) as ei:
        load_ground_categories(p)
    assert ei.value.path == p and fragment in ei.value.reason, str(ei.value)


def test_ground_in_dataset(copy_episode, tmp_path):
    root = _ds(tmp_path / "data", ["farm_1", "farm_2"], copy_episode)
    (root / "ground_categories.json").write_text(json.dumps({"farm_1": "meadow"}))  # auto-detected
    ds = load_dataset(root)
    assert [e.ground for e in ds] == ["meadow", None]  # missing entry: None
    other = tmp_path / "other.csv"
    other.write_text("farm_2,dirt\n")
    assert [e.ground for e in load_dataset(root, ground_file=other)] == [None, "dirt"]
    (root / "ground_categories.json").write_text(json.dumps({"farm_1": "lava"}))
    with pytest.raises(EpisodeError, match="ground_categories.json: unknown ground category 'lava'"):
        load_dataset(root)
    with pytest.raises(EpisodeError, match="unknown ground category"):
        load_episode(root / "farm_1", ground="lava")


# --------------------------------------------------------------------------- datasets


NAMES = ["village_10", "farm_2", "village_2", "greenhouse_1", "farm_10", "farm_1", "garden_1", "forest_3",
         "mountain_1"]
SORTED = ["farm_1", "farm_2", "farm_10", "greenhouse_1", "forest_3", "mountain_1", "garden_1", "village_2",
          "village_10"]


@pytest.fixture
def dataset_root(copy_episode, tmp_path):
    root = _ds(tmp_path / "data", NAMES, copy_episode)
    (root / "README.md").write_text("files in the root are not episodes")
    (root / ".cache").mkdir()  # hidden folders neither
    return root


def test_natural_sort_in_scene_order(dataset_root):
    ds = load_dataset(dataset_root)
    assert ds.ids == SORTED and ds.errors == []
    assert [e.episode_id for e in ds] == SORTED and len(ds) == 9
    assert ds.episodes[SORTED.index("village_2")].scene == "village"
    assert isinstance(ds, Dataset) and ds.root == dataset_root
    assert list(SCENES).index("farm") < list(SCENES).index("village")


def test_selection(dataset_root):
    assert load_dataset(dataset_root, scenes=["village", "farm"]).ids == ["farm_1", "farm_2", "farm_10",
                                                                          "village_2", "village_10"]
    assert load_dataset(dataset_root, scenes="village").ids == ["village_2", "village_10"]
    assert load_dataset(dataset_root, ids=["village_10", "farm_2"]).ids == ["farm_2", "village_10"]  # sorted
    assert load_dataset(dataset_root, limit=4).ids == SORTED[:4]
    assert load_dataset(dataset_root, scenes=["farm"], limit=2).ids == ["farm_1", "farm_2"]
    assert load_dataset(dataset_root, scenes=["farm"], ids=["farm_2", "village_2"]).ids == ["farm_2"]
    assert load_dataset(dataset_root, limit=0).ids == []
    with pytest.raises(ValueError, match="unknown scene"):
        load_dataset(dataset_root, scenes=["orchard"], strict=True)
    assert load_dataset(dataset_root, scenes=["orchard"]).ids == []  # another group's place: none here
    with pytest.raises(ValueError, match="bad scene name"):
        load_dataset(dataset_root, scenes=["../x"])


def test_requested_id_not_found(dataset_root):
    ds = load_dataset(dataset_root, ids=["farm_1", "farm_99"])
    assert ds.ids == ["farm_1"]
    assert [str(e) for e in ds.errors] == [f"{dataset_root / 'farm_99'}: requested episode not found"]
    with pytest.raises(EpisodeError, match="requested episode not found"):
        load_dataset(dataset_root, ids=["farm_99"], on_error="raise")


def test_broken_episodes_skipped_with_errors(dataset_root, copy_episode):
    (dataset_root / "farm_2" / "label.json").write_text("[")
    (dataset_root / "garden_1" / "info.json").write_text(json.dumps({"episode_id": "garden_1", "length": 3}))
    copy_episode("orchard_4", dataset_root)
    ds = load_dataset(dataset_root, strict=True)
    assert ds.ids == [n for n in SORTED if n not in ("farm_2", "garden_1")]
    msgs = sorted(str(e) for e in ds.errors)
    assert msgs == sorted([
        f"{dataset_root / 'farm_2' / 'label.json'}: invalid JSON at line 1 column 2: Expecting value",
        f"{dataset_root / 'garden_1' / 'info.json'}: missing required key 'instruction'",
        f"{dataset_root / 'orchard_4'}: unknown scene 'orchard' in folder name 'orchard_4' "
        "(expected one of farm, greenhouse, forest, mountain, garden, village)",
    ])
    with pytest.raises(EpisodeError):
        load_dataset(dataset_root, on_error="raise")
    assert "orchard_4" in load_dataset(dataset_root).ids  # by default another place is its own scene
    # A selection that excludes the bad folders sees no errors.
    assert load_dataset(dataset_root, scenes=["village"], on_error="raise").ids == ["village_2", "village_10"]
    with pytest.raises(ValueError, match="on_error"):
        load_dataset(dataset_root, on_error="ignore")


def test_missing_root(tmp_path):
    with pytest.raises(EpisodeError, match="dataset root does not exist"):
        load_dataset(tmp_path / "nope")


def test_import_is_light():
    import subprocess
    import sys

    code = "import sys, tea.data.a2a, tea.data.validate; print('cv2' in sys.modules)"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip() == "False"


def test_listing_opens_no_frame(tmp_path, monkeypatch):
    # 1,560 episodes x ~100 frames must list in seconds: loading lists the frames and opens only the first one's
    # header, for its size (checked by what is opened, not by a time a loaded box could miss)
    import builtins
    import io

    d = write_episode(tmp_path, "farm_1", "go", 1.0, GOOD_LABELS)
    for k in range(500):
        (d / "frames" / f"frame_{k // 5}'{2 * (k % 5)}.jpg").write_bytes(b"not decoded")
    opened: list[str] = []
    real_open = io.open

    def spy(file, *a, **kw):
        opened.append(str(file))
        return real_open(file, *a, **kw)

    monkeypatch.setattr(io, "open", spy)
    monkeypatch.setattr(builtins, "open", spy)
    ep = load_episode(d, check_frames=True)
    assert len(ep.frames) == 500
    assert [f for f in opened if f.endswith(".jpg")] == [str(d / "frames" / "frame_0'0.jpg")]


def _oracle_ok(segs) -> bool:
    """An independent statement of SPEC section 2's label rules, in integer ms."""
    if not segs:
        return False
    ms = [(round(a * 1000), round(b * 1000)) for (a, b), _ in segs]
    return (
        all(act in ("[FORWARD]", "[LEFT ROTATE]", "[RIGHT ROTATE]", "[STOP]", "[WAIT]") for _, act in segs)
        and all(0 <= a < b for a, b in ms)
        and all(ms[i][1] == ms[i + 1][0] for i in range(len(ms) - 1))
        and segs[-1][1] == "[STOP]"
        and ms[-1][1] == 999000
    )


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.tuples(st.sampled_from([0.0, 0.6, 1.3, 1.2999, 2.0, 12.4, 999]),
                                    st.sampled_from([0.6, 1.3, 2.0, 12.4, 12.4004, 999, 998.9])),
                          st.sampled_from(["[FORWARD]", "[STOP]", "[WAIT]", "[LEFT ROTATE]", "[BACK]"])),
                max_size=5))
def test_label_rules_match_an_oracle(segs):
    obj = [{"time_range": list(tr), "action": act} for tr, act in segs]
    assert (label_problems(obj) == []) == _oracle_ok(segs), label_problems(obj)


def test_bad_action_does_not_hide_time_problems():
    obj = [{"time_range": [0, 1.2], "action": "[FORWARD]"}, {"time_range": [1.4, 999], "action": "[BACK]"}]
    ps = label_problems(obj)
    assert any("unknown action '[BACK]'" in p for p in ps) and any("gap" in p for p in ps)


# --------------------------------------------------------------------------- issue 9, case 6: strict frames


def test_truncated_frame_is_a_data_error_naming_the_file(worked_episode):
    from tea.data.a2a import EpisodeError

    p = worked_episode.frame_path(3)
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])  # libjpeg would pad this with grey and only warn
    assert worked_episode.load_frame(2).shape == (360, 640, 3)
    with pytest.raises(EpisodeError) as info:
        worked_episode.load_frame(3)
    assert info.value.path == p and "truncated JPEG" in info.value.reason
    p.write_bytes(b"")
    with pytest.raises(EpisodeError, match="empty file"):
        worked_episode.load_frame(3)
