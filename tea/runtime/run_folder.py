"""The run folder ``results/<name>/``: its paths, the resume check (config hash, and which keys differ), run.json,
and atomic episode writes (a temporary folder renamed into place once complete: a crash or a stop leaves every
finished episode on disk and nothing half-written)."""

from __future__ import annotations

import copy
import hashlib
import json
import logging
import os
import shutil
import sys
import threading
import time
from dataclasses import fields
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from tea import __version__

from tea.method import decide, plan, prompts, tea_module

from tea.eval import results

from tea.core import secrets
from tea.core.errors import FatalError
from tea.core.jsonio import atomic_write_json, atomic_write_text
from tea.core.temps import remove_stale_temps
from tea.runtime.lock import RunLock
from tea.runtime.provenance import git_info, library_versions

# transport-only settings of a model backend: how requests travel, never what they say or what comes back
_TRANSPORT = ("timeout_s", "max_retries", "backoff_s", "backoff_max_s", "backoff_jitter", "base_url", "api_key_env",
              "batch_concurrency", "device_map", "transport", "retry_after_max_s", "max_reply_bytes")
# settings that do not change any episode's result: a resumed run may differ in these (dotted paths)
_VOLATILE = (
    "workers", "progress", "resume", "out_dir", "shard", "tracker", "sweep_name", "name", "cache", "evidence", "metrics",
    "preflight", "objective", "callbacks", "stop_grace_s",
    "dataset.ids", "dataset.scenes", "dataset.limit", "dataset.max_frame_pixels", "dataset.root.workers", "dataset.root.cache_dir",
    "dataset.root.episodes_per_scene",  # synthetic episodes depend on (seed, scene, n) only: a larger split adds some
    "dataset.root.progress", "dataset.preset", "sim.figure",  # dataset.preset: its copy dataset.root.preset counts
    *(f"{role}.{k}" for role in ("vlm", "llm", "classifier") for k in _TRANSPORT),
    "segmenter.device", "segmenter.points_per_batch",  # placement and batching of the same computation
    "tea.speculative", "tea.pool_workers", "writer_threads",  # execution order only: decisions and results are identical
    "vlm.max_concurrency", "llm.max_concurrency", "classifier.max_concurrency",
)
RUN_JSON = "run.json"
CONFIG_YAML = "config.yaml"


class Abandoned(Exception):
    """An episode finished after the run gave up waiting for it (a stop): it is not renamed into place."""


def plain_config(cfg: DictConfig) -> dict[str, Any]:
    return secrets.redact(OmegaConf.to_container(cfg, resolve=True))


def _stable(cfg_dict: dict[str, Any]) -> dict[str, Any]:
    """The config without its result-neutral settings: what the hash covers."""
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
    return stable


def config_hash(cfg_dict: dict[str, Any]) -> str:
    return hashlib.sha256(json.dumps(_stable(cfg_dict), sort_keys=True, default=str).encode()).hexdigest()[:16]


def _flat(d: Any, prefix: str = "") -> dict[str, Any]:
    if not isinstance(d, dict):
        return {prefix: d}
    out: dict[str, Any] = {}
    for k, v in d.items():
        out.update(_flat(v, f"{prefix}{k}.") if isinstance(v, dict) and v else {f"{prefix}{k}": v})
    return out


def config_diff(old: dict[str, Any], new: dict[str, Any], limit: int = 8) -> list[str]:
    """``key: old -> new`` for each result-changing key that differs (at most ``limit``, then a count)."""
    a, b = _flat(_stable(old)), _flat(_stable(new))
    keys = sorted(k for k in a.keys() | b.keys() if a.get(k, "<unset>") != b.get(k, "<unset>"))
    lines = [f"{k}: {a.get(k, '<unset>')!r} -> {b.get(k, '<unset>')!r}" for k in keys[:limit]]
    if len(keys) > limit:
        lines.append(f"... and {len(keys) - limit} more")
    return lines


def prompt_hashes() -> dict[str, str]:
    return prompts.digests(plan.PROMPT_NAMES + decide.PROMPT_NAMES + tea_module.PROMPT_NAMES)

def _decision_json(d) -> dict[str, Any] | None:
    # a Decision holds plain values only: a shallow copy is asdict()'s result without its recursive deep copy
    return None if d is None else {f.name: getattr(d, f.name) for f in fields(d)}


def step_json(rec) -> dict[str, Any]:
    return {
        "tick": rec.tick, "time": rec.time, "action": rec.action,
        "decision": _decision_json(rec.decision), "rethink": _decision_json(rec.rethink),
        "alarm": rec.alarm, "s_plus": rec.s_plus, "s_minus": rec.s_minus, "tea_thought": rec.tea_thought,
        "positive": rec.positive, "negative": rec.negative, "n_segments": rec.n_segments,
        "states": rec.states, "timings": rec.timings,
    }


