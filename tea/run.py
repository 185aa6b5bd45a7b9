"""Build from config, run episodes (resumable, concurrent), write the run folder, return the objective.

Run folder ``results/<name>/`` (the local source of truth; trackers only mirror it):
  ``config.yaml``        the resolved config (secrets redacted), ``run.json`` its hash, prompt hashes, models
  ``{episode_id}/``      ``STL.json``, ``log.json``, ``predict.json``, ``evaluate.json`` (the published format, so
                         ``tea-eval`` rescores it), ``steps.jsonl`` (every thought, raw reply, timing, token count),
                         ``plan.json``, ``tea_metrics.json`` (synthetic GT only), ``evidence/`` (alarm steps)
  ``summary.json``       the aggregate and the paper's breakdowns; ``errors.json`` what was skipped and why
``mode=closed_loop`` (``tea.sim``): the same layout, scored by the simulator: each episode folder adds
``trajectory.json`` (poses, blocked steps, TEA counterfactuals), ``closed_loop.json`` (its metrics) and
``topdown.png``; ``evaluate.json`` holds the closed-loop SR / NE; summary.json adds SPL, collisions, ...
Each episode folder is written to a temporary name and renamed when complete, so a crash or Ctrl-C leaves every
finished episode on disk and nothing half-written; rerunning the same name skips finished episodes.

Start-up order (docs/fail_fast.md): validate the config (``tea.config_schema``) -> pre-flight every component
(``tea.preflight``) -> lock the run folder (``tea.runlock``) -> write the run folder. A ``FatalError`` on the way
writes nothing, prints one line and exits non-zero (a multirun job is marked failed; the sweeper never sees 0.0).
"""

from __future__ import annotations

import copy
import functools
import gc
import hashlib
import json
import logging
import os
import shutil
import sys
import threading
import time
from concurrent.futures import Future, ThreadPoolExecutor, as_completed
from dataclasses import fields
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from tea import prompts
from tea import secrets
from tea.errors import FatalError, PreflightError, RunFailed
from tea.secrets import redact

log = logging.getLogger("tea")

# transport-only settings of a model backend: how requests travel, never what they say or what comes back
_TRANSPORT = ("timeout_s", "max_retries", "backoff_s", "backoff_max_s", "backoff_jitter", "base_url", "api_key_env",
              "batch_concurrency", "device_map", "transport")
# settings that do not change any episode's result: a resumed run may differ in these (dotted paths)
_VOLATILE = (
    "workers", "progress", "resume", "out_dir", "shard", "tracker", "sweep_name", "name", "cache", "evidence", "metrics",
    "preflight", "objective",
    "dataset.ids", "dataset.scenes", "dataset.limit", "dataset.root.workers", "dataset.root.cache_dir",
    "dataset.root.episodes_per_scene",  # synthetic episodes depend on (seed, scene, n) only: a larger split adds some
    "dataset.root.progress", "sim.figure",
    *(f"{role}.{k}" for role in ("vlm", "llm", "classifier") for k in _TRANSPORT),
    "segmenter.device", "segmenter.points_per_batch",  # placement and batching of the same computation
    "tea.speculative", "tea.pool_workers", "writer_threads",  # execution order only: decisions and results are identical
    "vlm.max_concurrency", "llm.max_concurrency", "classifier.max_concurrency",
)
RUN_LOG = "run.log"
_LOG_FORMAT = "[%(asctime)s][%(name)s][%(levelname)s] - %(message)s"
STAND_IN = "heuristic"  # model names starting so are the rule-based stand-in: results are labelled as such


def plain_config(cfg: DictConfig) -> dict[str, Any]:
    return redact(OmegaConf.to_container(cfg, resolve=True))


def config_hash(cfg_dict: dict[str, Any]) -> str:
    import copy

    stable = copy.deepcopy(cfg_dict)
    if stable.get("mode") != "closed_loop":  # the simulator's settings change no open-loop result
        stable.pop("sim", None)
    for path in _VOLATILE:
        parent = stable
        for part in path.split(".")[:-1]:
            parent = parent.get(part) if isinstance(parent, dict) else None
            if parent is None:
                break
        if isinstance(parent, dict):
            parent.pop(path.split(".")[-1], None)
    return hashlib.sha256(json.dumps(stable, sort_keys=True, default=str).encode()).hexdigest()[:16]


