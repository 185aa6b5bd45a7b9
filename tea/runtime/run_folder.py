"""The run folder ``results/<name>/``: its paths, the resume check (config hash, and which keys differ), run.json,
and atomic episode writes (a temporary folder renamed into place once complete: a crash or a stop leaves every
finished episode on disk and nothing half-written)."""

from __future__ import annotations

import copy
import hashlib
import json
import logging
import os
import re
import shutil
import sys
import threading
import time
from contextlib import contextmanager
from dataclasses import fields
from pathlib import Path
from typing import Any

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from tea import __version__

from tea.method import decide, plan, prompts, tea_module

from tea.eval import results

from tea.core import secrets
from tea.core.errors import FatalError, StorageError
from tea.core.jsonio import atomic_write_json, atomic_write_text, read_json
from tea.core.temps import remove_stale_temps
from tea.runtime.build import label_loader
from tea.runtime.lock import RunLock
from tea.runtime.provenance import git_info, library_versions
from tea.runtime.settings import check_name, neutral_paths  # noqa: F401  (check_name: this module's API too)
from tea.runtime.shard import selection_record

log = logging.getLogger("tea")

RUN_JSON = "run.json"
CONFIG_YAML = "config.yaml"
# what a folder may hold before its run.json exists and still be taken as a run folder: the lock of a run that
# stopped before writing it, a sweep job's record, shard folders (a run's parent), temps of atomic writes and episodes
_OWN = re.compile(r"\.run\.lock|job\.json|shard-\d+-of-\d+|\..+\.\d+\.\d+\.tmp|\..+\.tmp-\d+-\d+")


def check_target(out: Path) -> None:
    """Refuse to write into ``out`` unless it is new, empty or a run folder (holds run.json): ``hydra.run.dir`` or
    ``out_dir`` pointing at any other folder (the app's conf/, a home folder) would get its files overwritten."""
    out = Path(out)
    if not out.exists() and not out.is_symlink():
        return
    if not out.is_dir():
        raise FatalError(f"run folder {out} exists and is not a folder: choose another name (name=...)")
    if (out / RUN_JSON).is_file():
        return
    try:
        foreign = sorted(p.name for p in out.iterdir() if not _OWN.fullmatch(p.name))
    except OSError as e:
        raise FatalError(f"run folder {out}: unreadable ({e.strerror or e})") from None
    if foreign:
        listed = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
        raise FatalError(f"refusing to write into {out}: it exists, is not empty ({listed}) and is not a run folder "
                         f"(no {RUN_JSON}); choose another name (name=...) or an empty folder")


def storage_error(e: OSError, where: Path) -> StorageError:
    """One line for a write that failed (read-only folder, full disk, ...), naming the path."""
    path = e.filename or where
    return StorageError(f"cannot write {path}: {e.strerror or e} (the run stopped; episodes finished before are kept "
                        "in the run folder, rerun the same command to resume once it is writable)")


@contextmanager
def _writing(where: Path):
    """An OSError inside is a ``storage_error`` naming its path (else ``where``)."""
    try:
        yield
    except OSError as e:
        raise storage_error(e, where) from None


def _read_run_json(path: Path) -> Any:
    def refuse(p, reason):
        return FatalError(f"{p}: {reason}: not a run.json written by tea; give this run another name (name=...)")

    obj = read_json(path, refuse)  # a broken file (missing, not JSON, nested 100k deep, ...) is refused too
    if not isinstance(obj, dict):
        raise refuse(path, f"expected a JSON object, got {type(obj).__name__}")
    return obj


class Abandoned(Exception):
    """An episode finished after the run gave up waiting for it (a stop): it is not renamed into place."""


def plain_config(cfg: DictConfig) -> dict[str, Any]:
    return secrets.redact(OmegaConf.to_container(cfg, resolve=True))


