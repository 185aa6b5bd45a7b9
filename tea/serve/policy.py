"""The served policy: sessions over the same build and agent as ``run.py`` (``tea.runtime.build``), recorded as a run
folder (``tea.runtime.run_folder``; docs/serving.md says what is written).

Synchronous and thread-safe: the websocket server calls ``start`` / ``step`` / ``end`` from its worker threads, one
call at a time per session and many sessions at once, so a local model batches across robots as it batches across
episodes (``tea.core.batching.EPISODES`` counts the sessions in flight).
"""

from __future__ import annotations

import contextlib
import logging
import os
import shutil
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, OmegaConf

from tea.core import secrets
from tea.core.batching import EPISODES
from tea.core.errors import EpisodeError, FatalError, PreflightError
from tea.core.frames import frame_problem, size_problem
from tea.core.jsonio import atomic_write_json
from tea.core.types import Episode, Frame, StepRecord, frame_name
from tea.eval import results
from tea.score.protocol import evaluate_episode, get_protocol
from tea.method.agent import AgriVLNAgent, EpisodeState, PlanFailed
from tea.runtime.build import Components, build_agent
from tea.runtime.config import validate
from tea.runtime.loop import EpisodeRun
from tea.runtime.preflight import one_line, run_preflight, used_models
from tea.runtime.run_folder import RunFolder, config_hash, plain_config
from tea.runtime.runner import Runner

log = logging.getLogger("tea.serve")
SERVE_KEY = "serve"


class StepRefused(Exception):
    """A request this session cannot serve now (``code`` of ``tea.serve.protocol``); the session goes on."""

    def __init__(self, code: str, message: str):
        super().__init__(message)
        self.code = code


@dataclass
class Session:
    """One robot's episode: the agent's state, the records so far, the frames received."""

    episode: Episode
    tmp: Path
    state: EpisodeState | None = None
    records: list[StepRecord] = field(default_factory=list)
    error: str | None = None
    started: float = field(default_factory=time.perf_counter)
    calls_before: int = 0
    ended: bool = False
    folder_name: str = ""
    lock: threading.Lock = field(default_factory=threading.Lock)
    _track: contextlib.ExitStack = field(default_factory=contextlib.ExitStack)

    @property
    def last_tick(self) -> int:
        return self.records[-1].tick if self.records else -1


def run_config(cfg: DictConfig) -> DictConfig:
    """The config without its ``serve`` node: what the run schema checks and the config hash covers."""
    plain = OmegaConf.to_container(cfg, resolve=False)
    plain.pop(SERVE_KEY, None)
    return OmegaConf.create(plain)