def prompt_hashes() -> dict[str, str]:
    from tea import decide, plan, tea_module

    return prompts.digests(plan.PROMPT_NAMES + decide.PROMPT_NAMES + tea_module.PROMPT_NAMES)


def _decision_json(d) -> dict[str, Any] | None:
    # a Decision holds plain values only: a shallow copy is asdict()'s result without its recursive deep copy
    return None if d is None else {f.name: getattr(d, f.name) for f in fields(d)}


def step_json(rec) -> dict[str, Any]:
    return {
        "tick": rec.tick,
        "time": rec.time,
        "action": rec.action,
        "decision": _decision_json(rec.decision),
        "rethink": _decision_json(rec.rethink),
        "alarm": rec.alarm,
        "s_plus": rec.s_plus,
        "s_minus": rec.s_minus,
        "tea_thought": rec.tea_thought,
        "positive": rec.positive,
        "negative": rec.negative,
        "n_segments": rec.n_segments,
        "states": rec.states,
        "timings": rec.timings,
    }


def save_evidence(ep_dir: Path, episode, rec, tea_cfg, frame=None) -> None:
    """Overlays O_i, the map with the zone drawn, both thoughts, S+ and S-: one case-study folder per step.

    ``frame`` is the ``tea.types.Frame`` the agent saw (default: the episode's recorded frame). Bytes that exist
    already are written as they are (the A2A frame's own JPEG; an overlay already encoded at the same JPEG quality);
    everything else is encoded here, on a writer thread."""
    import cv2

    from tea.data.writer import atomic_write_json
    from tea.tea_module import draw_zone
    from tea.types import Frame

    res = rec.tea_result
    out = ep_dir / "evidence" / rec.time.replace("'", "_")
    out.mkdir(parents=True, exist_ok=True)
    frame = episode.frame(rec.tick) if frame is None else frame
    (out / "image.jpg").write_bytes(frame.encoded("jpeg", 92)[0])  # an A2A JPEG: its own bytes
    for i, o in enumerate(res.overlays or [], start=1):
        if isinstance(o, Frame):  # the bytes the classifier was sent when they were JPEG, else encoded now
            data = (o.existing_encoding("jpeg") or o.encoded("jpeg", 85))[0]
        else:
            data = cv2.imencode(".jpg", o, [cv2.IMWRITE_JPEG_QUALITY, 85])[1].tobytes()
        (out / f"segment_{i:02d}.jpg").write_bytes(data)
    cv2.imwrite(str(out / "map.png"), draw_zone(res.map_image, tea_cfg.t_z, tea_cfg.b_z, tea_cfg.h_z),
                [cv2.IMWRITE_PNG_COMPRESSION, 1])
    atomic_write_json(out / "evidence.json", {
        "episode_id": episode.episode_id, "time": rec.time, "tick": rec.tick,
        "decided": rec.decision.action, "decision_thought": rec.decision.thought,
        "alarm": rec.alarm, "s_plus": rec.s_plus, "s_minus": rec.s_minus,
        "tea_thought": rec.tea_thought, "positive": res.tmap.positive, "negative": res.tmap.negative,
        "final": rec.action, "rethink_thought": rec.rethink.thought if rec.rethink else None,
    })


class Writer:
    """Evidence images and per-step ground-truth metrics, off the episode's hot path: a few writer threads and a
    bounded queue (a producer blocks when ``max_pending`` jobs wait, so memory stays flat). ``join(futures)`` waits
    for an episode's jobs and re-raises the first failure, so an episode folder is renamed into place only once
    everything it should hold is on disk."""

    def __init__(self, threads: int = 2, max_pending: int = 64):
        self.threads = max(0, int(threads))
        self._pool = ThreadPoolExecutor(max_workers=self.threads, thread_name_prefix="tea-writer") if self.threads else None
        self._slots = threading.BoundedSemaphore(max(1, int(max_pending)))
        self._lock = threading.Lock()
        self.stats = {"jobs": 0, "cpu_s": 0.0}  # the jobs' own thread CPU (benchmarks report it apart)

    def _timed(self, fn, *args):
        t0 = time.thread_time()
        try:
            return fn(*args)
        finally:
            with self._lock:
                self.stats["jobs"] += 1
                self.stats["cpu_s"] += time.thread_time() - t0

    def submit(self, fn, *args) -> Future:
        if self._pool is None:  # writer_threads=0: inline, as before
            f: Future = Future()
            try:
                f.set_result(self._timed(fn, *args))
            except BaseException as e:
                f.set_exception(e)
            return f
        self._slots.acquire()
        try:
            f = self._pool.submit(self._timed, fn, *args)
        except BaseException:
            self._slots.release()
            raise
        f.add_done_callback(lambda _: self._slots.release())
        return f

    @staticmethod
    def join(futures: list[Future]) -> None:
        for f in futures:
            f.result()

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)


