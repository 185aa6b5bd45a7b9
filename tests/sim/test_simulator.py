"""The simulator: collisions where geometry says, rotation in place, bit-exact frames, determinism, limits."""

import hashlib
import math
import random

import cv2
import numpy as np
import pytest

from tea.sim.footprint import Footprint, convex_overlap
from tea.sim.scene import load_scene
from tea.sim.simulator import SimConfig, Simulator, SimulatorFrames, time_limit_ticks
from tea.core.types import Decision, StepRecord, tick_time

from .conftest import add_wall

F, L, R, S = "[FORWARD]", "[LEFT ROTATE]", "[RIGHT ROTATE]", "[STOP]"


@pytest.fixture
def fresh(sim_episodes, scenes):
    """A private copy of the first episode's scene (safe to edit)."""
    import copy

    ep = sim_episodes[0]
    return ep, copy.deepcopy(scenes[ep.episode_id])


def test_forward_into_a_wall_collides_where_geometry_says(fresh):
    ep, scene = fresh
    fp = Footprint()
    d = scene.speed * 0.2
    wall = 1.23
    add_wall(scene, wall)
    sim = Simulator(scene, SimConfig(footprint=fp))
    free = math.floor((wall - fp.front) / d)  # steps whose swept box stays short of the wall's face
    assert (wall - fp.front) / d % 1 > 1e-6  # not touching exactly: the expectation is unambiguous
    for k in range(free + 4):
        rec = sim.step(F)
        assert rec.blocked == (k >= free), k
    x0, y0, h = sim.start
    assert math.hypot(sim.pose[0] - x0, sim.pose[1] - y0) == pytest.approx(free * d, abs=1e-9)
    assert rec.hit.kind == "object" and rec.hit.what == "building"
    # the front edge stops short of the wall by less than one step
    gap = wall - (free * d + fp.front)
    assert 0 < gap < d
    from tea.sim import metrics

    m = metrics.episode_metrics(sim.trajectory_json())
    assert m["collisions"] == 1 and m["blocked_steps"] == 4 and m["contact_s"] == pytest.approx(0.8)


def test_collision_end_policy_ends_the_episode(fresh):
    ep, scene = fresh
    add_wall(scene, 0.5)
    sim = Simulator(scene, SimConfig(collision="end"))
    while not sim.done:
        sim.step(F)
    assert sim.end == "collision" and sim.steps[-1].blocked
    with pytest.raises(RuntimeError, match="after the episode ended"):
        sim.step(F)


def test_thin_fence_cannot_be_stepped_through(fresh):
    ep, scene = fresh
    add_wall(scene, 0.15 + scene.speed * 0.2 * 2.5, thickness=0.02)  # the face falls inside one step
    sim = Simulator(scene)
    blocked = [sim.step(F).blocked for _ in range(5)]
    assert blocked == [False, False, True, True, True]


def test_rotating_in_place_never_moves_the_robot(scenes):
    scene = next(iter(scenes.values()))
    sim = Simulator(scene)
    x, y, h = sim.pose
    for a in [L] * 7 + [R] * 12:
        rec = sim.step(a)
        assert not rec.blocked and rec.moved == 0.0
        assert (sim.pose[0], sim.pose[1]) == (x, y)
    assert sim.pose[2] == pytest.approx(h - 5 * scene.omega * 0.2)


def test_rotation_sweeps_the_body(fresh):
    from tea.data.synth.objects import box
    from tea.data.synth.world import Instance

    ep, scene = fresh
    x, y, h = scene.start
    c, s_ = math.cos(h), math.sin(h)
    bx, by = -0.42, 0.36  # behind-left of the camera, clear of the body at the start
    inst = max(scene.world.instances) + 1
    scene.world.instances[inst] = Instance(inst, "rock", 0.5)
    scene.world.parts.append(box(inst, x + bx * c - by * s_, y + bx * s_ + by * c, h, 0.08, 0.08, 0.5, (99, 99, 99)))
    sim = Simulator(scene)
    assert sim.cmap.hit(sim.fp.corners(sim.pose)) is None
    assert [sim.step(L).blocked for _ in range(3)] == [False] * 3  # turning left swings the rear away
    sim.reset()
    right = [sim.step(R).blocked for _ in range(12)]
    assert any(right) and not right[0]  # turning right swings the rear into the post
    assert sim.steps[right.index(True)].hit.what == "rock"


