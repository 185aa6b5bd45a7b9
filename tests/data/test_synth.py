"""The synthetic A2A-format generator: camera geometry, A2A compliance, GT, determinism, the text contract."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

from tea.data.synth.camera import Camera
from tea.data.synth.gt import TRAVERSABILITY_RULES, load_gt_episode, load_gt_instances, load_gt_traversability, traversable
from tea.data.synth.objects import box
from tea.data.synth.vocab import GROUND_CLASSES, LANDMARK_COLOURS, LANDMARK_NOUNS
from tea.data.synth.world import FIRST_OBJECT_ID, STUFF_IDS, Instance, World
from tea.core.types import SCENES, frame_name, ticks_until

SCENES_UNDER_TEST = ("farm", "village")


def _flat_world(parts=(), instances=None, scene="village", cls="paved_road") -> World:
    """A world of one ground class and the given parts: for geometry tests."""
    n = 400
    return World(
        scene=scene,
        ground=cls,
        origin=(-20.0, -20.0),
        cell=0.1,
        classes=(cls,),
        weights=np.ones((n, n, 1), np.float32),
        macro=np.full((n, n), 0.5, np.float32),
        labels=np.full((n, n), GROUND_CLASSES.index(cls), np.uint8),
        dither=np.zeros((n, n), np.float32),
        corridor_half_width=1.0,
        parts=list(parts),
        instances=dict(instances or {}),
    )


# --------------------------------------------------------------------------- camera model


def _project(cam: Camera, pts, pose) -> np.ndarray:
    """World points -> pixels; points behind the near plane give NaN."""
    pc = cam.to_camera(np.asarray(pts, dtype=np.float64), pose)
    return cam.project_camera(np.where(pc[:, 2:3] > cam.near, pc, np.nan))


def _ground_row(cam: Camera, d: float) -> float:
    """Row where the ground point ``d`` m ahead of the lens (horizontal distance) projects."""
    return cam.cy + cam.fy * math.tan(math.atan2(cam.mount_height, d) - cam.pitch)


def test_camera_intrinsics():
    cam = Camera()
    assert cam.fx == pytest.approx(320 / math.tan(math.radians(50)))
    assert cam.fy == cam.fx
    assert cam.horizon_row == pytest.approx(180 - cam.fx * math.tan(math.radians(8)))
    flat = Camera(pitch_deg=0.0)
    for d in (0.8, 2.0, 5.0):  # pinhole, zero pitch: v = cy + fy * h / d
        assert _ground_row(flat, d) == pytest.approx(180 + flat.fy * 0.38 / d)
        uv = _project(flat, np.array([[0.0, d, 0.0]]), (0.0, 0.0, math.pi / 2))
        assert uv[0, 1] == pytest.approx(180 + flat.fy * 0.38 / d)
        assert uv[0, 0] == pytest.approx(320)


def test_ground_offsets_invert_projection():
    cam = Camera()
    fwd, lat, r0 = cam.ground_offsets
    pose = (1.0, 2.0, 0.3)
    for row, col in ((r0 + 5, 10), (200, 320), (359, 600)):
        f, l = float(fwd[row - r0, col]), float(lat[row - r0, col])
        c, s = math.cos(pose[2]), math.sin(pose[2])
        p = np.array([[pose[0] + f * c + l * s, pose[1] + f * s - l * c, 0.0]])
        uv = _project(cam, p, pose)[0]
        assert uv[0] == pytest.approx(col + 0.5, abs=1e-2)
        assert uv[1] == pytest.approx(row + 0.5, abs=1e-2)


def test_alarm_zone_sees_the_next_step():
    cam = Camera()
    d_bottom = cam.mount_height / math.tan(math.atan((359.5 - cam.cy) / cam.fy) + cam.pitch)
    d_zone_top = cam.mount_height / math.tan(math.atan((324 - cam.cy) / cam.fy) + cam.pitch)
    assert 0.35 < d_bottom < d_zone_top < 0.6


@pytest.mark.parametrize("pitch", [0.0, 8.0])
@pytest.mark.parametrize("d", [1.5, 3.0, 6.0])
def test_box_at_known_distance_lands_where_the_model_says(d, pitch):
    from tea.data.synth.render import Renderer

    cam = Camera(pitch_deg=pitch)
    width, height = 0.8, 0.5
    # robot at the origin looking north (+y); a box whose near face is d metres ahead
    part = box(FIRST_OBJECT_ID, 0.0, d + 0.1, 0.0, width, 0.2, height, (30, 30, 215))
    world = _flat_world([part], {FIRST_OBJECT_ID: Instance(FIRST_OBJECT_ID, "barrel", height)})
    img, ids = Renderer(cam, world).render((0.0, 0.0, math.pi / 2))
    m = ids == FIRST_OBJECT_ID
    rows = np.flatnonzero(m.any(axis=1))
    cols = np.flatnonzero(m.any(axis=0))
    # the near bottom edge stands on the ground d metres ahead
    assert rows.max() + 1 == pytest.approx(_ground_row(cam, d), abs=1.0)
    if pitch == 0.0:  # plain pinhole: v = cy + fy (H - z) / d, width = fx w / d
        assert rows.max() + 1 == pytest.approx(180 + cam.fy * 0.38 / d, abs=1.0)
        assert rows.min() == pytest.approx(180 - cam.fy * (height - 0.38) / d, abs=1.0)
        assert len(cols) == pytest.approx(cam.fx * width / d, abs=1.5)
    else:
        top = _project(cam, np.array([[0.0, d, height]]), (0.0, 0.0, math.pi / 2))[0, 1]
        assert rows.min() == pytest.approx(top, abs=1.0)
    assert cols.mean() + 0.5 == pytest.approx(320, abs=1.0)
    assert (np.abs(img[m].astype(int) - (30, 30, 215)).max(axis=1) < 100).mean() > 0.9


# --------------------------------------------------------------------------- rules


def test_traversability_rules():
    assert traversable("dog", "crop", 0.25) == 1
    assert traversable("dog", "crop", 1.2) == 0
    assert traversable("dog", "sparse_plant") == 1
    assert traversable("human", "sparse_plant") == 0
    assert traversable("wheeled", "plant_clump", 0.2) == 0
    for robot in TRAVERSABILITY_RULES:
        assert traversable(robot, "sky") == 255
        assert traversable(robot, "paved_road") == 1
        assert traversable(robot, "water") == 0
        assert traversable(robot, "flower_pot") == 0


def test_every_robot_has_a_rule_for_every_class():
    from tea.data.synth.vocab import ALL_CLASSES, UNKNOWN_CLASSES

    for robot, rules in TRAVERSABILITY_RULES.items():
        assert not set(ALL_CLASSES) - set(UNKNOWN_CLASSES) - set(rules), robot


def test_palette_contract():
    cols = np.array(list(LANDMARK_COLOURS.values()), float)
    # saturated and mutually distinct
    assert all(max(c) - min(c) > 100 for c in cols)
    d = np.linalg.norm(cols[:, None] - cols[None], axis=-1)
    assert d[~np.eye(len(cols), dtype=bool)].min() > 60
    assert set(LANDMARK_NOUNS.values()) <= set(TRAVERSABILITY_RULES["dog"])


# --------------------------------------------------------------------------- a tiny split


@pytest.fixture(scope="module")
def split(tmp_path_factory) -> Path:
    from tea.data.synth import ensure_synthetic

    cache = tmp_path_factory.mktemp("synth_cache")
    return ensure_synthetic(cache, episodes_per_scene=1, seed=3, scenes=SCENES_UNDER_TEST, robots=("dog", "human"))


def test_ensure_synthetic_reuses_the_split(split):
    from tea.data.synth import ensure_synthetic

    again = ensure_synthetic(split.parent, episodes_per_scene=1, seed=3, scenes=SCENES_UNDER_TEST, robots=("dog", "human"))
    assert again == split
    assert not [p for p in split.parent.iterdir() if p.name.startswith(".")]  # no temp folder left


def test_split_passes_the_a2a_validator_and_reader(split):
    from tea.data.a2a import load_dataset
    from tea.data.validate import main, validate_dataset

    report = validate_dataset(split)
    assert report.ok(), report.summary() + "\n" + "\n".join(map(str, report.problems))
    assert main([str(split)]) == 0
    ds = load_dataset(split)
    assert sorted(ds.ids) == sorted(f"{s}_1" for s in SCENES_UNDER_TEST)
    gcat = json.loads((split / "ground_categories.json").read_text())
    for ep in ds:
        assert ep.ground == gcat[ep.episode_id]
        assert ep.length > 0
        assert ep.last_frame_tick >= ticks_until(ep.label_stop_time + 0.4)
        assert set(json.loads((ep.path / "info.json").read_text())) == {"episode_id", "instruction", "length"}


def test_labels_look_hand_annotated(split):
    for ep_dir in sorted(p for p in split.iterdir() if p.is_dir()):
        labels = json.loads((ep_dir / "label.json").read_text())
        assert labels[-1]["action"] == "[STOP]" and labels[-1]["time_range"][1] == 999
        for a, b in zip(labels, labels[1:]):
            assert round(a["time_range"][1], 3) == round(b["time_range"][0], 3)
        actions = [s["action"] for s in labels]
        assert set(actions) <= {"[WAIT]", "[FORWARD]", "[LEFT ROTATE]", "[RIGHT ROTATE]", "[STOP]"}
        assert "[WAIT]" not in actions[1:]
        gt = load_gt_episode(ep_dir)
        fwd = [s for s in labels if s["action"] == "[FORWARD]"]
        assert len(fwd) == gt["subtask_count"]
        t = sum(s["time_range"][1] - s["time_range"][0] for s in fwd)
        assert gt["length"] == pytest.approx(t * gt["speed_mps"], rel=1e-3)
        assert 0.6 <= gt["speed_mps"] <= 1.0 and 30 <= gt["rotation_dps"] <= 45


def test_gt_files_and_readers(split):
    ep = split / "farm_1"
    gt = load_gt_episode(ep)
    assert gt["scene"] == "farm" and gt["ground"] in ("paved_road", "dirt", "meadow", "sparse_plant")
    assert 2 <= gt["subtask_count"] <= 5
    assert [s["step"] for s in gt["subtasks"]] == list(range(1, gt["subtask_count"] + 1))
    assert gt["subtasks"][0]["start_condition"] == "always"
    assert gt["subtasks"][-1]["end_condition"].startswith("Stop when")
    ids, classes = load_gt_instances(ep, 0)
    assert ids.shape == (360, 640) and ids.dtype == np.uint16
    assert set(np.unique(ids)) <= set(classes)
    for robot in ("dog", "human", "wheeled"):  # wheeled was not written: derived from the instances
        tr = load_gt_traversability(ep, 0, robot)
        assert tr.shape == (360, 640) and tr.dtype == np.uint8
        assert set(np.unique(tr)) <= {0, 1, 255}
    tr = load_gt_traversability(ep, 0, "dog")
    assert (tr[:100] == 255).mean() > 0.5  # sky/far scenery is unknown
    # the path ahead is clear at the start: the alarming zone is traversable ground for the dog
    from tea.core.geometry import zone_mask

    assert (tr[zone_mask(360, 640)] == 1).mean() > 0.95
    stuff = {STUFF_IDS[c] for c in ("paved_road", "dirt", "meadow", "sparse_plant")}
    assert any(i in stuff for i in np.unique(ids[-20:]))


def test_target_landmark_is_large_and_ahead_at_the_stop(split):
    from tea.data.a2a import load_dataset

    for ep in load_dataset(split):
        gt = load_gt_episode(ep.path)
        target = [lm for lm in gt["landmarks"] if lm["role"] == "target"][0]
        ids, _ = load_gt_instances(ep.path, ep.label_stop_tick)
        m = ids == target["instance_id"]
        assert m.mean() > 0.05, (ep.episode_id, m.mean())
        cols = np.flatnonzero(m.any(axis=0))
        assert 160 < cols.mean() < 480
        img = ep.load_frame(ep.label_stop_tick).astype(float)
        want = np.array(LANDMARK_COLOURS[target["colour"]], float)
        near = np.linalg.norm(img[m] - want, axis=1) < 90
        assert near.mean() > 0.6  # rendered dominantly in its palette colour (JPEG, shading)


def test_instruction_contract(split):
    import re

    for ep_dir in sorted(p for p in split.iterdir() if p.is_dir()):
        info = json.loads((ep_dir / "info.json").read_text())
        gt = load_gt_episode(ep_dir)
        text = info["instruction"]
        assert len(gt["landmarks"]) == gt["subtask_count"]
        for lm in gt["landmarks"]:
            assert lm["colour"] in LANDMARK_COLOURS and lm["noun"] in LANDMARK_NOUNS
            assert f"the {lm['colour']} {lm['noun']}" in text
        named = re.findall(r"the (%s) " % "|".join(LANDMARK_COLOURS), text)
        assert set(named) <= {lm["colour"] for lm in gt["landmarks"]}


def test_generation_is_deterministic(tmp_path):
    from tea.data.synth.generate import SynthParams, generate_episode

    p = SynthParams(episodes_per_scene=1, seed=11, robots=("dog",))
    a = generate_episode(tmp_path / "a", "village", 1, p)
    b = generate_episode(tmp_path / "b", "village", 1, p)
    assert a == b
    ea, eb = tmp_path / "a" / "village_1", tmp_path / "b" / "village_1"
    files = sorted(q.relative_to(ea) for q in ea.rglob("*") if q.is_file())
    assert files == sorted(q.relative_to(eb) for q in eb.rglob("*") if q.is_file())
    for f in files:
        assert (ea / f).read_bytes() == (eb / f).read_bytes(), f
    assert (ea / "frames" / frame_name(0)).exists()


def test_every_scene_builds_and_renders():
    from tea.data.synth.render import Renderer
    from tea.data.synth.trajectory import plan_trajectory
    from tea.data.synth.world import build_world

    cam = Camera()
    for i, scene in enumerate(SCENES):
        rng = np.random.default_rng(100 + i)
        traj = plan_trajectory(rng, 2)
        world = build_world(rng, scene, "dirt", traj)
        img, ids = Renderer(cam, world).render(traj.pose_at(0.0))
        assert img.shape == (360, 640, 3) and ids.shape == (360, 640)
        assert (ids >= FIRST_OBJECT_ID).any(), scene


# --------------------------------------------------------------------------- issue 9, case 5: no litter, no orphans


def test_temp_folders_of_killed_generators_are_removed(tmp_path):
    import subprocess
    import sys

    from tea.data.synth import ensure_synthetic

    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    stale = tmp_path / f".synth_v2_e1_s0_deadbeef00.tmp-{p.pid}"  # what a kill -9 mid-generation leaves
    (stale / "farm_1" / "frames").mkdir(parents=True)
    live = tmp_path / f".synth_v2_e1_s0_cafe000000.tmp-{os.getpid()}"  # a live generator's folder stays
    live.mkdir()
    from tea.data.synth.generate import MANIFEST, SynthParams, split_name

    done = tmp_path / split_name(SynthParams(1, 5, scenes=("farm",), write_gt=False))
    done.mkdir()
    (done / MANIFEST).write_text("{}")  # already generated: the cleanup runs on every call, not only on misses
    assert ensure_synthetic(tmp_path, episodes_per_scene=1, seed=5, scenes=["farm"], write_gt=False) == done
    assert not stale.exists() and live.exists()


def test_generator_pool_dies_with_its_parent(tmp_path):
    """The pool's workers get SIGKILL when the parent is killed (they used to write on for ~10 s): the forkserver
    exits with the parent, and the workers die with the forkserver."""
    import signal
    import subprocess
    import sys
    import time

    script = (
        "import os, sys, time, multiprocessing as mp\n"
        "from tea.data.synth.generate import _init_worker\n"
        "pool = mp.get_context('forkserver').Pool(2, initializer=_init_worker)\n"
        "print(' '.join(str(p.pid) for p in pool._pool), flush=True)\n"
        "time.sleep(60)\n"
    )
    parent = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True,
                              env={**os.environ, "PYTHONPATH": os.getcwd()})
    workers = [int(x) for x in parent.stdout.readline().split()]
    assert len(workers) == 2
    parent.send_signal(signal.SIGKILL)
    parent.wait()
    deadline = time.time() + 60  # a bound for a loaded machine; they die at once
    alive = workers
    while alive and time.time() < deadline:
        alive = [w for w in alive if _alive(w)]
        time.sleep(0.05)
    assert not alive, f"pool workers {alive} outlived their killed parent"


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(")")[-1].split()[0] != "Z"  # a zombie has exited
    except (FileNotFoundError, ProcessLookupError):  # gone before the open, or between the open and the read
        return False


def test_first_use_generation_shows_a_progress_bar(tmp_path, monkeypatch, capsys):
    from tea.data.synth import generate

    monkeypatch.setattr(generate, "_gen_one", lambda job: {"episode_id": f"{job[1]}_{job[2]}", "ground": "dirt",
                                                          "subtask_count": 2, "frames": 1})
    root = generate.ensure_synthetic(tmp_path, episodes_per_scene=2, seed=0, scenes=["farm"], workers=1)
    err = capsys.readouterr().err
    assert "first use only" in err and "synthetic split (first use)" in err and "2/2" in err
    assert (root / generate.MANIFEST).is_file()
    generate.ensure_synthetic(tmp_path, episodes_per_scene=2, seed=0, scenes=["farm"])
    assert capsys.readouterr().err == ""  # cached: nothing to show


@pytest.mark.parametrize("kw, frag", [({"scenes": ("farm", "orchard")}, "unknown scene 'orchard'"),
                                      ({"robots": ("dog", "tank")}, "unknown robot identity 'tank'")])
def test_generate_split_refuses_an_unknown_scene_or_robot_before_writing(tmp_path, kw, frag):
    from tea.data.synth.generate import SynthParams, generate_split

    with pytest.raises(ValueError, match=frag):
        generate_split(tmp_path / "split", SynthParams(episodes_per_scene=1, **kw))
    assert not (tmp_path / "split").exists()