class Cancelled(Exception):
    """Raised inside a worker between steps once the run was interrupted."""


class Runner:
    """One run: a config, a dataset, an agent, a run folder."""

    def __init__(self, cfg: DictConfig):
        from hydra.utils import instantiate

        from tea.build import Components, build_agent, shard_spec, tea_config
        from tea.config_schema import validate
        from tea.evaluate import get_protocol
        from tea.preflight import one_line
        from tea.runlock import RunLock

        validate(cfg)  # first: a wrong type or range stops here, before anything is built
        secrets.install_logging()
        secrets.register_environment()
        secrets.register_config(OmegaConf.to_container(cfg, resolve=True))
        self.cfg = cfg
        self.shard = shard_spec(cfg)  # a shard writes its own folder under out_dir; tea-merge joins them
        self.out = Path(cfg.out_dir)
        if self.shard is not None:
            self.out = self.out / f"shard-{self.shard[0]}-of-{self.shard[1]}"
        self.protocol = get_protocol(cfg.protocol)
        self.components = Components(cfg)
        self.closed_loop = cfg.mode == "closed_loop"
        self.sim_cfg = None
        try:
            self.agent = build_agent(cfg, self.components)
            self.tea_cfg = tea_config(cfg) if getattr(self.agent, "uses_tea", False) else None
            if self.closed_loop:
                from tea.sim.oracle import closed_loop_agent
                from tea.sim.simulator import SimConfig

                try:
                    self.sim_cfg = SimConfig.from_dict(OmegaConf.to_container(cfg.sim, resolve=True) if "sim" in cfg else None)
                except ValueError as e:
                    raise FatalError(f"config error: sim: {e}") from None
                self.agent = closed_loop_agent(self.agent)
            self.tracker = _RedactingTracker(instantiate(cfg.tracker))
        except FatalError:
            raise
        except Exception as e:  # a _target_ that does not import or a constructor that rejects its settings
            raise PreflightError(one_line(f"could not build the run's components: {type(e).__name__}: {e}")) from None
        self.run_lock = RunLock(self.out)
        self.lock = threading.Lock()
        self.stop = threading.Event()  # set on Ctrl-C: workers give up their episode at the next step
        self.infra_errors: list[dict[str, Any]] = []
        self.errors: list[dict[str, Any]] = []
        self.writer = Writer(0)  # replaced by run(): each run has its own writer threads

    # ------------------------------------------------------------------ run folder
    def prepare(self) -> None:
        """Lock the run folder, then write it: stale temps of dead processes out, resume check, config and run.json."""
        from tea.runlock import remove_stale_temps

        cfg_dict = plain_config(self.cfg)
        h = config_hash(cfg_dict)
        self.run_lock.acquire()  # RunFolderBusy (naming the holder's PID) when another process runs this folder
        remove_stale_temps(self.out, depth=1)  # episode folders and atomic-write temps of processes that died
        run_json = self.out / "run.json"
        if run_json.exists() and self.cfg.resume:
            old = json.loads(run_json.read_text())
            if old.get("config_hash") != h:
                raise FatalError(
                    f"{self.out} holds a run of a different config (hash {old.get('config_hash')} != {h}): "
                    "give this run another name (name=...). resume=false starts that folder over and DELETES its "
                    "finished episodes."
                )
        elif run_json.exists() and not self.cfg.resume:
            for p in self.out.iterdir():
                if p.is_dir() and (p / "predict.json").exists():
                    shutil.rmtree(p)
        from tea.data.writer import atomic_write_json, atomic_write_text

        atomic_write_text(self.out / "config.yaml", OmegaConf.to_yaml(OmegaConf.create(cfg_dict)))
        atomic_write_json(run_json, {
            "name": self.cfg.name, "config_hash": h, "agent": self.agent.name,
            "models": self.model_names(), "stand_in": self.is_stand_in(),
            "prompt_hashes": prompt_hashes(), "protocol": self.protocol.name, "mode": self.cfg.mode,
            "started": time.strftime("%Y-%m-%dT%H:%M:%S"), "argv": secrets.redact_argv(sys.argv[1:]),
            "tea_version": _version(),
            "choices": _hydra_choices(),
            "shard": None if self.shard is None else f"{self.shard[0]}/{self.shard[1]}",
        })

    def model_names(self) -> dict[str, str]:
        if not isinstance(self.agent, _agrivln_type()):
            return {}
        roles = ["planner", "decider"] + (["classifier"] if self.agent.uses_tea else [])
        return {r: getattr(self.components.models[r], "name", "?") for r in roles}

    def is_stand_in(self) -> bool:
        return any(n.startswith(STAND_IN) for n in self.model_names().values())

    def finished(self, episode_id: str) -> bool:
        return (self.out / episode_id / "evaluate.json").is_file()

    # ------------------------------------------------------------------ one episode
    def run_one(self, episode) -> dict[str, Any] | None:
        """Run and write one episode. Evidence and GT metrics are taken step by step, then the step's masks and
        images are dropped, so memory stays flat however long the episode or many the masks."""
        from tea.batching import EPISODES
        from tea.loop import run_episode

        frames = self.frame_source(episode)  # closed loop: a broken world fails here, before any folder exists
        tmp = self.out / f".{episode.episode_id}.tmp-{os.getpid()}-{threading.get_ident()}"
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir(parents=True)
        counts = self.new_tea_counts(episode)
        counts_lock = threading.Lock()
        n_evidence = 0
        jobs: list[Future] = []  # this episode's evidence and metric writes, joined before the folder is renamed

        def on_step(run, rec):
            nonlocal n_evidence
            if self.stop.is_set():
                raise Cancelled(episode.episode_id)
            if rec.tea_result is None:
                return
            job_rec = copy.copy(rec)  # the jobs keep the step's masks and images; the run's record drops them now
            rec.tea_result = None
            if self.keep_evidence(job_rec) and n_evidence < self._evidence_max:
                jobs.append(self.writer.submit(save_evidence, tmp, episode, job_rec, self.tea_cfg,
                                               frames.image(job_rec.tick)))
                n_evidence += 1
            if counts is not None:
                # closed loop: the simulator's GT exists for the current pose only, so it is taken now
                gt = self.gt_traversability(frames, job_rec.tick) if frames.closed_loop else None
                jobs.append(self.writer.submit(self.add_tea_counts, counts, frames, job_rec, counts_lock, gt))

        try:
            with EPISODES.track():  # local models' batching schedulers count the episodes in flight
                run = run_episode(self.agent, episode, self.protocol, self.cfg.mode, on_step=on_step, frames=frames)
            self.writer.join(jobs)
            return self.write_episode(episode, run, tmp, counts, frames)
        finally:
            for f in jobs:  # an episode that stopped early: let its jobs finish before its folder goes
                try:
                    f.result()
                except Exception:
                    pass
            if tmp.exists():  # anything that stopped the episode before its rename: leave no half folder
                shutil.rmtree(tmp, ignore_errors=True)

    def frame_source(self, episode):
        """The recorded frames (open loop) or the simulator of this episode's world (closed loop)."""
        from tea.loop import RecordedFrames

        if not self.closed_loop:
            return RecordedFrames(episode)
        from tea.sim.simulator import Simulator, SimulatorFrames

        return SimulatorFrames(Simulator.from_episode(episode, self.sim_cfg))

    def write_episode(self, episode, run, tmp: Path, counts: dict[str, Any] | None, frames=None) -> dict[str, Any]:
        from tea import results
        from tea.data.writer import atomic_write_json
        from tea.evaluate import evaluate_episode

        final = self.out / episode.episode_id
        plan = run.state.plan if run.state else None
        if plan is not None:
            atomic_write_json(tmp / "plan.json", {"ok": plan.ok, "error": plan.error, "thought": plan.thought,
                                                 "raw": plan.raw, "attempts": plan.attempts,
                                                 "prompt_tokens": plan.prompt_tokens,
                                                 "completion_tokens": plan.completion_tokens})
        results.write_stl(tmp, run.subtasks)
        results.write_log(tmp, run.states_log)
        results.write_predict(tmp, run.predictions, {
            r.tick: {"thought": (r.rethink or r.decision).thought, "alarm": r.alarm, "rethink": r.rethink is not None}
            for r in run.records
        })
        lines = [json.dumps(step_json(r), ensure_ascii=False) for r in run.records]
        with open(tmp / "steps.jsonl", "w", encoding="utf-8") as f:  # one scrub of the whole file, not one per line
            f.write(secrets.scrub("\n".join(lines) + "\n") if lines else "")
        if counts is not None:
            atomic_write_json(tmp / "tea_metrics.json", counts)
        n_sub = len(run.subtasks) if run.subtasks else None
        if self.closed_loop:
            from tea.sim.run_files import write_closed_loop

            res = write_closed_loop(tmp, episode, run, frames.sim, n_sub, figure=self.sim_cfg.figure)
        else:
            res = evaluate_episode(episode, run.predictions, run.states_log, n_sub, self.protocol)
        extra = {"calls": run.calls, "steps": len(run.records), "wall_s": round(run.wall_s, 3), "error": run.error,
                 "scene": episode.scene, "ground": episode.ground, "n_subtasks": subtask_count(episode, tmp),
                 "speculative_discarded": run.state.speculative_discarded if run.state else 0}
        atomic_write_json(tmp / "episode.json", extra)
        results.write_evaluate(tmp, res)  # last: its presence marks the episode finished
        if final.exists():
            shutil.rmtree(final)
        os.replace(tmp, final)
        if run.error:
            log.warning("%s: %s (scored as the protocol scores an episode without predictions)", episode.episode_id, run.error)
        return {**res.to_json(), **extra}

    def keep_evidence(self, rec) -> bool:
        mode = self._evidence_mode
        return mode == "tea" or (mode == "alarm" and bool(rec.alarm))

    @functools.cached_property
    def _evidence_mode(self) -> str:  # read once: a DictConfig lookup costs more than the step's use of it
        return str(self.cfg.evidence.save)

    @functools.cached_property
    def _evidence_max(self) -> int:
        return int(self.cfg.evidence.max_per_episode)

    @functools.cached_property
    def _gt_robot(self):
        return self.cfg.metrics.gt_robot

    def new_tea_counts(self, episode) -> dict[str, Any] | None:
        if self.tea_cfg is None or episode.path is None or not (episode.path / "gt").is_dir():
            return None
        from tea import tea_metrics as tm

        return tm.empty_counts()

    def gt_traversability(self, frames, tick: int):
        try:
            return frames.gt_traversability(tick, robot=self._gt_robot)
        except (OSError, KeyError):
            return None

    def add_tea_counts(self, counts: dict[str, Any], frames, rec, lock: threading.Lock | None = None,
                       gt=None) -> None:
        from tea import tea_metrics as tm
        from tea.geometry import zone_mask

        c = self.tea_cfg
        if gt is None:
            gt = self.gt_traversability(frames, rec.tick)
        if gt is None:
            return
        zone = zone_mask(gt.shape[0], gt.shape[1], c.t_z, c.b_z, c.h_z)
        with lock or threading.Lock():
            tm.add_step(counts, rec.tea_result.tmap, gt, zone, rec.decision.action, bool(rec.alarm), c.tau_plus,
                        c.tau_minus, c.rule)

    # ------------------------------------------------------------------ the run
    def preflight(self):
        """The loaded dataset, after every component was checked and loaded (``tea.preflight``)."""
        from tea.preflight import load_dataset_checked, run_preflight

        pf = self.cfg.get("preflight")
        if pf is not None and pf.get("enabled") is False:
            dataset = load_dataset_checked(self.cfg)
        else:
            dataset = run_preflight(self.cfg, self)
        if self.closed_loop:
            self.check_closed_loop_data(dataset)
        return dataset

    def run(self) -> dict[str, Any]:
        dataset = self.preflight()  # FatalError: nothing written yet
        try:
            self.prepare()
            handler = self._open_log()
            # Everything loaded so far (configs, models, libraries: most of the process's objects) lives for the
            # whole run: frozen, the collector's full passes stop re-scanning it between steps (~2-3 % of CPU).
            gc.freeze()
            try:
                return self._run(dataset)
            except BaseException:  # close the tracker's run as failed (wandb: exit code 1), then fail
                getattr(self.tracker, "fail", self.tracker.finish)()
                raise
            finally:
                gc.unfreeze()
                logging.getLogger().removeHandler(handler)
                handler.close()
        finally:
            self.run_lock.release()

    def _open_log(self) -> logging.Handler:
        h = logging.FileHandler(self.out / RUN_LOG, encoding="utf-8")
        h.setFormatter(logging.Formatter(_LOG_FORMAT))
        h.setLevel(logging.INFO)
        logging.getLogger().addHandler(h)
        return h

    def _record_error(self, episode: str, exc: BaseException) -> None:
        from tea.data.a2a import EpisodeError
        from tea.loop import FrameMissing

        if isinstance(exc, EpisodeError):  # bad data found while running (a truncated frame): named by its file
            row = {"episode": episode, "path": str(exc.path), "reason": secrets.scrub(exc.reason), "kind": "data"}
        else:
            kind = "data" if isinstance(exc, FrameMissing) else "run"
            row = {"episode": episode, "reason": secrets.scrub_exception(exc), "kind": kind}
        with self.lock:
            self.errors.append(row)
        log.error("%s: skipped (%s error): %s", episode, row["kind"], row["reason"])

    def _run(self, dataset) -> dict[str, Any]:
        from tea.vlm.base import InfrastructureError

        for e in dataset.errors:
            log.warning("skipped broken episode: %s", e)
            self.errors.append({"episode": Path(e.path).name, "path": str(e.path), "reason": e.reason, "kind": "data"})
        self.writer = Writer(int(self.cfg.get("writer_threads", 2)))
        self.tracker.start(str(self.cfg.name), plain_config(self.cfg))
        todo = [ep for ep in dataset.episodes if not self.finished(ep.episode_id)]
        if int(self.cfg.workers) > 1:  # longest first: the last episodes to start are short, so the run ends sooner
            todo.sort(key=lambda ep: -len(ep.frames))
        done_before = len(dataset.episodes) - len(todo)
        log.info("%d episodes: %d finished before, %d to run -> %s", len(dataset.episodes), done_before, len(todo), self.out)
        bar = _progress(len(todo), self.cfg.progress)

        def one(ep):
            try:
                row = self.run_one(ep)
            except Cancelled:
                return None
            except InfrastructureError as e:
                reason = secrets.scrub(str(e))
                with self.lock:
                    self.infra_errors.append({"episode": ep.episode_id, "reason": reason, "kind": "infrastructure"})
                log.error("%s: model service failed, episode left for a rerun: %s", ep.episode_id, reason)
                return None
            except Exception as e:  # a broken episode is reported and skipped, never the end of the run
                self._record_error(ep.episode_id, e)
                return None
            finally:
                bar.update(1)
            try:
                with self.lock:
                    self.tracker.log_episode(row)
            except Exception as e:  # the tracker mirrors; the episode is on disk already
                log.warning("tracker: could not log %s: %s", ep.episode_id, e)
            return row

        interrupted = False
        pool = ThreadPoolExecutor(max_workers=int(self.cfg.workers)) if int(self.cfg.workers) > 1 else None
        try:
            if pool is None:
                for ep in todo:
                    one(ep)
            else:
                for f in as_completed([pool.submit(one, ep) for ep in todo]):
                    f.result()
        except KeyboardInterrupt:
            interrupted = True
            self.stop.set()
            log.warning("interrupted: finished episodes are on disk; rerun the same command to resume")
        finally:
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)  # running episodes stop at their next step
            if getattr(self.agent, "tea", None) is not None:
                self.agent.tea.close()  # its worker processes (tea.pool_workers), queued jobs cancelled
            bar.close()
        self.writer.close()
        summary = self.summarise(dataset, interrupted)
        self.tracker.log_summary(summary)
        self.tracker.finish()
        return summary

    def check_closed_loop_data(self, dataset) -> None:
        """A config mistake, before the first episode: closed loop needs synthetic episodes (their worlds)."""
        from tea.sim.scene import has_synthetic_gt

        if not dataset.episodes:
            return
        bad = [ep.episode_id for ep in dataset.episodes if not has_synthetic_gt(ep)]
        if len(bad) == len(dataset.episodes):
            raise PreflightError(f"config error: mode=closed_loop needs a synthetic split (tea-synth, with gt/); "
                             f"{dataset.root} has no gt/gt.json "
                             f"(e.g. {bad[0]})")

    def summarise(self, dataset, interrupted: bool) -> dict[str, Any]:
        from tea import results
        from tea.data.writer import atomic_write_json

        summary, scored = results.run_summary(
            self.out, dataset.episodes, self.protocol, self.errors + self.infra_errors,
            context={"name": self.cfg.name, "agent": self.agent.name, "models": self.model_names(),
                     "stand_in": self.is_stand_in(), "mode": self.cfg.mode},
            interrupted=interrupted,
        )
        results.write_summary(self.out, summary)
        atomic_write_json(self.out / "errors.json", self.errors + self.infra_errors)
        print_summary(summary, scored, self.out)
        return summary