def test_frame_at_a_recorded_pose_is_the_generators_frame(sim_episodes, scenes):
    for ep in sim_episodes:
        sim = Simulator(scenes[ep.episode_id])
        for k in (0, 9, max(ep.frames) // 2, max(ep.frames)):
            img, ids = sim.render_at(sim.scene.traj.pose_at(tick_time(k)))
            ok, buf = cv2.imencode(".jpg", img, [cv2.IMWRITE_JPEG_QUALITY, sim.scene.jpeg_quality])
            assert buf.tobytes() == ep.frames[k].read_bytes(), (ep.episode_id, k)
            png = ep.path / "gt" / "instances" / ep.frames[k].name.replace(".jpg", ".png")
            assert np.array_equal(cv2.imread(str(png), cv2.IMREAD_UNCHANGED).astype(np.uint16), ids)
        # what the agent gets at tick 0 is exactly the open-loop frame
        frames = SimulatorFrames(sim)
        assert np.array_equal(frames.frame(0).array, ep.load_frame(0))  # a tea.core.types.Frame, as open loop gives
        from tea.data.synth import load_gt_traversability

        assert np.array_equal(frames.gt_traversability(0), load_gt_traversability(ep.path, 0))


def _drive(scene, actions):
    sim = Simulator(scene)
    digests = []
    for a in actions:
        if sim.done:
            break
        img, _ = sim.observe()
        digests.append(hashlib.sha1(img.tobytes()).hexdigest())
        sim.step(a)
    return sim.trajectory_json(), digests


def test_deterministic(sim_episodes, scenes):
    rng = random.Random(7)
    actions = [rng.choice([F, F, L, R]) for _ in range(25)]
    ep = sim_episodes[1]
    t1, d1 = _drive(load_scene(ep), actions)  # rebuilt from the episode's files: the same world
    t2, d2 = _drive(scenes[ep.episode_id], actions)
    assert t1 == t2 and d1 == d2 and len(d1) == 25


def test_time_limit(scenes):
    scene = next(iter(scenes.values()))
    assert time_limit_ticks(10.0, 2.0) == 100 and time_limit_ticks(10.01, 2.0) == 101 and time_limit_ticks(0.0, 2) == 1
    sim = Simulator(scene, SimConfig(time_limit_factor=0.5))
    n = 0
    while not sim.done:
        sim.step(L)
        n += 1
    assert sim.end == "time_limit" and n == sim.max_ticks == time_limit_ticks(scene.traj.stop_time, 0.5)


def test_water_and_world_edge_block(fresh):
    from tea.data.synth.vocab import GROUND_CLASSES

    ep, scene = fresh
    w = scene.world
    x, y, h = scene.start
    px, py = x + 0.6 * math.cos(h), y + 0.6 * math.sin(h)
    i, j = int((py - w.origin[1]) / w.cell), int((px - w.origin[0]) / w.cell)
    w.labels[i - 2 : i + 3, j - 2 : j + 3] = GROUND_CLASSES.index("water")
    sim = Simulator(scene)
    hits = [sim.step(F).hit for _ in range(4)]
    assert any(hit is not None and (hit.kind, hit.what) == ("ground", "water") for hit in hits)
    edge = Simulator(scene)
    far = (w.origin[0] + 0.05, w.origin[1] + 1.0, math.pi)  # at the grid's west edge, facing out of it
    assert edge.cmap.hit(edge.fp.corners(far)).kind == "out_of_world"


def test_early_stop_needs_distance_and_open_ground(fresh):
    ep, scene = fresh
    sim = Simulator(scene)
    assert sim.distance_to_goal() > 2.0 and sim.is_early_stop()
    assert not sim.is_early_stop(scene.traj.stop_pose)  # at the goal
    add_wall(scene, 0.3)
    walled = Simulator(scene)
    assert not walled.is_early_stop()  # blocked ahead: stopping is no mistake of the kind TEA corrects
    rec = sim.step(S)
    assert rec.early_stop is True and sim.done and sim.end == "stop"


def test_tea_counterfactuals_are_against_ground_truth(fresh):
    from tea.sim import metrics

    ep, scene = fresh
    add_wall(scene, 0.3)
    sim = Simulator(scene)
    frames = SimulatorFrames(sim)
    frames.frame(0)
    rec = StepRecord(0, L, Decision(F), rethink=Decision(L), alarm=True)
    frames.advance(0, rec)
    ev = sim.steps[-1].tea
    assert ev["decided_collides"] and not ev["final_collides"] and ev["alarm"]
    c = metrics.tea_counts([s.to_json() for s in sim.steps])
    assert c["prevented_collisions"] == 1 and c["rethinks_changed"] == 1 and c["caused_collisions"] == 0


def test_config_errors_are_one_clear_line():
    # values: tea.runtime.config (tests/runtime/test_config.py); keys: here
    with pytest.raises(ValueError, match="unknown key"):
        SimConfig.from_dict({"speed": 3})
    assert SimConfig.from_dict({"footprint": {"front": 0.2}, "run_suffix": {"closed_loop": "-x"}}).footprint.front == 0.2


def test_convex_overlap():
    sq = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], float)
    assert convex_overlap(sq, sq + 0.5)
    assert not convex_overlap(sq, sq + [1.0, 0.0])  # touching edges is no overlap
    assert not convex_overlap(sq, sq + [1.01, 0.5])
