"""The closed-loop simulator (docs/closed_loop.md, "The simulator"): a synthetic episode's world, start pose and
goal; ``step(action)`` advances 0.2 s, and a move whose swept footprint hits something is blocked (or, with
``collision: end``, ends the episode). Deterministic: no random draws after the world.

``SimulatorFrames`` is the loop's closed-loop frame source: it renders the frame for the current tick and is
told the chosen action. For TEA steps whose rethink changed the action it also asks the simulator what the
decided action would have done (collision? early stop?), so the TEA counts are against ground truth.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Annotated, Any, Literal

import numpy as np

from tea.core.params import NEUTRAL, NONNEG, POS
from tea.core.types import FORWARD, LEFT, RIGHT, STEP_MS, STEP_S, STOP, Frame, encode_array, to_ms
from tea.data.synth.gt import ROBOTS, traversability_lut
from tea.data.synth.render import Renderer
from tea.data.synth.world import STUFF_IDS

from .footprint import CollisionMap, Footprint, Hit
from .metrics import distance
from .scene import SyntheticScene, load_scene

COLLISION_POLICIES = ("block", "end")
SPL_REFERENCES = ("gt_path", "euclidean")


@dataclass(frozen=True)
class SimConfig:
    robot: Literal[ROBOTS] = "dog"  # traversability rules (tea.data.synth.gt) that decide what blocks
    footprint: Footprint = field(default_factory=Footprint)
    clearance_height: Annotated[float, POS] = 0.6  # parts entirely above this (canopies, roofs) do not block
    collision: Literal[COLLISION_POLICIES] = "block"  # block | end
    time_limit_factor: Annotated[float, POS] = 2.0  # x label stop time
    success_distance: Annotated[float, POS] = 2.0  # m: SR, oracle SR, early stops
    early_stop_lookahead: Annotated[float, NONNEG] = 0.5  # m of free ground ahead that makes a far STOP "early"
    spl_reference: Literal[SPL_REFERENCES] = "gt_path"  # gt_path (the labelled path length) | euclidean (start -> goal)
    agent_jpeg: bool = True  # the agent sees the frame JPEG round-tripped at the split's quality, as in A2A
    figure: Annotated[bool, NEUTRAL] = True  # top-down map per episode

    @classmethod
    def from_dict(cls, d: dict[str, Any] | None) -> "SimConfig":
        d = dict(d or {})
        fp = d.pop("footprint", None) or {}
        d.pop("run_suffix", None)  # naming only (conf/config.yaml)
        unknown = set(d) - set(cls.__dataclass_fields__)
        if unknown:
            raise ValueError(f"sim: unknown key(s) {sorted(unknown)}")
        try:
            return cls(footprint=Footprint(**fp), **d)
        except TypeError as e:
            raise ValueError(f"sim.footprint: {e}") from None

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def time_limit_ticks(label_stop_time: float, factor: float) -> int:
    """Steps the agent gets: ceil(factor x label stop time / 0.2 s), at least one."""
    return max(1, -(-int(round(factor * to_ms(label_stop_time))) // STEP_MS))


@dataclass
class SimStep:
    tick: int
    action: str | None
    pose: tuple[float, float, float]  # after the step
    moved: float  # metres travelled this step
    blocked: bool = False
    hit: Hit | None = None
    early_stop: bool | None = None  # STOP steps: far from the goal with open ground ahead
    tea: dict[str, Any] | None = None  # TEA step: alarm, decided/final action, GT counterfactuals

    def to_json(self) -> dict[str, Any]:
        return {
            "tick": self.tick, "action": self.action, "pose": [round(v, 5) for v in self.pose],
            "moved": round(self.moved, 5), "blocked": self.blocked,
            "hit": self.hit.to_json() if self.hit else None, "early_stop": self.early_stop, "tea": self.tea,
        }


class Simulator:
    def __init__(self, scene: SyntheticScene, cfg: SimConfig | None = None):
        self.scene = scene
        self.cfg = cfg or SimConfig()
        self.fp = self.cfg.footprint
        self._renderer = None
        self._last: tuple | None = None  # (pose, image, ids) of the last observation
        self.cmap = CollisionMap(scene.world, self.cfg.robot, self.cfg.clearance_height)
        self.max_ticks = time_limit_ticks(scene.traj.stop_time, self.cfg.time_limit_factor)
        self.goal = scene.goal
        self.reset()

    @classmethod
    def from_episode(cls, episode, cfg: SimConfig | None = None) -> "Simulator":
        return cls(load_scene(episode), cfg)

    # ------------------------------------------------------------------ state
    def reset(self, pose: tuple[float, float, float] | None = None) -> None:
        self.pose = tuple(float(v) for v in (pose or self.scene.start))
        self.start = self.pose
        self.tick = 0
        self.done = False
        self.end: str | None = None  # stop | time_limit | collision
        self.steps: list[SimStep] = []

    def distance_to_goal(self, pose=None) -> float:
        return distance(pose or self.pose, self.goal)

    # ------------------------------------------------------------------ rendering
    @property
    def renderer(self):
        """The generator's renderer for this world, built on first use (its textures take a moment)."""
        if self._renderer is None:
            self._renderer = Renderer(self.scene.camera, self.scene.world, texture_seed=self.scene.texture_seed)
        return self._renderer

    def render_at(self, pose) -> tuple[np.ndarray, np.ndarray]:
        """The generator's frame (BGR uint8) and instance ids at ``pose``: the same renderer, bit for bit."""
        return self.renderer.render(tuple(float(v) for v in pose))

    def observe(self) -> tuple[np.ndarray, np.ndarray]:
        """(image the agent sees, instance ids) at the current pose. A pose that did not change (blocked move,
        null action) reuses the last frame: the renderer is deterministic, so it would draw the same pixels."""
        if self._last is not None and self._last[0] == self.pose:
            return self._last[1].copy(), self._last[2]  # a copy: the agent may draw on what it gets
        img, ids = self.render_at(self.pose)
        if self.cfg.agent_jpeg:
            img = jpeg_round_trip(img, self.scene.jpeg_quality)
        self._last = (self.pose, img.copy(), ids)
        return img, ids

    # ------------------------------------------------------------------ motion
    def _target(self, action: str | None, pose) -> tuple[float, float, float]:
        x, y, h = pose
        if action == FORWARD:
            d = self.scene.speed * STEP_S
            return (x + d * math.cos(h), y + d * math.sin(h), h)
        if action == LEFT:
            return (x, y, h + self.scene.omega * STEP_S)
        if action == RIGHT:
            return (x, y, h - self.scene.omega * STEP_S)
        return pose

    def probe(self, action: str | None, pose=None) -> Hit | None:
        """What ``action`` from ``pose`` (default: now) would run into; None when the move is free."""
        pose = pose or self.pose
        if action == FORWARD:
            return self.cmap.forward_hit(self.fp, pose, self.scene.speed * STEP_S)
        if action in (LEFT, RIGHT):
            return self.cmap.rotation_hit(self.fp, pose, (1 if action == LEFT else -1) * self.scene.omega * STEP_S)
        return None

    def is_early_stop(self, pose=None) -> bool:
        """A STOP here is early: the goal is not within the success distance and the ground ahead is open."""
        pose = pose or self.pose
        if self.distance_to_goal(pose) < self.cfg.success_distance:
            return False
        return self.cmap.forward_hit(self.fp, pose, self.cfg.early_stop_lookahead) is None

    def step(self, action: str | None, tea: dict[str, Any] | None = None) -> SimStep:
        if self.done:
            raise RuntimeError(f"{self.scene.episode_id}: step after the episode ended ({self.end})")
        before = self.pose
        rec = SimStep(self.tick, action, before, 0.0, tea=tea)
        if action == STOP:
            rec.early_stop = self.is_early_stop()
            self.done, self.end = True, "stop"
        else:
            hit = self.probe(action)
            if hit is not None:
                rec.blocked, rec.hit = True, hit
                if self.cfg.collision == "end":
                    self.done, self.end = True, "collision"
            else:
                self.pose = self._target(action, before)
                rec.pose = self.pose
                rec.moved = math.hypot(self.pose[0] - before[0], self.pose[1] - before[1])
        self.steps.append(rec)
        self.tick += 1
        if not self.done and self.tick >= self.max_ticks:
            self.done, self.end = True, "time_limit"
        return rec

    # ------------------------------------------------------------------ record
    def trajectory_json(self) -> dict[str, Any]:
        """The run as plain data: everything ``tea.sim.metrics`` needs (the ``trajectory.json`` file)."""
        traj = self.scene.traj
        return {
            "episode_id": self.scene.episode_id,
            "start": [round(v, 5) for v in self.start],
            "goal": [round(v, 5) for v in self.goal],
            "gt_path": [[round(float(a), 4), round(float(b), 4)] for a, b in self.scene.gt_path],
            "gt_length": round(float(traj.length), 4),
            "label_stop_time": float(traj.stop_time),
            "time_limit_ticks": self.max_ticks,
            "speed_mps": round(self.scene.speed, 5),
            "rotation_dps": round(math.degrees(self.scene.omega), 4),
            "end": self.end,
            "config": self.cfg.to_json(),
            "poses": [[round(v, 5) for v in self.start]] + [[round(v, 5) for v in s.pose] for s in self.steps],
            "steps": [s.to_json() for s in self.steps],
        }


