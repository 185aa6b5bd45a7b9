"""The thin runner: build -> pre-flight -> lock -> episodes -> summary. Everything else is a module of its own: the
run folder (``run_folder``), one episode (``episode``), writer threads (``writers``), signals (``signals``), the
console (``console``); progress, evidence, GT metrics, trackers and figures are callbacks (``tea.callbacks``)."""

from __future__ import annotations

import logging
import signal
import threading
import time
from pathlib import Path
from typing import Any

from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from tea.core import secrets
from tea.core.errors import FatalError, PreflightError, StorageError
from tea.core.records import ErrorRecord
from tea.data.a2a import EpisodeError
from tea.score.protocol import get_protocol
from tea.experiments.sweep import in_multirun
from tea.method.agent import AgriVLNAgent
from tea.runtime import episode as episode_mod
from tea.runtime.build import Components, build_agent, shard_spec, tea_config
from tea.runtime.config import validate
from tea.runtime.console import final_line, print_summary, selection_line
from tea.runtime.context import CallbackError, CallbackList, RunContext
from tea.runtime.loop import FrameMissing
from tea.runtime.manifest import RunManifest
from tea.runtime.preflight import (build_problems, load_dataset_checked, one_line, problems_text, report_dataset,
                                  run_preflight, used_models)
from tea.runtime.run_folder import Abandoned, RunFolder, RunLog
from tea.runtime.signals import StopSignals
from tea.runtime.writers import Writer
from tea.sim.oracle import closed_loop_agent
from tea.sim.scene import has_synthetic_gt
from tea.sim.simulator import SimConfig
from tea.vlm.base import InfrastructureError, calls_made

log = logging.getLogger("tea")
RUN_LOG = "run.log"
STAND_IN = "heuristic"  # model names starting so are the rule-based stand-in: results are labelled as such
DEFAULT_GRACE_S = 3.0  # after a stop, how long episodes that are being written may take before they are abandoned
STEP_GRACE_S = 0.5  # ... and episodes still stepping (a cancelled request returns; one stuck in a request never does)


def build_callbacks(cfg: DictConfig) -> dict[str, Any]:
    """``callbacks:`` -> {name: object}, config order; an entry set to null is off."""
    node = cfg.get("callbacks")
    out: dict[str, Any] = {}
    for name, c in (node or {}).items():
        if c is None:
            continue
        if not isinstance(c, DictConfig) or "_target_" not in c:
            raise FatalError(f"config error: callbacks.{name} must be a mapping with a _target_ (or null), got "
                             f"{OmegaConf.to_container(c) if isinstance(c, DictConfig) else c!r}")
        try:
            out[str(name)] = instantiate(c)
        except Exception as e:  # a _target_ that does not import, or a constructor that rejects its settings
            raise PreflightError(one_line(f"could not build callback {name!r}: {type(e).__name__}: {e}")) from None
    return out


