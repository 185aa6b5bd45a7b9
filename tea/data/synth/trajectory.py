"""Episode trajectories: FORWARD legs joined by in-place rotations, with hand-annotation-like labels.

The label times *are* the truth: durations are drawn, the boundaries are rounded to 2 (sometimes 3)
decimals like a human annotator would write them, and the motion is then integrated from the rounded
boundaries, so ``length`` and every frame agree exactly with ``label.json``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from tea.core.types import FORWARD, LABEL_END_SENTINEL, LEFT, RIGHT, STOP, WAIT, LabelSpan

Pose = tuple[float, float, float]  # x, y, heading (rad, CCW from +x)


@dataclass
class Motion:
    """One label segment with its motion: poses at start/end and the rates in between."""

    action: str
    t0: float
    t1: float
    pose0: Pose
    pose1: Pose


@dataclass
class Trajectory:
    speed: float  # m/s while FORWARD
    omega: float  # rad/s while rotating
    motions: list[Motion]
    labels: list[LabelSpan]
    legs: list[tuple[Pose, Pose]]  # (start, end) pose of each FORWARD leg
    turns: list[tuple[str, float]] = field(default_factory=list)  # ("left"/"right", degrees) between legs

    @property
    def stop_time(self) -> float:
        return self.labels[-1].start

    @property
    def length(self) -> float:
        return sum(math.hypot(b[0] - a[0], b[1] - a[1]) for a, b in self.legs)

    @property
    def stop_pose(self) -> Pose:
        return self.motions[-1].pose1

    def pose_at(self, t: float) -> Pose:
        for m in self.motions:
            if t < m.t1:
                return _interp(m, max(t, m.t0))
        return self.stop_pose

    def polyline(self) -> np.ndarray:
        """The path on the ground: start of leg 1, then each leg's end. (n+1, 2)."""
        pts = [self.legs[0][0][:2]] + [b[:2] for _, b in self.legs]
        return np.array(pts, float)


def _interp(m: Motion, t: float) -> Pose:
    if m.t1 <= m.t0:
        return m.pose1
    f = (t - m.t0) / (m.t1 - m.t0)
    x0, y0, h0 = m.pose0
    x1, y1, h1 = m.pose1
    return (x0 + f * (x1 - x0), y0 + f * (y1 - y0), h0 + f * (h1 - h0))


def seg_distance(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance from points p (n, 2) to segment ab."""
    ab = b - a
    t = np.clip(((p - a) @ ab) / max(float(ab @ ab), 1e-12), 0.0, 1.0)
    return np.hypot(*(p - (a + t[:, None] * ab)).T)


def path_distance(p: np.ndarray, poly: np.ndarray) -> np.ndarray:
    """Distance from points p (n, 2) to a polyline (m, 2)."""
    p = np.atleast_2d(np.asarray(p, float))
    d = np.full(len(p), np.inf)
    for i in range(len(poly) - 1):
        d = np.minimum(d, seg_distance(p, poly[i], poly[i + 1]))
    return d


def _legs_ok(poly: np.ndarray, min_gap: float) -> bool:
    """Non-adjacent legs stay ``min_gap`` apart (no loops, room for scenery between)."""
    n = len(poly) - 1
    for i in range(n):
        samples = poly[i] + np.linspace(0, 1, 12)[:, None] * (poly[i + 1] - poly[i])
        for j in range(n):
            if abs(i - j) <= 1:
                continue
            if seg_distance(samples, poly[j], poly[j + 1]).min() < min_gap:
                return False
    return True


def plan_trajectory(rng: np.random.Generator, n_legs: int, max_tries: int = 200) -> Trajectory:
    """Draw ``n_legs`` FORWARD legs (2-5 m) joined by 50-110 degree turns; optional leading [WAIT]."""
    speed = float(rng.uniform(0.6, 1.0))
    omega = math.radians(float(rng.uniform(30.0, 45.0)))
    for _ in range(max_tries):
        dists = rng.uniform(2.0, 5.0, n_legs)
        dists[0] = rng.uniform(2.5, 5.5)
        dirs = rng.choice(["left", "right"], n_legs - 1)
        angles = rng.uniform(50.0, 110.0, n_legs - 1)
        h0 = math.pi / 2 + float(rng.uniform(-0.3, 0.3))
        h = h0
        pts = [np.zeros(2)]
        for i in range(n_legs):
            if i:
                h += math.radians(angles[i - 1]) * (1 if dirs[i - 1] == "left" else -1)
            pts.append(pts[-1] + dists[i] * np.array([math.cos(h), math.sin(h)]))
        if _legs_ok(np.array(pts), 3.5):
            break
    # durations -> rounded boundaries (annotator precision), then integrate the motion from them
    digits = 3 if rng.random() < 0.3 else 2
    plan: list[tuple[str, float]] = []
    if rng.random() < 0.55:
        plan.append((WAIT, float(rng.uniform(0.3, 1.8))))
    for i in range(n_legs):
        if i:
            act = LEFT if dirs[i - 1] == "left" else RIGHT
            plan.append((act, math.radians(angles[i - 1]) / omega))
        plan.append((FORWARD, dists[i] / speed))
    bounds = [0.0]
    acc = 0.0
    for _, d in plan:
        acc += d
        b = round(acc, digits)
        if b <= bounds[-1]:
            b = round(bounds[-1] + 10 ** -digits, digits)
        bounds.append(b)
    labels = [LabelSpan(bounds[i], bounds[i + 1], a) for i, (a, _) in enumerate(plan)]
    labels.append(LabelSpan(bounds[-1], LABEL_END_SENTINEL, STOP))

    x, y, hd = 0.0, 0.0, h0
    motions: list[Motion] = []
    legs: list[tuple[Pose, Pose]] = []
    turns: list[tuple[str, float]] = []
    for sp in labels[:-1]:
        dur = sp.end - sp.start
        p0 = (x, y, hd)
        if sp.action == FORWARD:
            x += speed * dur * math.cos(hd)
            y += speed * dur * math.sin(hd)
        elif sp.action == LEFT:
            hd += omega * dur
            turns.append(("left", math.degrees(omega * dur)))
        elif sp.action == RIGHT:
            hd -= omega * dur
            turns.append(("right", math.degrees(omega * dur)))
        p1 = (x, y, hd)
        motions.append(Motion(sp.action, sp.start, sp.end, p0, p1))
        if sp.action == FORWARD:
            legs.append((p0, p1))
    return Trajectory(speed, omega, motions, labels, legs, turns)