def jpeg_round_trip(img: np.ndarray, quality: int) -> np.ndarray:
    import cv2

    return cv2.imdecode(np.frombuffer(encode_array(img, "jpeg", quality), np.uint8), cv2.IMREAD_COLOR)


class SimulatorFrames:
    """Closed-loop frame source for ``tea.runtime.loop.run_episode``: frame(tick) renders, advance(tick, record) moves."""

    closed_loop = True

    def __init__(self, sim: Simulator):
        self.sim = sim
        self.last_tick = sim.max_ticks - 1
        self._tick: int | None = None
        self._img: np.ndarray | None = None
        self._frame = None  # the tea.core.types.Frame of _img, handed to the agent
        self._ids: np.ndarray | None = None
        self._luts: dict[str, np.ndarray] = {}

    def frame(self, tick: int):
        if tick != self.sim.tick:
            raise RuntimeError(f"closed loop: frame for tick {tick} asked at simulator tick {self.sim.tick}")
        img, self._ids = self.sim.observe()
        if img is not self._img or self._frame is None:  # the same pose gives the same array: keep its Frame (digest)
            self._frame = Frame.from_array(img, tick=tick)
        self._img, self._tick = img, tick
        return self._frame

    def image(self, tick: int):
        """The Frame the agent saw at ``tick`` (evidence); only the current one is kept."""
        if tick != self._tick or self._frame is None:
            raise KeyError(f"closed loop keeps only the current frame (tick {self._tick}), asked {tick}")
        return self._frame

    def gt_traversability(self, tick: int, robot: str = "dog") -> np.ndarray:
        """Exact traversability mask of the current frame (1 / 0 / 255), rendered with it."""
        if tick != self._tick or self._ids is None:
            raise KeyError(f"closed loop keeps only the current frame (tick {self._tick}), asked {tick}")
        if robot not in self._luts:
            inst = {i: {"class": c, "height": 0.0} for c, i in STUFF_IDS.items()}
            inst.update({i: v.to_dict() for i, v in self.sim.scene.world.instances.items()})
            self._luts[robot] = traversability_lut(robot, inst)
        lut = self._luts[robot]
        return lut[np.minimum(self._ids, len(lut) - 1)]

    def advance(self, tick: int, rec) -> bool:
        """Apply the step's final action; True when the episode is over (STOP, collision end, time limit)."""
        self.sim.step(rec.action, tea=self._tea_event(rec))
        return self.sim.done

    def _tea_event(self, rec) -> dict[str, Any] | None:
        if rec.alarm is None:  # TEA did not run on this step
            return None
        decided = rec.decision.action if rec.decision is not None else None
        ev: dict[str, Any] = {"alarm": bool(rec.alarm), "decided": decided, "final": rec.action,
                              "rethink": rec.rethink is not None}
        if rec.rethink is not None and decided != rec.action:
            sim = self.sim
            ev["decided_collides"] = sim.probe(decided) is not None
            ev["final_collides"] = sim.probe(rec.action) is not None
            ev["decided_early_stop"] = decided == STOP and sim.is_early_stop()
            ev["decided_good_stop"] = decided == STOP and sim.distance_to_goal() < sim.cfg.success_distance
        return ev