def print_summary(summary: dict[str, Any], scored, out: Path) -> None:
    """The paper-style tables of a run summary (``tea.results.run_summary``) on stdout."""
    from tea.evaluate import format_summary, format_table

    title = f"{summary.get('name')}  [agent: {summary.get('agent')}]"
    if summary.get("stand_in"):
        title += "  (heuristic stand-in models: not a paper result)"
    if summary.get("mode") == "closed_loop":
        title += "\nclosed loop: SR / NE below are the simulator's (final position vs goal), not the A2A protocol's"
    print(title)
    print(format_summary(summary))
    if scored:
        for by in ("subtasks", "scene", "ground"):
            print(format_table(scored, by, method=summary.get("agent")))
    if "traversability" in summary:
        print(format_traversability(summary["traversability"]))
    if "closed_loop" in summary:
        from tea.sim.report import format_closed_loop

        print(format_closed_loop(summary["closed_loop"]))
    plan_failed = summary.get("plan_failed_ids") or []
    if plan_failed:
        print(f"plan failed (no usable subtask list; scored as no prediction): {len(plan_failed)}: "
              + ", ".join(plan_failed[:8]))
    discarded = summary.get("speculative_discarded") or 0
    spec = f" (+{discarded} speculative classifications discarded on rotations)" if discarded else ""
    print(f"model calls: {summary.get('model_calls', 0)} over {summary.get('agent_steps', 0)} agent steps{spec}; "
          f"results in {out}")