class Runner:
    """One run: a config, a dataset, an agent, callbacks, a run folder."""

    def __init__(self, cfg: DictConfig):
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
            uses_tea = getattr(self.agent, "uses_tea", False)
            self.tea_cfg = tea_config(cfg) if uses_tea else None
            self.alarm_rule = self.components.alarm if uses_tea else None
            if self.closed_loop:  # its sim section was checked by the schema (validate)
                sim = OmegaConf.to_container(cfg.sim, resolve=True) if "sim" in cfg else None
                self.sim_cfg = SimConfig.from_dict(sim)
                self.agent = closed_loop_agent(self.agent)
            self.callbacks = CallbackList({"manifest": RunManifest(self.components, self.model_names), **build_callbacks(cfg)})
        except FatalError:
            raise
        except Exception as e:
            raise PreflightError(problems_text(build_problems(cfg, e))) from None  # every problem in one line
        self.lock = threading.Lock()
        self.stop = threading.Event()
        self.writer = Writer(0)  # replaced by run(): each run has its own writer threads
        self.signals = StopSignals(self.stop, self.cancel_requests)
        self.callback_error: CallbackError | None = None
        self.selection = None  # (summary, scored, path) of this run's subset, when the folder holds more
        self.abandoned = False  # a stop left episodes stuck in a request (their daemon threads must not hold the exit)

    # ------------------------------------------------------------------ what the run is
    def model_names(self) -> dict[str, str]:
        if not isinstance(self.agent, AgriVLNAgent):
            return {}
        roles = ["planner", "decider"] + (["classifier"] if self.agent.uses_tea else [])
        return {r: getattr(self.components.models[r], "name", "?") for r in roles}

    def is_stand_in(self) -> bool:
        return any(n.startswith(STAND_IN) for n in self.model_names().values())

    def context(self) -> dict[str, Any]:
        return {"name": self.cfg.name, "agent": self.agent.name, "models": self.model_names(),
                "stand_in": self.is_stand_in(), "mode": self.cfg.mode}

    @property
    def exit_code(self) -> int:
        """What an interrupted run exits with: 130 (SIGINT), 143 (SIGTERM), 1 (a callback raised)."""
        return 1 if self.callback_error is not None else self.signals.exit_code

    # ------------------------------------------------------------------ build -> pre-flight
    def preflight(self):
        """The loaded dataset, after every component was checked and loaded (``tea.runtime.preflight``)."""
        pf = self.cfg.get("preflight")
        if pf is not None and pf.get("enabled") is False:
            dataset = load_dataset_checked(self.cfg)
        else:
            uses_tea = bool(getattr(self.agent, "uses_tea", False))
            dataset = run_preflight(self.cfg, used_models(self.agent, self.components),
                                    self.components.segmenter if uses_tea else None, self.callbacks.preflight_checks())
        if self.closed_loop and dataset.episodes and not any(has_synthetic_gt(ep) for ep in dataset.episodes):
            raise PreflightError(f"config error: mode=closed_loop needs a synthetic split (tea-synth, with gt/); "
                                 f"{dataset.root} has no gt/gt.json (e.g. {dataset.episodes[0].episode_id})")
        return dataset

    # ------------------------------------------------------------------ -> lock -> episodes -> summary
    def run(self) -> dict[str, Any]:
        t0 = time.perf_counter()  # the wall time in run.log counts the pre-flight too
        self.folder = RunFolder(self.out)  # a folder that is no run folder is refused here, before the pre-flight
        dataset = self.preflight()  # FatalError: nothing written yet
        self.stop.clear()
        self.callback_error, self.signals.signum = None, None
        try:
            self.folder.prepare(self.cfg, {"agent": self.agent.name, "models": self.model_names(),
                                           "stand_in": self.is_stand_in(), "protocol": self.protocol.name,
                                           "shard": None if self.shard is None else f"{self.shard[0]}/{self.shard[1]}"
                                           }, dataset, self.protocol)
            run_log = RunLog(self.out / RUN_LOG)
            ctx = self._context(dataset)
            try:
                return self._run(dataset, ctx, t0)
            except BaseException as e:
                self.callbacks.on_exception(ctx, e)  # a tracker closes its run as failed
                raise
            finally:
                run_log.close()
        finally:
            self.folder.close()
            self.folder.release()

    def _context(self, dataset) -> RunContext:
        todo = [ep for ep in dataset.episodes if not self.folder.finished(ep.episode_id)]
        if int(self.cfg.workers) > 1:  # longest first: the last episodes to start are short, so the run ends sooner
            todo.sort(key=lambda ep: -len(ep.frames))
        return RunContext(cfg=self.cfg, out=self.out, name=str(self.cfg.name), mode=str(self.cfg.mode),
                          protocol=self.protocol.name, agent=self.agent.name, tea=self.tea_cfg, alarm=self.alarm_rule,
                          episodes=list(dataset.episodes), todo=todo, stop=self.stop)

    def _run(self, dataset, ctx: RunContext, t0: float) -> dict[str, Any]:
        self.errors: list[dict[str, Any]] = []
        self.infra_errors: list[dict[str, Any]] = []
        self.errors += report_dataset(dataset)  # its warnings and the broken episodes skipped before the first
        self.writer = Writer(int(self.cfg.get("writer_threads", 2)))
        log.info("%d episodes: %d finished before, %d to run -> %s", len(ctx.episodes),
                 len(ctx.episodes) - len(ctx.todo), len(ctx.todo), self.out)
        with self.signals:  # until the summary is written: a first signal then only marks the run interrupted
            self.callbacks.call("on_run_start", ctx)
            self.abandoned = self._episodes(ctx)
            if getattr(self.agent, "tea", None) is not None:
                self.agent.tea.close()  # its worker processes (tea.pool_workers), queued jobs cancelled
            self.writer.close(wait=not self.abandoned)
            self.folder.close()  # no episode is renamed in after this; this process's temp folders go
            ctx.interrupted = self.stop.is_set()
            ctx.summary, scored = self.summarise(dataset, ctx.interrupted)
            ctx.wall_s = time.perf_counter() - t0
            self.callbacks.call("on_run_end", ctx)
            if not in_multirun():  # a sweep's job prints one line (SweepSummary) and the table comes at the end
                print_summary(ctx.summary, scored, self.out)
            if self.selection is not None:  # the folder holds more than this run selected: say both
                print(selection_line(ctx.summary, *self.selection))
            log.info("%s", final_line(ctx.summary, ctx.wall_s))
        if self.callback_error is not None:
            raise self.callback_error
        return ctx.summary

    def _episodes(self, ctx: RunContext) -> bool:
        """Run ``ctx.todo`` on ``workers`` daemon threads (the main thread stays free for signals). After a stop,
        episodes being written get ``stop_grace_s`` to finish, those still stepping ``STEP_GRACE_S``; then the
        rest (stuck in a request) are abandoned: daemon threads never hold the exit. Returns whether any was."""
        queue, take = list(ctx.todo), threading.Lock()
        self._ctx, self._order, self._live = ctx, {}, {}
        counter = iter(range(len(queue)))

        def worker():
            while not self.stop.is_set():
                with take:
                    if not queue:
                        return
                    ep, i = queue.pop(0), next(counter)
                self._one(ep, i)

        n = max(1, min(int(self.cfg.workers), len(queue)))
        threads = [threading.Thread(target=worker, name=f"tea-episode-{k}", daemon=True) for k in range(n)]
        for t in threads:
            t.start()
        grace = float(self.cfg.get("stop_grace_s", DEFAULT_GRACE_S))
        since = None
        while any(t.is_alive() for t in threads):
            for t in threads:
                t.join(0.1)
            if self.stop.is_set():
                since = since or time.monotonic()
                writing = any(ep.phase == "writing" for ep in list(self._live.values()))
                if time.monotonic() - since > (grace if writing else min(grace, STEP_GRACE_S)):
                    log.warning("%d episode(s) still running %.1f s after the stop: abandoned (not written)",
                                sum(t.is_alive() for t in threads), time.monotonic() - since)
                    return True
        return False

    def run_one(self, episode) -> dict[str, Any]:
        return episode_mod.execute(episode, self._order.get(episode.episode_id, 0), agent=self.agent,
                                   protocol=self.protocol, run=self._ctx, folder=self.folder, callbacks=self.callbacks,
                                   writer=self.writer, sim_cfg=self.sim_cfg, live=self._live)

    def _one(self, ep, index: int) -> None:
        self._order[ep.episode_id] = index
        try:
            self.run_one(ep)
        except (episode_mod.Cancelled, Abandoned):
            pass
        except (CallbackError, StorageError) as e:  # reported by name; the run stops, finished episodes stay
            log.error("%s", e)
            with self.lock:
                self.callback_error = self.callback_error or e
            self.stop.set()
            self.cancel_requests()
        except KeyboardInterrupt:
            self.signals.request(signal.SIGINT, "KeyboardInterrupt")
        except Exception as e:
            if self.stop.is_set():  # a request cancelled by the stop: the episode is left for the rerun
                return
            if isinstance(e, InfrastructureError):
                reason = secrets.scrub(str(e))
                with self.lock:
                    self.infra_errors.append(ErrorRecord(ep.episode_id, reason=reason, kind="infrastructure",
                                                         calls=calls_made(e)).to_json())
                log.error("%s: model service failed, episode left for a rerun: %s", ep.episode_id, reason)
            else:  # a broken episode is reported and skipped, never the end of the run
                self._record_error(ep.episode_id, e)

    def _record_error(self, episode: str, exc: BaseException) -> None:
        if isinstance(exc, EpisodeError):  # bad data found while running (a truncated frame): named by its file
            row = ErrorRecord(episode, str(exc.path), secrets.scrub(exc.reason), kind="data")
        else:
            kind = "data" if isinstance(exc, FrameMissing) else "run"
            row = ErrorRecord(episode, reason=secrets.scrub_exception(exc), kind=kind, calls=calls_made(exc))
        with self.lock:
            self.errors.append(row.to_json())
        log.error("%s: skipped (%s error): %s", episode, row.kind, row.reason)

    def cancel_requests(self) -> None:
        """No new requests or retries, in-flight ones abandoned, on every backend that can (``cancel()``)."""
        models = self.components.__dict__.get("models") or {}  # never built: nothing to cancel
        seen: set[int] = set()
        for m in models.values():
            obj = getattr(m, "inner", m)  # the backend under its reply cache: the one with connections
            cancel = getattr(obj, "cancel", None)
            if id(obj) in seen or not callable(cancel):
                continue
            seen.add(id(obj))
            try:
                cancel()
            except Exception as e:  # stopping goes on whatever one backend does
                log.warning("%s: cancel() failed: %s: %s", getattr(obj, "name", "?"), type(e).__name__, e)

    def summarise(self, dataset, interrupted: bool):
        """summary.json over every finished episode of the folder; a run over a subset of a fuller folder also
        writes (and prints) its selection's figures as summary-<selection>.json (``tea.eval.results``: the folder rule)."""
        summary, scored, sub = self.folder.write_summaries(dataset, self.protocol, self.errors + self.infra_errors,
                                                           self.context(), interrupted, self.cfg)
        self.selection = sub
        return summary, scored