def _stable(cfg_dict: dict[str, Any]) -> dict[str, Any]:
    """The config without its result-neutral settings (those its code declares ``NEUTRAL``,
    ``tea.runtime.settings.neutral_paths``): what the hash covers."""
    stable = copy.deepcopy(cfg_dict)
    if stable.get("mode") != "closed_loop":  # the simulator's settings change no open-loop result
        stable.pop("sim", None)
    for path in sorted(neutral_paths(cfg_dict)):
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
        check_target(self.out)
        self.lock = RunLock(self.out)
        self._temps: set[Path] = set()
        self._guard = threading.Lock()
        self._closed = False
        self.config_hash: str | None = None
        self.done: set[str] = set()

    def finished(self, episode_id: str) -> bool:
        """Finished before and trusted (``verify``): a resume skips it."""
        return episode_id in self.done

    def verify(self, episodes, protocol, strict: bool = False, closed_loop: bool = False) -> set[str]:
        """The selected episodes finished before whose folders re-derive (``results.trusted_episode``). One that
        does not is re-run (``strict``: refused, naming it); one written by another config is refused."""
        done: set[str] = set()
        for ep in episodes:
            eid = ep.episode_id
            if not os.path.lexists(self.out / eid / results.EVALUATE_FILE):
                continue  # never finished (or its evaluate.json was removed): it runs
            try:
                results.trusted_episode(self.out, eid, ep, protocol, self.config_hash, closed_loop)
            except results.ForeignEpisode as e:
                raise FatalError(f"refusing to resume: episode {eid} ({e.path}) was {e.reason}; remove that "
                                 "folder, or give this run another name (name=...)") from None
            except results.UntrustedEpisode as e:
                if strict:
                    raise FatalError(f"resume=strict: episode {eid} cannot be trusted: {e}") from None
                log.warning("%s: finished before but not trusted (%s): it runs again", eid, e)
                continue
            done.add(eid)
        return done

    # ------------------------------------------------------------------ start
    def prepare(self, cfg: DictConfig, info: dict[str, Any], dataset=None, protocol=None) -> None:
        """Lock the folder, then write it: stale temps of dead processes out, resume check (the folder's config,
        then each finished episode of ``dataset``: ``verify``), config and run.json (with the selection)."""
        with _writing(self.out):
            episodes = dataset.episodes if dataset is not None else ()
            cfg_dict = plain_config(cfg)
            h = config_hash(cfg_dict)
            check_target(self.out)
            self.lock.acquire()  # RunFolderBusy (naming the holder's PID) when another process runs this folder
            self._closed = False
            remove_stale_temps(self.out, depth=1)  # episode folders and atomic-write temps of processes that died
            run_json = self.out / RUN_JSON
            if run_json.exists() and cfg.resume:
                old = _read_run_json(run_json)
                if old.get("config_hash") != h:
                    raise FatalError(f"{self.out} holds a run of a different config (hash {old.get('config_hash')} "
                                     f"!= {h}{self._diff_text(cfg_dict)}): give this run another name (name=...). "
                                     "resume=false starts that folder over and DELETES its finished episodes.")
            elif run_json.exists() and not cfg.resume:
                for p in self.out.iterdir():
                    if p.is_dir() and (p / "predict.json").exists():
                        shutil.rmtree(p)
            self.config_hash = h
            if cfg.resume and episodes:
                self.done = self.verify(episodes, protocol or results.A2A, strict=cfg.resume == "strict",
                                        closed_loop=cfg.mode == "closed_loop")
            atomic_write_json(run_json, {
                "name": cfg.name, "config_hash": h, **info,
                "selection": None if dataset is None else selection_record(cfg.dataset, dataset),
                "prompt_hashes": prompt_hashes(), "mode": cfg.mode, "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
                "argv": secrets.redact_argv(sys.argv), "tea_version": __version__, "git": git_info(),
                "libraries": library_versions(), "choices": hydra_choices(),
            })  # first: from here on the folder is a run folder (check_target)
            atomic_write_text(self.out / CONFIG_YAML, OmegaConf.to_yaml(OmegaConf.create(cfg_dict)))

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
        with _writing(tmp):
            if tmp.exists():
                shutil.rmtree(tmp)
            tmp.mkdir(parents=True)
        with self._guard:
            self._temps.add(tmp)
        return tmp

    def write_run_files(self, tmp: Path, run) -> None:
        """An episode's plan, STL, log, predictions and steps (everything but its scores)."""
        plan = run.state.plan if run.state else None
        with _writing(tmp):
            if plan is not None:
                atomic_write_json(tmp / "plan.json", {"ok": plan.ok, "error": plan.error, "thought": plan.thought,
                                                     "raw": plan.raw, "attempts": plan.attempts,
                                                     "prompt_tokens": plan.prompt_tokens,
                                                     "completion_tokens": plan.completion_tokens})
            results.write_stl(tmp, run.subtasks)
            results.write_log(tmp, run.states_log)
            results.write_predict(tmp, run.predictions, {
                r.tick: {"thought": (r.rethink or r.decision).thought, "alarm": r.alarm,
                         "rethink": r.rethink is not None}
                for r in run.records
            })
            lines = [json.dumps(step_json(r), ensure_ascii=False) for r in run.records]
            with open(tmp / "steps.jsonl", "w", encoding="utf-8") as f:  # one scrub of the whole file, not per line
                f.write(secrets.scrub("\n".join(lines) + "\n") if lines else "")

    def commit(self, tmp: Path, episode_id: str, result, extra: dict[str, Any]) -> None:
        """episode.json, then evaluate.json (its presence marks the episode finished), then the rename."""
        final = self.out / episode_id
        with _writing(tmp):
            atomic_write_json(tmp / "episode.json", {**extra, "config_hash": self.config_hash})  # resume checks it
            results.write_evaluate(tmp, result)
            with self._guard:  # after close() no episode is renamed in: the summary is written already
                if self._closed:
                    raise Abandoned(episode_id)
                if final.is_dir() and not final.is_symlink():
                    shutil.rmtree(final)
                elif os.path.lexists(final):  # a file or a link where the episode's folder goes
                    final.unlink()
                os.replace(tmp, final)
                self._temps.discard(tmp)

    def write_summaries(self, dataset, protocol, errors: list, context: dict, interrupted: bool, cfg: DictConfig):
        """summary.json (and a subset's summary-<selection>.json: ``results.write_run_summaries``), then
        errors.json; each written atomically, so a failed write leaves the previous file whole."""
        d = cfg.dataset
        with _writing(self.out / results.SUMMARY_FILE):
            out = results.write_run_summaries(
                self.out, dataset.episodes, protocol, errors, context, interrupted,
                results.selection_label(d.get("limit"), d.get("ids"), d.get("scenes")), self.config_hash,
                label_loader(cfg, dataset.root))
            atomic_write_json(self.out / "errors.json", errors)
        return out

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