def subtask_count(episode, ep_dir: Path) -> int | None:
    from tea.results import subtask_count as _count

    return _count(episode, ep_dir)


def format_traversability(r: dict[str, Any]) -> str:
    def f(x):
        return "-" if x is None else f"{x:.3f}"

    a = r["alarm"]
    lines = [
        f"traversability map vs ground truth over {r['steps']} TEA steps:",
        f"  overall: acc {f(r['overall']['accuracy'])}  coverage {f(r['overall']['coverage'])}  "
        f"IoU+ {f(r['overall']['iou_traversable'])}  IoU- {f(r['overall']['iou_non_traversable'])}",
        f"  zone:    acc {f(r['zone']['accuracy'])}  coverage {f(r['zone']['coverage'])}  "
        f"IoU+ {f(r['zone']['iou_traversable'])}  IoU- {f(r['zone']['iou_non_traversable'])}",
        f"  alarm vs GT alarm: precision {f(a['precision'])}  recall {f(a['recall'])}  "
        f"rate {f(a['rate'])}  GT rate {f(a['gt_rate'])}  (tp {a['tp']} fp {a['fp']} fn {a['fn']} tn {a['tn']})",
    ]
    return "\n".join(lines)


class _NullBar:
    def update(self, n=1):
        pass

    def close(self):
        pass


