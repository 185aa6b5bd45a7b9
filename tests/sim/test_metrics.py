"""Closed-loop metrics as pure functions of a trajectory."""

import pytest

from tea.sim import metrics as m


def traj(poses, actions, blocked=None, goal=(10.0, 0.0), gt_length=10.0, early=None, tea=None):
    blocked = blocked or [False] * len(actions)
    steps = []
    for i, a in enumerate(actions):
        steps.append({"tick": i, "action": a, "pose": poses[i + 1], "blocked": blocked[i],
                      "hit": {"kind": "object", "what": "fence", "inst": 12} if blocked[i] else None,
                      "early_stop": (early if a == "[STOP]" else None), "tea": (tea or {}).get(i)})
    return {"episode_id": "farm_1", "start": poses[0], "goal": list(goal), "gt_length": gt_length,
            "poses": poses, "steps": steps, "end": "stop" if actions and actions[-1] == "[STOP]" else "time_limit",
            "config": {"success_distance": 2.0, "spl_reference": "gt_path"}}


def line(n, d=1.0):
    return [[i * d, 0.0, 0.0] for i in range(n + 1)]


def test_success_needs_stop_and_distance():
    assert m.success((8.5, 0), (10, 0), True) == 1
    assert m.success((8.0, 0), (10, 0), True) == 0  # exactly 2 m is not within: NE < 2, as in A2A
    assert m.success((9.9, 0), (10, 0), False) == 0


def test_spl_is_the_habitat_definition():
    assert m.spl(1, 10.0, 12.5) == pytest.approx(0.8)
    assert m.spl(1, 10.0, 8.0) == 1.0  # shorter than the reference: capped at 1
    assert m.spl(0, 10.0, 10.0) == 0.0


def test_collision_events_count_onsets():
    assert m.collision_events([False, True, True, False, True, False]) == 2
    assert m.collision_events([True]) == 1 and m.collision_events([]) == 0


def test_episode_metrics_success_and_oracle():
    poses = line(9) + [[9.0, 0.0, 0.0]]
    t = traj(poses, ["[FORWARD]"] * 9 + ["[STOP]"], early=False)
    r = m.episode_metrics(t)
    assert r["SR"] == 1 and r["NE"] == pytest.approx(1.0) and r["oracle_SR"] == 1
    assert r["SPL"] == pytest.approx(1.0) and r["path_length"] == pytest.approx(9.0) and not r["early_stop"]
    # walked past the goal and came back short: oracle success without success
    poses = line(10) + [[9.0, 5.0, 0.0]]
    t = traj(poses, ["[FORWARD]"] * 10 + ["[STOP]"], early=True)
    r = m.episode_metrics(t)
    assert r["SR"] == 0 and r["oracle_SR"] == 1 and r["early_stop"] and r["SPL"] == 0.0


def test_blocked_steps_and_contact_time():
    poses = line(3) + [[3.0, 0.0, 0.0]] * 3
    t = traj(poses, ["[FORWARD]"] * 6, blocked=[False, False, False, True, True, True])
    r = m.episode_metrics(t)
    assert r["collisions"] == 1 and r["blocked_steps"] == 3 and r["contact_s"] == pytest.approx(0.6)
    assert r["collisions_per_m"] == pytest.approx(1 / 3, abs=1e-4) and r["SR"] == 0 and r["NE"] == pytest.approx(7.0)
    assert r["hits"] == ["fence"]


def test_tea_counts_against_ground_truth():
    tea = {
        0: {"alarm": True, "rethink": True, "decided": "[FORWARD]", "final": "[LEFT ROTATE]",
            "decided_collides": True, "final_collides": False, "decided_early_stop": False, "decided_good_stop": False},
        1: {"alarm": True, "rethink": True, "decided": "[STOP]", "final": "[FORWARD]",
            "decided_collides": False, "final_collides": False, "decided_early_stop": True, "decided_good_stop": False},
        2: {"alarm": True, "rethink": True, "decided": "[FORWARD]", "final": "[FORWARD]"},  # rethink kept it
        3: {"alarm": False, "rethink": False, "decided": "[FORWARD]", "final": "[FORWARD]"},
        4: {"alarm": True, "rethink": True, "decided": "[STOP]", "final": "[FORWARD]", "decided_collides": False,
            "final_collides": True, "decided_early_stop": False, "decided_good_stop": True},
    }
    t = traj(line(5), ["[FORWARD]"] * 5, tea=tea)
    c = m.episode_metrics(t)["tea"]
    assert c == {"tea_steps": 5, "alarms": 4, "rethinks": 4, "rethinks_changed": 3, "prevented_collisions": 1,
                 "corrected_early_stops": 1, "caused_collisions": 1, "overrode_good_stops": 1}


def test_aggregate():
    a = m.episode_metrics(traj(line(9) + [[9.0, 0, 0]], ["[FORWARD]"] * 9 + ["[STOP]"], early=False))
    b = m.episode_metrics(traj(line(3) + [[3.0, 0, 0]] * 2, ["[FORWARD]"] * 5, blocked=[False] * 3 + [True] * 2))
    g = m.aggregate([a, b])
    assert g["count"] == 2 and g["SR"] == 0.5 and g["collisions_per_episode"] == 0.5
    assert g["collisions_per_m"] == pytest.approx(1 / 12) and g["SPL"] == pytest.approx(0.5)
    assert g["ends"] == {"stop": 1, "time_limit": 1} and m.aggregate([])["SR"] is None
