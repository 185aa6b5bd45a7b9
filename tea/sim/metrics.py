"""Closed-loop metrics: pure functions of a trajectory (``trajectory.json``) per episode (``closed_loop.json``) and
their aggregate (means over episodes, collisions_per_m over all metres, summed counts); each metric is defined in
docs/closed_loop.md ("Metrics"), TEA's counts against the simulator's ground truth."""

from __future__ import annotations

import math
from collections import Counter
from typing import Any, Mapping, Sequence

from tea.core.types import STEP_S

TEA_KEYS = ("tea_steps", "alarms", "rethinks", "rethinks_changed", "prevented_collisions", "corrected_early_stops",
            "caused_collisions", "overrode_good_stops")


def distance(p: Sequence[float], q: Sequence[float]) -> float:
    return math.hypot(float(p[0]) - float(q[0]), float(p[1]) - float(q[1]))


def path_length(poses: Sequence[Sequence[float]]) -> float:
    return sum(distance(a, b) for a, b in zip(poses, poses[1:]))


def success(final_xy, goal, stopped: bool, success_distance: float = 2.0) -> int:
    return int(bool(stopped) and distance(final_xy, goal) < success_distance)


def spl(sr: int, reference_length: float, travelled: float) -> float:
    """Success weighted by (normalised inverse) path length: S * l / max(p, l) (Anderson et al. 2018)."""
    if not sr:
        return 0.0
    if reference_length <= 0:
        return 1.0
    return float(reference_length / max(travelled, reference_length))


def collision_events(blocked: Sequence[bool]) -> int:
    """Onsets of contact: blocked steps whose previous step was not blocked."""
    return sum(1 for i, b in enumerate(blocked) if b and (i == 0 or not blocked[i - 1]))


def tea_counts(steps: Sequence[Mapping[str, Any]]) -> dict[str, int]:
    c = {k: 0 for k in TEA_KEYS}
    for s in steps:
        ev = s.get("tea")
        if not ev:
            continue
        c["tea_steps"] += 1
        c["alarms"] += bool(ev.get("alarm"))
        c["rethinks"] += bool(ev.get("rethink"))
        if ev.get("rethink") and ev.get("decided") != ev.get("final"):
            c["rethinks_changed"] += 1
            dc, fc = bool(ev.get("decided_collides")), bool(ev.get("final_collides"))
            c["prevented_collisions"] += dc and not fc
            c["caused_collisions"] += fc and not dc
            c["corrected_early_stops"] += bool(ev.get("decided_early_stop")) and ev.get("final") != "[STOP]"
            c["overrode_good_stops"] += bool(ev.get("decided_good_stop")) and ev.get("final") != "[STOP]"
    return c


def episode_metrics(traj: Mapping[str, Any], success_distance: float | None = None,
                    spl_reference: str | None = None) -> dict[str, Any]:
    """Every per-episode metric from a ``trajectory.json`` object (see ``Simulator.trajectory_json``)."""
    cfg = traj.get("config", {})
    d = float(success_distance if success_distance is not None else cfg.get("success_distance", 2.0))
    ref = spl_reference or cfg.get("spl_reference", "gt_path")
    poses, steps, goal = traj["poses"], traj["steps"], traj["goal"]
    final = poses[-1]
    stopped = bool(steps) and steps[-1]["action"] == "[STOP]"
    sr = success(final, goal, stopped, d)
    travelled = path_length(poses)
    l_ref = float(traj["gt_length"]) if ref == "gt_path" else distance(traj["start"], goal)
    blocked = [bool(s["blocked"]) for s in steps]
    n_coll = collision_events(blocked)
    closest = min(distance(p, goal) for p in poses)  # poses[0] is the start
    return {
        "episode_id": traj["episode_id"],
        "SR": sr,
        "NE": round(distance(final, goal), 4),
        "oracle_SR": int(closest < d),
        "min_distance": round(closest, 4),
        "SPL": round(spl(sr, l_ref, travelled), 4),
        "path_length": round(travelled, 4),
        "reference_length": round(l_ref, 4),
        "stopped": stopped,
        "end": traj.get("end"),
        "steps": len(steps),
        "time_s": round(len(steps) * STEP_S, 3),
        "collisions": n_coll,
        "blocked_steps": sum(blocked),
        "contact_s": round(sum(blocked) * STEP_S, 3),
        "collisions_per_m": round(n_coll / travelled, 4) if travelled > 0 else None,
        "early_stop": bool(stopped and steps[-1].get("early_stop")),
        "hits": sorted({s["hit"]["what"] for s in steps if s.get("hit")}),
        "tea": tea_counts(steps),
    }


def aggregate(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Closed-loop benchmark numbers over episodes (None when there are none)."""
    n = len(rows)

    def mean(key):
        return sum(float(r[key]) for r in rows) / n if n else None

    metres = sum(float(r["path_length"]) for r in rows)
    coll = sum(int(r["collisions"]) for r in rows)
    tea = {k: sum(int(r.get("tea", {}).get(k, 0)) for r in rows) for k in TEA_KEYS}
    ends = dict(Counter(str(r.get("end")) for r in rows))
    return {
        "count": n,
        "SR": mean("SR"),
        "NE": mean("NE"),
        "oracle_SR": mean("oracle_SR"),
        "SPL": mean("SPL"),
        "collisions_per_episode": mean("collisions"),
        "collisions": coll,
        "collisions_per_m": coll / metres if metres > 0 else None,
        "contact_s_per_episode": mean("contact_s"),
        "blocked_steps": sum(int(r["blocked_steps"]) for r in rows),
        "early_stops": sum(bool(r["early_stop"]) for r in rows),
        "early_stop_rate": mean("early_stop"),
        "path_length_m": metres,
        "ends": ends,
        "tea": tea,
    }