def _progress(total: int, enabled: bool):
    if not enabled or total == 0:
        return _NullBar()
    from tqdm import tqdm

    return tqdm(total=total, desc="episodes", unit="ep", file=sys.stderr)


def _hydra_choices() -> dict[str, Any]:
    """The config group options of this run (experiment, vlm, ...), when run as a Hydra app."""
    from hydra.core.hydra_config import HydraConfig

    if not HydraConfig.initialized():
        return {}
    return {k: v for k, v in HydraConfig.get().runtime.choices.items() if not k.startswith("hydra")}


def _agrivln_type():
    from tea.agent import AgriVLNAgent

    return AgriVLNAgent


def _version() -> str:
    from tea import __version__

    return __version__


class _RedactingTracker:
    """Every payload a tracker is sent passes the one redaction path first (config, rows, summary, run name)."""

    def __init__(self, inner):
        self.inner = inner
        self.name = getattr(inner, "name", type(inner).__name__)

    def start(self, run_name: str, config: dict[str, Any]) -> None:
        self.inner.start(secrets.scrub(run_name), secrets.redact(config))

    def log_episode(self, row: dict[str, Any]) -> None:
        self.inner.log_episode(secrets.scrub_obj(row))

    def log_summary(self, summary: dict[str, Any]) -> None:
        self.inner.log_summary(secrets.scrub_obj(summary))

    def finish(self) -> None:
        self.inner.finish()

    def __getattr__(self, item: str) -> Any:
        if item == "inner" or item.startswith("__"):
            raise AttributeError(item)
        return getattr(self.inner, item)