def hydra_choices() -> dict[str, Any]:
    """The config group options of this run (experiment, vlm, ...), when run as a Hydra app."""
    if not HydraConfig.initialized():
        return {}
    return {k: v for k, v in HydraConfig.get().runtime.choices.items() if not k.startswith("hydra")}


class RunLog:
    """``run.log``: the run's INFO lines (whoever embeds the run and whatever its logging levels), from the lock to
    the last line (the final metrics and the wall time)."""

    FORMAT = "[%(asctime)s][%(name)s][%(levelname)s] - %(message)s"

    def __init__(self, path: Path):
        self.handler = logging.FileHandler(path, encoding="utf-8")
        self.handler.setFormatter(logging.Formatter(self.FORMAT))
        self.handler.setLevel(logging.INFO)
        logging.getLogger().addHandler(self.handler)
        self.tea = logging.getLogger("tea")
        self.level = self.tea.level
        if self.tea.getEffectiveLevel() > logging.INFO:  # e.g. under pytest (root at WARNING)
            self.tea.setLevel(logging.INFO)

    def close(self) -> None:
        self.tea.setLevel(self.level)
        logging.getLogger().removeHandler(self.handler)
        self.handler.close()


class RunFolder:
    """One run folder: lock, resume check, config / run.json, temporary episode folders and their commit."""

    def __init__(self, out: Path):
        self.out = Path(out)
        self.lock = RunLock(self.out)
        self._temps: set[Path] = set()
        self._guard = threading.Lock()
        self._closed = False

    def finished(self, episode_id: str) -> bool:
        return (self.out / episode_id / results.EVALUATE_FILE).is_file()

    # ------------------------------------------------------------------ start
    def prepare(self, cfg: DictConfig, info: dict[str, Any]) -> None:
        """Lock the folder, then write it: stale temps of dead processes out, resume check, config and run.json."""
        cfg_dict = plain_config(cfg)
        h = config_hash(cfg_dict)
        self.lock.acquire()  # RunFolderBusy (naming the holder's PID) when another process runs this folder
        self._closed = False
        remove_stale_temps(self.out, depth=1)  # episode folders and atomic-write temps of processes that died
        run_json = self.out / RUN_JSON
        if run_json.exists() and cfg.resume:
            old = json.loads(run_json.read_text())
            if old.get("config_hash") != h:
                raise FatalError(f"{self.out} holds a run of a different config (hash {old.get('config_hash')} != {h}"
                                 f"{self._diff_text(cfg_dict)}): give this run another name (name=...). resume=false "
                                 "starts that folder over and DELETES its finished episodes.")
        elif run_json.exists() and not cfg.resume:
            for p in self.out.iterdir():
                if p.is_dir() and (p / "predict.json").exists():
                    shutil.rmtree(p)
        atomic_write_text(self.out / CONFIG_YAML, OmegaConf.to_yaml(OmegaConf.create(cfg_dict)))
        atomic_write_json(run_json, {
            "name": cfg.name, "config_hash": h, **info,
            "prompt_hashes": prompt_hashes(), "mode": cfg.mode, "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
            "argv": secrets.redact_argv(sys.argv), "tea_version": __version__, "git": git_info(),
            "libraries": library_versions(), "choices": hydra_choices(),
        })

    def _diff_text(self, new: dict[str, Any]) -> str:
        try:
            old = OmegaConf.to_container(OmegaConf.load(self.out / CONFIG_YAML), resolve=False)
        except Exception:  # a folder without (or with an unreadable) config.yaml: the hashes say enough
            return ""
        diff = config_diff(old, new)
        return "; differs: " + "; ".join(diff) if diff else ""

    # ------------------------------------------------------------------ episodes
    def temp(self, episode_id: str) -> Path:
        tmp = self.out / f".{episode_id}.tmp-{os.getpid()}-{threading.get_ident()}"
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir(parents=True)
        with self._guard:
            self._temps.add(tmp)
        return tmp

    def write_run_files(self, tmp: Path, run) -> None:
        """An episode's plan, STL, log, predictions and steps (everything but its scores)."""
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

    def commit(self, tmp: Path, episode_id: str, result, extra: dict[str, Any]) -> None:
        """episode.json, then evaluate.json (its presence marks the episode finished), then the rename."""
        atomic_write_json(tmp / "episode.json", extra)
        results.write_evaluate(tmp, result)
        final = self.out / episode_id
        with self._guard:  # after close() no episode is renamed in: the summary is written already
            if self._closed:
                raise Abandoned(episode_id)
            if final.exists():
                shutil.rmtree(final)
            os.replace(tmp, final)
            self._temps.discard(tmp)

    def drop(self, tmp: Path) -> None:
        shutil.rmtree(tmp, ignore_errors=True)
        with self._guard:
            self._temps.discard(tmp)

    def close(self) -> None:
        """No more commits; this process's temporary folders go (episodes still running are abandoned)."""
        with self._guard:
            self._closed = True
            temps, self._temps = list(self._temps), set()
        for t in temps:
            shutil.rmtree(t, ignore_errors=True)

    def release(self) -> None:
        self.lock.release()
