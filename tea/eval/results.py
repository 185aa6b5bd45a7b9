"""Run folders in the published AgriVLN format, and rescoring them.

``RUN_DIR/{episode_id}/``:
  ``predict.json``   ``[{"time": "S'D", "action": "[FORWARD]" | null, ...}, ...]`` one entry per queried tick
  ``STL.json``       ``[{"step", "subtask", "start_condition", "end_condition"}, ...]`` (optional)
  ``log.json``       ``[{"time": "S'D", "subtask_list": [{"step": 1, "state": "pending"}, ...]}, ...]`` (optional)
  ``evaluate.json``  ``{"episode_id", "SR", "NE", "ISR": [done, total], "stop_t", "type", "path_length",
                      "label_stop_time"}`` (written by scoring)
``RUN_DIR/summary.json``: the aggregate, the breakdowns and what could not be scored, over EVERY finished episode
folder of RUN_DIR (``run_summary``): a run over a subset of a folder's episodes (``dataset.limit=2`` resuming a
12-episode folder) or a merge into it never makes it count fewer. A subset's own figures go beside it as
``RUN_DIR/summary-<selection>.json`` (``selection_summary``, ``selection_label``, ``write_selection_summary``).

Every write is atomic (temp file + rename); every read names the file in its error.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import re
import stat
from pathlib import Path
from typing import Any, Callable, Iterable, Mapping, Sequence

from omegaconf import OmegaConf

from tea.core.jsonio import atomic_write_json, atomic_write_records, read_json
from tea.core.records import ErrorRecord, RunSummary, error_rows
from tea.core.types import EVALUATE_KEYS, Episode, EpisodeResult, Subtask, format_time, parse_time
from tea.data.a2a import load_dataset
from tea.data.synth import load_gt_episode
from tea.eval import tea_metrics as tm
from tea.score.protocol import (
    A2A,
    BREAKDOWNS,
    Protocol,
    aggregate,
    breakdown,
    evaluate_episode,
    get_protocol,
)
from tea.sim import metrics as sim_metrics
from tea.sim.run_files import CLOSED_LOOP_FILE, TRAJECTORY_FILE, closed_loop_summary
from tea.sim.simulator import SimConfig

PREDICT_FILE = "predict.json"
STL_FILE = "STL.json"
LOG_FILE = "log.json"
EVALUATE_FILE = "evaluate.json"
SUMMARY_FILE = "summary.json"
log = logging.getLogger("tea")
RUN_FILES = (PREDICT_FILE, STL_FILE, LOG_FILE, EVALUATE_FILE)
STL_KEYS = ("step", "subtask", "start_condition", "end_condition")


class RunFileError(ValueError):
    """A run-folder file that cannot be read: ``path`` is the file, ``reason`` says why."""

    def __init__(self, path: Path | str, reason: str) -> None:
        self.path = Path(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


def _read_json(path: Path | str) -> Any:
    return read_json(path, RunFileError)


def _tick_of(path: Path, where: str, value: Any) -> int:
    if not isinstance(value, str):
        raise RunFileError(path, f"{where}: 'time' must be an S'D string, got {value!r}")
    try:
        return parse_time(value)
    except ValueError as e:
        raise RunFileError(path, f"{where}: {e}") from None


def _list_of_objects(path: Path, obj: Any, what: str) -> list[dict]:
    if not isinstance(obj, list):
        raise RunFileError(path, f"expected a JSON list of {what}, got {type(obj).__name__}")
    for i, item in enumerate(obj):
        if not isinstance(item, dict):
            raise RunFileError(path, f"entry {i}: expected an object, got {type(item).__name__}")
    return obj


# --------------------------------------------------------------------------- predict.json


def write_predict(
    ep_dir: Path | str,
    predictions: Mapping[int, str | None],
    extra: Mapping[int, Mapping[str, Any]] | None = None,
) -> Path:
    """Write ``predict.json``: one entry per tick in time order; ``extra[tick]`` adds keys to that entry
    (thoughts, timings, ...); it cannot override "time" or "action"."""
    records = []
    for k in sorted(predictions):
        rec: dict[str, Any] = {"time": format_time(k), "action": predictions[k]}
        for key, value in (extra or {}).get(k, {}).items():
            if key not in rec:
                rec[key] = value
        records.append(rec)
    path = Path(ep_dir) / PREDICT_FILE
    atomic_write_records(path, records)
    return path


def read_predict(path: Path | str) -> dict[int, str | None]:
    """``predict.json`` -> {tick: raw action string or None}. Extra keys (e.g. "judge") are ignored."""
    path = Path(path)
    out: dict[int, str | None] = {}
    for i, rec in enumerate(_list_of_objects(path, _read_json(path), "predictions")):
        where = f"entry {i}"
        if "time" not in rec or "action" not in rec:
            raise RunFileError(path, f"{where}: needs keys 'time' and 'action' (null allowed), got {sorted(rec)}")
        tick = _tick_of(path, where, rec["time"])
        action = rec["action"]
        if action is not None and not isinstance(action, str):
            raise RunFileError(path, f"{where}: 'action' must be a string or null, got {action!r}")
        if tick in out:
            raise RunFileError(path, f"{where}: time {rec['time']!r} appears twice")
        out[tick] = action
    return out


# --------------------------------------------------------------------------- STL.json


def write_stl(ep_dir: Path | str, subtasks: Iterable[Subtask | Mapping[str, Any]]) -> Path:
    records = [s.to_dict() if isinstance(s, Subtask) else dict(s) for s in subtasks]
    path = Path(ep_dir) / STL_FILE
    atomic_write_json(path, records)
    return path


def read_stl(path: Path | str) -> list[dict[str, Any]]:
    """``STL.json`` -> its list of subtask objects (each with step, subtask, start/end condition)."""
    path = Path(path)
    items = _list_of_objects(path, _read_json(path), "subtasks")
    for i, item in enumerate(items):
        missing = [k for k in STL_KEYS if k not in item]
        if missing:
            raise RunFileError(path, f"entry {i}: missing key(s) {', '.join(repr(k) for k in missing)}")
    return items


# --------------------------------------------------------------------------- log.json


def write_log(ep_dir: Path | str, log: Iterable[tuple[int, Sequence[str]]]) -> Path:
    """Write ``log.json`` from (tick, subtask states in step order) pairs."""
    records = [
        {"time": format_time(k), "subtask_list": [{"step": i + 1, "state": s} for i, s in enumerate(states)]}
        for k, states in log
    ]
    path = Path(ep_dir) / LOG_FILE
    atomic_write_records(path, records)
    return path


def read_log(path: Path | str) -> list[tuple[int, list[str]]]:
    """``log.json`` -> [(tick, states)] in file order; states sorted by "step" when every entry has one."""
    path = Path(path)
    out: list[tuple[int, list[str]]] = []
    for i, rec in enumerate(_list_of_objects(path, _read_json(path), "log entries")):
        where = f"entry {i}"
        if "time" not in rec or "subtask_list" not in rec:
            raise RunFileError(path, f"{where}: needs keys 'time' and 'subtask_list'")
        tick = _tick_of(path, where, rec["time"])
        subs = rec["subtask_list"]
        if not isinstance(subs, list) or not all(isinstance(s, dict) and isinstance(s.get("state"), str) for s in subs):
            raise RunFileError(path, f"{where}: 'subtask_list' must be a list of objects with a string 'state'")
        if all(isinstance(s.get("step"), int) for s in subs):
            subs = sorted(subs, key=lambda s: s["step"])
        out.append((tick, [s["state"] for s in subs]))
    return out


# --------------------------------------------------------------------------- evaluate.json, summary.json


def write_evaluate(ep_dir: Path | str, result: EpisodeResult | Mapping[str, Any]) -> Path:
    data = result.to_json() if isinstance(result, EpisodeResult) else {k: result[k] for k in EVALUATE_KEYS}
    path = Path(ep_dir) / EVALUATE_FILE
    atomic_write_json(path, data)
    return path


def read_evaluate(path: Path | str) -> dict[str, Any]:
    path = Path(path)
    obj = _read_json(path)
    if not isinstance(obj, dict):
        raise RunFileError(path, f"expected a JSON object, got {type(obj).__name__}")
    missing = [k for k in EVALUATE_KEYS if k not in obj]
    if missing:
        raise RunFileError(path, f"missing key(s) {', '.join(missing)}")
    return obj


def write_summary(run_dir: Path | str, summary: Mapping[str, Any]) -> Path:
    path = Path(run_dir) / SUMMARY_FILE
    atomic_write_json(path, dict(summary))
    return path


# --------------------------------------------------------------------------- trusting a finished episode folder


class UntrustedEpisode(RunFileError):
    """A finished episode folder whose files do not re-derive (unreadable, out of range, naming another episode, or
    an evaluate.json its own predict.json and the labels disagree with): never counted; a resume re-runs it."""


class ForeignEpisode(UntrustedEpisode):
    """A finished episode folder written by a run of another config (its episode.json's config hash)."""


_READ_FAULTS = (RunFileError, RecursionError, MemoryError, OverflowError, ValueError, TypeError, OSError)


MAX_RUN_FILE_BYTES = 64 << 20  # an episode's largest file (predict.json, trajectory.json) is well under 1 MB


def _check_file(path: Path) -> None:
    """A run file is read only when it is a regular file of bounded size: a FIFO named evaluate.json would hang the
    resume, a link to /dev/zero or a 10 GB file would fill its memory."""
    try:
        st = path.stat()
    except FileNotFoundError:
        return  # the reader says it is missing
    except (OSError, ValueError) as e:
        raise UntrustedEpisode(path, f"unreadable: {type(e).__name__}") from None
    if stat.S_ISDIR(st.st_mode):
        return  # the reader says it is a folder
    if not stat.S_ISREG(st.st_mode):
        raise UntrustedEpisode(path, "not a regular file (a FIFO, socket or device): not read")
    if st.st_size > MAX_RUN_FILE_BYTES:
        raise UntrustedEpisode(path, f"{st.st_size:,} bytes, more than the {MAX_RUN_FILE_BYTES:,} a run file may hold")


def _trusted_json(path: Path, kind: type, what: str) -> Any:
    _check_file(path)
    try:
        obj = _read_json(path)
    except RunFileError as e:
        raise UntrustedEpisode(path, e.reason) from None
    except _READ_FAULTS as e:  # e.g. a 100k-deep nesting (RecursionError)
        raise UntrustedEpisode(path, f"unreadable: {type(e).__name__}") from None
    if not isinstance(obj, kind):
        raise UntrustedEpisode(path, f"expected {what}, got {type(obj).__name__}")
    return obj


def _is_num(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _is_count(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool) and v >= 0


def check_evaluate(path: Path, ev: Mapping[str, Any], episode_id: str) -> None:
    """evaluate.json's values in range and naming ``episode_id`` (else ``UntrustedEpisode`` naming the key)."""
    missing = [k for k in EVALUATE_KEYS if k not in ev]
    if missing:
        raise UntrustedEpisode(path, f"missing key(s) {', '.join(missing)}")
    if ev["episode_id"] != episode_id:
        raise UntrustedEpisode(path, f"names episode {ev['episode_id']!r}, not its folder's {episode_id!r}")
    bad = None
    if not (_is_count(ev["SR"]) and ev["SR"] in (0, 1)):
        bad = "SR"
    elif not (_is_num(ev["NE"]) and ev["NE"] >= 0):
        bad = "NE"
    elif not (isinstance(ev["ISR"], list) and len(ev["ISR"]) == 2 and all(map(_is_count, ev["ISR"]))
              and ev["ISR"][0] <= ev["ISR"][1]):
        bad = "ISR"
    elif not isinstance(ev["type"], str):
        bad = "type"
    else:
        for key in ("stop_t", "label_stop_time", "path_length"):
            v = ev[key]  # a path length <= 0 (or null) is the dataset's "unknown" (SPEC 2): finite is all it must be
            if not ((key == "path_length" and (v is None or _is_num(v))) or (_is_num(v) and v >= 0)):
                bad = key
                break
    if bad is not None:
        raise UntrustedEpisode(path, f"{bad}={ev[bad]!r} is out of range")


def _check_info(path: Path, info: Mapping[str, Any], config_hash: str | None) -> None:
    if config_hash is not None:
        h = info.get("config_hash")
        if h is None:
            raise UntrustedEpisode(path, "records no config hash (not written by this run's config)")
        if h != config_hash:
            raise ForeignEpisode(path, f"written by a run of another config (hash {h!r} != {config_hash!r})")
    for key in ("calls", "steps", "speculative_discarded"):
        if key in info and not _is_count(info[key]):
            raise UntrustedEpisode(path, f"{key}={info[key]!r} is not a count")
    if info.get("n_subtasks") is not None and not _is_count(info["n_subtasks"]):
        raise UntrustedEpisode(path, f"n_subtasks={info['n_subtasks']!r} is not a count")
    for key in ("scene", "ground"):
        if info.get(key) is not None and not isinstance(info[key], str):
            raise UntrustedEpisode(path, f"{key}={info[key]!r} is not a name")


def _check_tea_metrics(path: Path, counts: Mapping[str, Any]) -> None:
    shape = tm.empty_counts()
    for part, value in counts.items():
        ok = part in shape and (_is_count(value) if part == "steps" else
                                isinstance(value, dict) and all(k in shape[part] and _is_count(v)
                                                                for k, v in value.items()))
        if not ok:
            raise UntrustedEpisode(path, f"{part!r}: not a count of {sorted(shape)}")


def trusted_episode(
    run_dir: Path | str,
    episode_id: str,
    episode: Episode | None = None,
    protocol: Protocol | str = A2A,
    config_hash: str | None = None,
    closed_loop: bool = False,
) -> tuple[EpisodeResult, dict[str, Any], dict[str, Any] | None]:
    """Re-derive one finished episode folder, never trusting what it says: (result, episode.json, tea_metrics.json).

    Every file it holds must parse and have its shape; evaluate.json must name the folder's episode, values in range;
    with ``config_hash``, episode.json must record it (another: ``ForeignEpisode``); with ``episode`` (its labels),
    evaluate.json must equal the protocol's score of its predict.json, or (``closed_loop``) the simulator's SR / NE
    from its trajectory.json, as closed_loop.json must (the summary's SPL, collisions... come from it). Any failure
    raises ``UntrustedEpisode`` naming the file and the rule."""
    protocol = get_protocol(protocol)
    d = Path(run_dir) / episode_id
    if d.is_symlink() or not d.is_dir():
        raise UntrustedEpisode(d, "not a folder")
    ev = _trusted_json(d / EVALUATE_FILE, dict, "a JSON object")
    check_evaluate(d / EVALUATE_FILE, ev, episode_id)
    info: dict[str, Any] = {}
    if (d / "episode.json").exists() or config_hash is not None:
        info = _trusted_json(d / "episode.json", dict, "a JSON object")
    _check_info(d / "episode.json", info, config_hash)
    counts = None
    if (d / "tea_metrics.json").exists():
        counts = _trusted_json(d / "tea_metrics.json", dict, "a JSON object")
        _check_tea_metrics(d / "tea_metrics.json", counts)
    for name in (PREDICT_FILE, STL_FILE, LOG_FILE):
        _check_file(d / name)
    try:
        predictions = read_predict(d / PREDICT_FILE)
        stl = read_stl(d / STL_FILE) if (d / STL_FILE).exists() else None
        states_log = read_log(d / LOG_FILE) if (d / LOG_FILE).exists() else None
    except RunFileError as e:
        raise UntrustedEpisode(e.path, e.reason) from None
    except _READ_FAULTS as e:
        raise UntrustedEpisode(d, f"unreadable run file: {type(e).__name__}") from None
    if episode is not None and not closed_loop:
        derived = evaluate_episode(episode, predictions, states_log, len(stl) if stl else None, protocol).to_json()
        differs = [k for k in EVALUATE_KEYS if not same_json(derived[k], ev[k])]
        if differs:
            k = differs[0]
            raise UntrustedEpisode(d / EVALUATE_FILE, f"disagrees with its predict.json and the labels ({k} "
                                                      f"{ev[k]!r}, re-derived {derived[k]!r})")
    if episode is not None and closed_loop:
        _check_closed_loop(d, ev)
    if episode is not None:
        result = EpisodeResult.from_json(ev, scene=episode.scene, ground=episode.ground,
                                         n_subtasks=subtask_count(episode, d))
    else:  # outside this invocation's selection: what the run that finished it recorded
        result = EpisodeResult.from_json(ev, scene=info.get("scene"), ground=info.get("ground"),
                                         n_subtasks=info.get("n_subtasks"))
    return result, info, counts


def _check_closed_loop(d: Path, ev: Mapping[str, Any]) -> None:
    """A closed-loop folder: its trajectory.json re-derives its closed_loop.json and evaluate.json's SR / NE."""
    traj = _trusted_json(d / TRAJECTORY_FILE, dict, "a JSON object")
    try:
        derived = json.loads(json.dumps(sim_metrics.episode_metrics(traj)))
    except (*_READ_FAULTS, KeyError, IndexError, AttributeError, ZeroDivisionError) as e:
        raise UntrustedEpisode(d / TRAJECTORY_FILE,
                               f"not a trajectory the simulator wrote ({type(e).__name__})") from None
    for key in ("SR", "NE"):
        if not same_json(derived[key], ev[key]):
            raise UntrustedEpisode(d / EVALUATE_FILE, f"disagrees with its {TRAJECTORY_FILE} ({key} {ev[key]!r}, "
                                                      f"re-derived {derived[key]!r})")
    stored = _trusted_json(d / CLOSED_LOOP_FILE, dict, "a JSON object")
    differs = [k for k in derived if k not in stored or not same_json(derived[k], stored[k])]
    if differs:
        raise UntrustedEpisode(d / CLOSED_LOOP_FILE, f"disagrees with its {TRAJECTORY_FILE} ({differs[0]} "
                                                     f"{stored.get(differs[0])!r}, re-derived {derived[differs[0]]!r})")


def same_json(a: Any, b: Any) -> bool:
    """Equal as JSON values: numbers to 1e-9 (NaN equals NaN), lists and objects item by item."""
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(same_json(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(map(same_json, a, b))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    if isinstance(a, (int, float)) and isinstance(b, (int, float)):
        return math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9)
    return a == b


# --------------------------------------------------------------------------- scoring


def score_episode_dir(
    episode: Episode, ep_dir: Path | str, protocol: Protocol | str = A2A, write: bool = True
) -> EpisodeResult:
    """Score one episode folder from its files (STL.json and log.json optional) and write evaluate.json.

    Raises RunFileError for a missing predict.json or any unreadable file.
    """
    protocol = get_protocol(protocol)
    ep_dir = Path(ep_dir)
    predictions = read_predict(ep_dir / PREDICT_FILE)
    # an empty STL (plan failure) counts as no STL, as in the run loop
    n_subtasks = (len(read_stl(ep_dir / STL_FILE)) or None) if (ep_dir / STL_FILE).exists() else None
    states_log = read_log(ep_dir / LOG_FILE) if (ep_dir / LOG_FILE).exists() else None
    result = evaluate_episode(episode, predictions, states_log, n_subtasks, protocol)
    if write:
        write_evaluate(ep_dir, result)
    return result


def _looks_like_episode_dir(p: Path) -> bool:
    # Run folders also hold config, logs or reports: only folders with run files count as episodes.
    return any((p / name).is_file() for name in RUN_FILES)


def summarise(
    results: Sequence[EpisodeResult],
    protocol: Protocol,
    missing_ids: Sequence[str] = (),
    unknown_ids: Sequence[str] = (),
    errors: Sequence[Mapping[str, Any]] = (),
    **context: Any,
) -> dict[str, Any]:
    """The summary.json object: context, aggregate, missing/unknown/unreadable episodes, breakdowns."""
    return summary_record(results, protocol, missing_ids, unknown_ids, errors, context).to_json()


def summary_record(
    results: Sequence[EpisodeResult],
    protocol: Protocol,
    missing_ids: Sequence[str] = (),
    unknown_ids: Sequence[str] = (),
    errors: Sequence[Mapping[str, Any] | ErrorRecord] = (),
    context: Mapping[str, Any] | None = None,
) -> RunSummary:
    """``summarise`` as a record, for writers that add to it before it is written."""
    return RunSummary(protocol=protocol.to_json(), context=dict(context or {}), scores=aggregate(results),
                      missing_ids=list(missing_ids), unknown_ids=list(unknown_ids), errors=error_rows(errors),
                      breakdown={by: breakdown(results, by) for by in BREAKDOWNS})


def subtask_count(episode: Episode, ep_dir: Path | str) -> int | None:
    """The STL length (the paper's complexity split); agents without a planner fall back to the synthetic
    ground-truth subtask count when there is one, else None (the episode then counts in "all" only)."""
    ep_dir = Path(ep_dir)
    if (ep_dir / STL_FILE).exists():
        n = len(read_stl(ep_dir / STL_FILE))
        if n:
            return n
    if episode.path is not None and (episode.path / "gt" / "gt.json").exists():
        return load_gt_episode(episode.path).get("subtask_count")
    return None


def finished_episode_ids(run_dir: Path | str) -> list[str]:
    """Every finished episode folder of a run folder (one with ``evaluate.json``: written last, it marks an
    episode finished), in natural id order (farm_2 before farm_10)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        return []
    ids = [p.name for p in run_dir.iterdir()
           if p.is_dir() and not p.name.startswith(".") and (p / EVALUATE_FILE).is_file()]
    return sorted(ids, key=_natural_key)


def episode_outcomes(run_dir: Path | str) -> dict[str, tuple[int, float]]:
    """{episode id: (SR, NE)} of every finished episode folder (its evaluate.json): what paired comparisons
    (``tea.score.stats.pair``) match by id."""
    run_dir = Path(run_dir)
    out: dict[str, tuple[int, float]] = {}
    for eid in finished_episode_ids(run_dir):
        ev = read_evaluate(run_dir / eid / EVALUATE_FILE)
        out[str(ev["episode_id"])] = (int(ev["SR"]), float(ev["NE"]))
    return out


def _natural_key(eid: str) -> list[Any]:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", eid)]


def is_subset(run_dir: Path | str, episodes: Sequence[Episode]) -> bool:
    """True when the folder holds finished episodes outside ``episodes``: a run over this selection then
    reports the selection's figures apart (``selection_summary``), beside the folder's summary.json."""
    selected = {ep.episode_id for ep in episodes}
    return any(eid not in selected for eid in finished_episode_ids(run_dir))


LabelLoader = Callable[[Sequence[str]], Mapping[str, Episode]]


def run_summary(
    run_dir: Path | str,
    episodes: Sequence[Episode],
    protocol: Protocol,
    errors: Sequence[Mapping[str, Any]] = (),
    context: Mapping[str, Any] | None = None,
    interrupted: bool = False,
    config_hash: str | None = None,
    labels: LabelLoader | None = None,
) -> tuple[dict[str, Any], list[EpisodeResult]]:
    """A run folder's summary.json object over EVERY finished episode folder it holds, whatever this invocation
    selected: a resumed subset (``dataset.limit=2``) or a merge never replaces a summary of more episodes with one of
    fewer, and a run and the merge of its shards (``tea.runtime.merge``) write the same summary (it reads the episode
    folders alone). Only trusted folders count (``trusted_episode``), each recording ``config_hash``; the others are
    listed under ``ignored``. Selected ``episodes`` without one count as missing; folders outside the selection take
    scene / ground / subtasks from their episode.json and are re-derived when ``labels`` loads their dataset episodes
    (a folder that is none is then ignored; None: range-checked only). ``errors``: skipped episodes (infra ones
    counted apart); ``context``: the summary's first keys. Returns (summary, the scored results in natural id order);
    ``summary["selection"]`` counts the selected episodes and the finished ones among them."""
    run_dir = Path(run_dir)
    selected = {ep.episode_id: ep for ep in episodes}
    finished = finished_episode_ids(run_dir)
    outside = [eid for eid in finished if eid not in selected]
    known = dict(labels(outside)) if labels is not None and outside else {}
    items = [(eid, selected.get(eid) or known.get(eid)) for eid in finished]
    summary, scored = _summary_over(run_dir, items, episodes, protocol, errors, context, interrupted, config_hash,
                                    strict_ids=labels is not None)
    summary.scope = "folder"
    summary.selection = {"episodes": len(episodes), "finished": len(episodes) - len(summary.missing_ids)}
    return summary.to_json(), scored


def selection_summary(
    run_dir: Path | str,
    episodes: Sequence[Episode],
    protocol: Protocol,
    errors: Sequence[Mapping[str, Any]] = (),
    context: Mapping[str, Any] | None = None,
    interrupted: bool = False,
    label: str | None = None,
    config_hash: str | None = None,
) -> tuple[dict[str, Any], list[EpisodeResult]]:
    """The figures of this invocation's selection only (e.g. ``dataset.limit=2`` in a 12-episode folder), in
    dataset order: what a subset run prints and writes as ``summary-<label>.json`` (``write_selection_summary``)
    beside the folder's summary.json, which it never replaces."""
    run_dir = Path(run_dir)
    done = [ep for ep in episodes if (run_dir / ep.episode_id / EVALUATE_FILE).is_file()]
    chosen = {ep.episode_id for ep in episodes}
    summary, scored = _summary_over(run_dir, [(ep.episode_id, ep) for ep in done], episodes, protocol,
                                    [e for e in error_rows(errors) if e.episode in chosen or e.episode is None],
                                    context, interrupted, config_hash)
    summary.scope = "selection"
    summary.selection_label = label
    summary.folder_episodes = len(finished_episode_ids(run_dir))
    return summary.to_json(), scored


def selection_label(limit: int | None = None, ids: Sequence[str] | str | None = None,
                    scenes: Sequence[str] | str | None = None) -> str:
    """A file-name-safe name of a selection: ``limit-2``, ``scenes-farm+forest``, ``ids-farm_1+farm_2`` (more than
    four ids: ``ids-<count>-<hash>``), joined by ``_`` when several apply; ``selection`` when none does."""

    def listed(v):
        return [v] if isinstance(v, str) else [str(x) for x in v]

    parts = []
    if scenes:
        parts.append("scenes-" + "+".join(listed(scenes)))
    if ids:
        ids = listed(ids)
        if len(ids) <= 4:
            parts.append("ids-" + "+".join(ids))
        else:
            digest = hashlib.sha256("\n".join(sorted(ids)).encode()).hexdigest()[:8]
            parts.append(f"ids-{len(ids)}-{digest}")
    if limit is not None:
        parts.append(f"limit-{int(limit)}")

    return re.sub(r"[^A-Za-z0-9_.+-]", "-", "_".join(parts)) or "selection"


def selection_summary_path(run_dir: Path | str, label: str) -> Path:
    return Path(run_dir) / f"summary-{label}.json"


def write_selection_summary(run_dir: Path | str, label: str, summary: Mapping[str, Any]) -> Path:
    """Write a selection's figures as ``RUN_DIR/summary-<label>.json`` (summary.json stays the folder's)."""
    path = selection_summary_path(run_dir, label)
    atomic_write_json(path, dict(summary))
    return path


def write_run_summaries(
    run_dir: Path | str,
    episodes: Sequence[Episode],
    protocol: Protocol,
    errors: Sequence[Mapping[str, Any]] = (),
    context: Mapping[str, Any] | None = None,
    interrupted: bool = False,
    label: str | None = None,
    config_hash: str | None = None,
    labels: LabelLoader | None = None,
) -> tuple[dict[str, Any], list[EpisodeResult], tuple[dict[str, Any], list[EpisodeResult], Path] | None]:
    """What a run writes at its end, by the folder rule: summary.json over every finished episode of the folder
    (``run_summary``) and, when the folder also holds finished episodes outside this selection, the selection's
    figures as ``summary-<label>.json`` (``selection_summary``; label: ``selection_label(...)``).

    Returns (folder summary, its scored results, (selection summary, its scored results, its path) or None)."""
    summary, scored = run_summary(run_dir, episodes, protocol, errors, context, interrupted, config_hash, labels)
    write_summary(run_dir, summary)
    if not is_subset(run_dir, episodes):
        return summary, scored, None
    label = label or "selection"
    sub, sub_scored = selection_summary(run_dir, episodes, protocol, errors, context, interrupted, label,
                                        config_hash)
    return summary, scored, (sub, sub_scored, write_selection_summary(run_dir, label, sub))


def failed_calls(errors: Sequence[Mapping[str, Any] | ErrorRecord]) -> int:
    """The model calls the episodes of ``errors`` made before they failed (their rows' ``calls``)."""
    return sum(c for c in (e.calls for e in error_rows(errors)) if isinstance(c, int) and c > 0)


def _summary_over(
    run_dir: Path,
    items: Sequence[tuple[str, Episode | None]],
    episodes: Sequence[Episode],
    protocol: Protocol,
    errors: Sequence[Mapping[str, Any]],
    context: Mapping[str, Any] | None,
    interrupted: bool,
    config_hash: str | None = None,
    strict_ids: bool = False,
) -> tuple[RunSummary, list[EpisodeResult]]:
    """The summary of the finished episode folders ``items`` ((id, its dataset episode or None)) that can be
    trusted; ``episodes`` without a trusted folder count as missing. ``strict_ids``: a folder without a dataset
    episode is ignored (no labels to re-derive it from)."""

    closed_loop = (context or {}).get("mode") == "closed_loop"
    scored: list[EpisodeResult] = []
    ignored: list[ErrorRecord] = []
    counted: list[str] = []
    plan_failed: list[str] = []
    calls = steps = discarded = 0
    tcounts = tm.empty_counts()
    have_t = False
    for eid, ep in items:
        try:
            if ep is None and strict_ids:
                raise UntrustedEpisode(run_dir / eid, "not an episode of the dataset (a stray folder)")
            result, info, counts = trusted_episode(run_dir, eid, ep, protocol, config_hash, closed_loop)
        except UntrustedEpisode as e:
            log.warning("%s: not counted: %s", eid, e)
            ignored.append(ErrorRecord(eid, str(e.path), e.reason))
            continue
        scored.append(result)
        counted.append(eid)
        calls += info.get("calls", 0)
        steps += info.get("steps", 0)
        discarded += info.get("speculative_discarded", 0)
        if info.get("error"):
            plan_failed.append(eid)
        if counts is not None:
            tcounts = tm.merge(tcounts, counts)
            have_t = True
    done = set(counted)
    missing = [ep.episode_id for ep in episodes if ep.episode_id not in done]
    rows = error_rows(errors)
    summary = summary_record(scored, protocol, missing_ids=missing, errors=rows, context=context)
    summary.model_calls = calls + failed_calls(rows)
    summary.agent_steps = steps
    summary.infra_errors = sum(1 for e in rows if e.kind == "infrastructure")
    summary.plan_failed_ids = plan_failed
    summary.interrupted = bool(interrupted)
    summary.speculative_discarded = discarded
    summary.ignored = ignored
    if have_t:
        summary.traversability = tm.report(tcounts)
    if closed_loop:  # the simulator's metrics (tea.sim), from the episode folders too
        summary.closed_loop = closed_loop_summary(run_dir, counted, _sim_config(run_dir))
    return summary, scored


def _sim_config(run_dir: Path):
    """The run's simulator settings, from the config.yaml in its folder (written before any episode)."""
    try:
        node = OmegaConf.to_container(OmegaConf.load(run_dir / "config.yaml")).get("sim")
    except OSError:
        node = None
    return SimConfig.from_dict(node)


def rescore_run(
    data_root: Path | str,
    run_dir: Path | str,
    protocol: Protocol | str = A2A,
    ground_file: Path | str | None = None,
    scenes: Iterable[str] | None = None,
    ids: Iterable[str] | None = None,
    write: bool = True,
) -> tuple[list[EpisodeResult], dict[str, Any]]:
    """Score every dataset episode from ``run_dir/{id}/``; write evaluate.json files and summary.json.

    With ``scenes`` or ``ids`` (a selection) the summary goes to ``summary-<selection>.json`` and the folder's
    summary.json (which covers all its episodes) is left as it is (``summary["scope"] == "selection"``).

    Not scored, but reported in the summary: dataset episodes without predict.json ("missing", counted),
    run folders whose id is not in the (selected) dataset ("unknown_ids", skipped), unreadable run files
    and broken dataset episodes ("errors"). Means cover the scored episodes only.
    """

    protocol = get_protocol(protocol)
    run_dir = Path(run_dir)
    run_json = run_dir / "run.json"
    if run_json.is_file():
        info = _read_json(run_json)
        if isinstance(info, dict) and info.get("mode") == "closed_loop":  # evaluate.json holds the simulator's scores
            raise RunFileError(run_json, "a closed-loop run (mode=closed_loop): scored by the simulator "
                                         "(closed_loop.json), not by the A2A protocol; see docs/closed_loop.md")
    # rescoring needs the labels only: frames are not checked (a run folder may be rescored without them)
    dataset = load_dataset(data_root, scenes=scenes, ids=ids, ground_file=ground_file, on_error="skip",
                           check_frames=False)
    errors = [ErrorRecord(e.path.name, str(e.path), e.reason, source="dataset") for e in dataset.errors]
    known = {ep.episode_id for ep in dataset.episodes} | {e.path.name for e in dataset.errors}
    results: list[EpisodeResult] = []
    missing: list[str] = []
    for ep in dataset.episodes:
        ep_dir = run_dir / ep.episode_id
        if not (ep_dir / PREDICT_FILE).is_file():
            missing.append(ep.episode_id)
            continue
        try:
            results.append(score_episode_dir(ep, ep_dir, protocol, write=write))
        except RunFileError as e:
            errors.append(ErrorRecord(ep.episode_id, str(e.path), e.reason, source="run"))
    unknown = sorted(
        p.name for p in run_dir.iterdir()
        if p.is_dir() and not p.name.startswith(".") and p.name not in known and _looks_like_episode_dir(p)
    ) if run_dir.is_dir() else []
    record = summary_record(results, protocol, missing, unknown, errors,
                            context={"data_root": str(data_root), "run_dir": str(run_dir)})
    subset = bool(scenes or ids)
    if subset:  # the folder's summary.json covers all its episodes: a subset's figures go beside it
        record.scope = "selection"
        record.selection_label = selection_label(ids=list(ids) if ids else None,
                                                 scenes=list(scenes) if scenes else None)
    old_path = run_dir / SUMMARY_FILE
    if old_path.is_file() and not subset:  # keep what only the run knew (its name, models, call counts, GT metrics)
        try:
            old = _read_json(old_path)
        except RunFileError:
            old = None
        if isinstance(old, dict):
            written = record.to_json()
            record.extra = {k: v for k, v in old.items() if k not in written}
    summary = record.to_json()
    if write and subset:
        write_selection_summary(run_dir, record.selection_label, summary)
    elif write:
        write_summary(run_dir, summary)
    return results, summary


def rescore_closed_loop(run_dir: Path | str) -> dict[str, Any]:
    """Recompute every ``closed_loop.json`` of a run folder from its ``trajectory.json`` (the metrics are pure
    functions of it) and refresh the closed-loop keys of ``summary.json``; returns the new aggregate.
    evaluate.json is rewritten with the same SR / NE (ISR kept)."""
    run_dir = Path(run_dir)
    ids = []
    for tp in sorted(run_dir.glob(f"*/{TRAJECTORY_FILE}")):
        d = tp.parent
        if not (d / EVALUATE_FILE).is_file():
            continue
        m = sim_metrics.episode_metrics(json.loads(tp.read_text(encoding="utf-8")))
        atomic_write_json(d / CLOSED_LOOP_FILE, m)
        ev = json.loads((d / EVALUATE_FILE).read_text(encoding="utf-8"))
        ev.update(SR=int(m["SR"]), NE=float(m["NE"]))
        atomic_write_json(d / EVALUATE_FILE, ev)
        ids.append(d.name)
    sp = run_dir / SUMMARY_FILE
    block = closed_loop_summary(run_dir, ids)
    if sp.is_file():
        s = json.loads(sp.read_text(encoding="utf-8"))
        s.update(block)
        atomic_write_json(sp, s)
    return block["closed_loop"]