class JobFailed(RuntimeError):
    """A multirun job that could not run (its one-line reason); Hydra records the job as failed."""


def run(cfg: DictConfig) -> float:
    """Run the configured experiment; returns ``objective=`` (SR by default; larger is better, see tea.sweep).
    A run that scored no episode raises ``RunFailed``, and a multirun job without an objective raises
    ``NoObjective``: the sweeper records a failed trial, never 0.0."""
    from tea.sweep import NoObjective, check_objective, objective_value

    name = str(cfg.get("objective", "SR"))
    try:
        check_objective(name)
    except ValueError as e:  # a config mistake: one line, before the first episode
        raise FatalError(f"config error: {e}") from None
    summary = Runner(cfg).run()
    if not summary.get("count"):
        n = len(summary.get("errors") or [])
        raise RunFailed(f"no episode was scored ({n} error(s), {summary.get('missing', 0)} missing): see "
                        f"{Path(cfg.out_dir) / 'errors.json'}")
    try:
        return objective_value(summary, name)
    except NoObjective as e:
        if _is_multirun():
            raise
        log.warning("objective %s: %s", name, e)
        return float("nan")


def _is_multirun() -> bool:
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN


def _drop_empty_folder(path: Path) -> None:
    """Hydra makes the job's folder before the task runs: a run stopped before its first write leaves none (in a
    multirun also the empty folders between it and the sweep folder: an override value with "/" nests them)."""
    from hydra.core.hydra_config import HydraConfig

    stop = None
    if _is_multirun():
        stop = Path(str(HydraConfig.get().sweep.dir)).resolve()
    p = path.resolve()
    while True:
        try:
            p.rmdir()  # only succeeds when empty
        except OSError:
            return
        p = p.parent
        if stop is None or p == stop or stop not in p.parents:
            return