class Policy:
    """The agent of a config, its pre-flight, and the run folder its sessions are written to."""

    def __init__(self, cfg: DictConfig, out_dir: str | Path, labels: bool = False, max_pixels: int | None = None):
        self.cfg = run_config(cfg)
        validate(self.cfg)
        secrets.install_logging()
        secrets.register_environment()
        secrets.register_config(OmegaConf.to_container(self.cfg, resolve=True))
        self.out = Path(out_dir)
        self.protocol = get_protocol(self.cfg.protocol)
        self.components = Components(self.cfg)
        self.max_pixels = max_pixels
        try:
            self.agent = build_agent(self.cfg, self.components)
        except Exception as e:
            raise PreflightError(one_line(f"could not build the agent: {type(e).__name__}: {e}")) from None
        if not isinstance(self.agent, AgriVLNAgent) and type(self.agent).__name__ == "OracleAgent":
            raise FatalError("config error: the oracle agent replays labels; it cannot serve a robot")
        self.labels: dict[str, Episode] = {}
        self._want_labels = labels
        self._lock = threading.Lock()
        self._names: set[str] = set()
        self.folder: RunFolder | None = None
        self.config_hash = config_hash(plain_config(self.cfg))

    # ------------------------------------------------------------------ start / stop
    def preflight(self) -> None:
        """Models checked and loaded (and the labelled dataset, with ``labels``) before the first session."""
        uses_tea = bool(getattr(self.agent, "uses_tea", False))
        data = run_preflight(self.cfg, used_models(self.agent, self.components),
                             self.components.segmenter if uses_tea else None, dataset=self._want_labels)
        if data is not None:
            self.labels = {ep.episode_id: ep for ep in data.episodes}

    model_names = Runner.model_names  # {role: name}: the runner's, over the same agent and components
    stand_in = property(Runner.is_stand_in)

    def open(self) -> None:
        """Lock and prepare the run folder (config.yaml, run.json), as ``run.py`` does."""
        self.folder = RunFolder(self.out)
        self.folder.prepare(self.cfg, {"agent": self.agent.name, "models": self.model_names(),
                                       "stand_in": self.stand_in, "protocol": self.protocol.name, "shard": None,
                                       "served": True})

    def close(self) -> dict[str, Any] | None:
        """Release the folder; with labels, the summary over the scored episodes (the folder rule of run.py)."""
        if self.folder is None:
            return None
        summary = None
        try:
            scored = [self.labels[p.name] for p in sorted(self.out.iterdir())
                      if p.name in self.labels and (p / results.EVALUATE_FILE).is_file()]
            if scored:
                summary, _, _ = results.write_run_summaries(
                    self.out, scored, self.protocol, context={"name": str(self.cfg.name), "agent": self.agent.name,
                                                              "models": self.model_names(), "stand_in": self.stand_in,
                                                              "mode": "served"})
            tea = getattr(self.agent, "tea", None)
            if tea is not None:
                tea.close()
        finally:
            self.folder.close()
            self.folder.release()
            self.folder = None
        return summary

    # ------------------------------------------------------------------ sessions
    def start(self, episode_id: str, instruction: str) -> tuple[Session, list[dict[str, Any]]]:
        """A new episode: the agent's plan (``PlanFailed`` when the STL module gave no usable list)."""
        assert self.folder is not None, "open() first"
        labelled = self.labels.get(episode_id)
        scene = labelled.scene if labelled is not None else episode_id.rpartition("_")[0] or "robot"
        episode = Episode(episode_id=episode_id, scene=scene, instruction=instruction, length=-1.0,
                          labels=labelled.labels if labelled is not None else ())
        if labelled is not None:
            episode.length, episode.ground = labelled.length, labelled.ground
        with self._lock:  # the episode's folder: its id; a second episode of the id gets <id>__2 (never overwritten)
            name, n = episode_id, 1
            while name in self._names or (self.out / name).exists():
                n += 1
                name = f"{episode_id}__{n}"
            self._names.add(name)
        tmp = self.folder.temp(name)
        (tmp / "frames").mkdir()
        atomic_write_json(tmp / "info.json", {"episode_id": episode_id, "instruction": instruction,
                                              "length": episode.length})
        s = Session(episode, tmp, folder_name=name)
        s._track.enter_context(EPISODES.track())
        try:
            s.state = self.agent.reset(episode)
        except PlanFailed as e:
            s.error = str(e)
            s.calls_before = e.plan.attempts if e.plan else 0
            s.state = EpisodeState(episode, plan=e.plan)
            self.end(s, "plan_failed")  # recorded as run.py records it: scored as an episode without predictions
            raise
        return s, [dict(vars(t)) if not isinstance(t, dict) else t for t in s.state.subtasks]

    def frame(self, tick: int, image: bytes | np.ndarray) -> Frame:
        """The received image as the agent's Frame, its size and encoding checked as a dataset's frames are."""
        if isinstance(image, np.ndarray):
            problem = size_problem((image.shape[1], image.shape[0]), self.max_pixels)
            if problem:
                raise StepRefused("too_large", f"image array: {problem}")
            return Frame.from_array(image, tick=tick)
        fmt = "png" if image[:8] == b"\x89PNG\r\n\x1a\n" else "jpeg" if image[:2] == b"\xff\xd8" else None
        if fmt is None:
            raise StepRefused("bad_request", "image: neither JPEG nor PNG bytes")
        problem = frame_problem(image, self.max_pixels)
        if problem:
            raise StepRefused("too_large" if "pixels" in problem else "bad_request", f"image: {problem}")
        return Frame(source=image, source_format=fmt, tick=tick)

    def step(self, s: Session, tick: int, image: bytes | np.ndarray) -> StepRecord:
        if s.ended or s.error is not None:
            raise StepRefused("no_episode", f"episode {s.episode.episode_id} ended: {s.error or 'episode_end'}")
        if tick <= s.last_tick:
            raise StepRefused("bad_request", f"tick {tick} is not after the last answered tick {s.last_tick}")
        frame = self.frame(tick, image)
        try:  # a frame is decoded only if a role needs pixels, as in run.py; one that fails to decode is refused
            rec = self.agent.act(s.state, tick, frame)
        except EpisodeError as e:
            raise StepRefused("bad_request", f"image: {e.reason}") from None
        rec.tea_result = None  # the record keeps no masks (memory stays flat over a long session)
        with s.lock:
            if s.ended:  # answered after its deadline: the episode was ended and recorded without it
                raise StepRefused("no_episode", f"episode {s.episode.episode_id} ended: {s.error}")
            jpeg = frame.source_format == "jpeg" and frame.source is not None  # then the camera's own bytes are kept
            (s.tmp / "frames" / frame_name(tick)).write_bytes(frame.source if jpeg else frame.encoded("jpeg", 95)[0])
            s.records.append(rec)
        return rec

    def end(self, s: Session, reason: str | None = None) -> int:
        """Write the episode's folder (run files; evaluate.json when its labels are known); returns its steps."""
        assert self.folder is not None
        with s.lock:
            if s.ended:
                return len(s.records)
            s.ended = True
            records = list(s.records)
        try:
            run = EpisodeRun(s.episode, "served", records=records, subtasks=list(s.state.subtasks if s.state else []),
                             state=s.state, error=s.error, calls=s.state.calls if s.state else s.calls_before,
                             wall_s=time.perf_counter() - s.started)
            self.folder.write_run_files(s.tmp, run)
            extra = {"calls": run.calls, "steps": len(run.records), "wall_s": round(run.wall_s, 3),
                     "error": s.error, "ended": reason or "episode_end", "scene": s.episode.scene,
                     "served": True, "n_subtasks": len(run.subtasks) if run.subtasks else None}
            name = s.folder_name
            if s.episode.labels:
                res = evaluate_episode(s.episode, run.predictions, run.states_log,
                                       len(run.subtasks) if run.subtasks else None, self.protocol)
                self.folder.commit(s.tmp, name, res, extra)
            else:  # no labels: the folder is rescored later (tea-eval DATA_ROOT RUN) when they exist
                atomic_write_json(s.tmp / "episode.json", extra)
                os.replace(s.tmp, self.out / name)
                self.folder.drop(s.tmp)
            log.info("%s: %d steps recorded (%s)", s.episode.episode_id, len(run.records), extra["ended"])
            return len(run.records)
        except BaseException:
            shutil.rmtree(s.tmp, ignore_errors=True)
            raise
        finally:
            s._track.close()

    def discard(self, s: Session) -> None:
        s._track.close()
        if self.folder is not None:
            self.folder.drop(s.tmp)


def reply_fields(rec: StepRecord, uses_tea: bool) -> dict[str, Any]:
    """The ``action`` message's fields of one step (TEA's null when the agent has none)."""
    thoughts = {"decision": rec.decision.thought if rec.decision else None}
    if rec.rethink is not None:
        thoughts["rethink"] = rec.rethink.thought
    if rec.tea_thought:
        thoughts["tea"] = rec.tea_thought
    return {"tick": rec.tick, "action": rec.action,
            "alarm": rec.alarm if uses_tea else None,
            "s_plus": rec.s_plus if uses_tea else None, "s_minus": rec.s_minus if uses_tea else None,
            "rethought": rec.rethink is not None, "thoughts": thoughts}