def main(cfg: DictConfig) -> float:
    from tea.config_schema import composed

    composed()  # composition errors were one line (tea.config_schema.run_hydra); from here Hydra reports as usual
    secrets.install()  # idempotent (run.py did it before Hydra parsed the command line)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    out = Path(str(cfg.get("out_dir"))) if OmegaConf.select(cfg, "out_dir", throw_on_resolution_failure=False) else None
    try:
        return run(cfg)
    except FatalError as e:
        if out is not None:
            _drop_empty_folder(out)
        msg = secrets.scrub(f"tea: {e}")
        if _is_multirun():
            log.error("job failed: %s", msg)
            raise JobFailed(msg) from None  # the job is marked failed; the other jobs still run
        print(msg, file=sys.stderr)
        raise SystemExit(2) from None


def cli() -> None:
    """Console script ``tea-run``: the same Hydra app as ``python run.py``."""
    import hydra

    from tea.config_schema import run_hydra

    secrets.install()
    run_hydra(hydra.main(version_base="1.3", config_path=config_path(), config_name="config")(main), config_path())


def config_path() -> str:
    """The source tree's conf/ when running from a checkout (an editable install), else the copy shipped in the
    wheel as the package tea.conf."""
    src = Path(__file__).resolve().parent.parent / "conf"
    return str(src) if (src / "config.yaml").is_file() else "pkg://tea.conf"
