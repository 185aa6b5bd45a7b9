"""Sweeps: the objective a run returns, and the table of all jobs a multirun writes beside itself.

``objective=`` picks the number a run returns to Hydra's sweeper (``SR`` by default), always *larger is better*
(the NE objectives return ``-NE``: sweep configs say ``direction: maximize``). A run that scored nothing, was
interrupted or lost episodes to model-service failures has none: in a multirun it raises :class:`NoObjective`, which
the sweeper records as a *failed* trial (never as 0.0).

:class:`SweepSummary` (a Hydra callback, ``conf/config.yaml``) writes ``sweep.json`` (``sweep_record``) at the start
and each job's ``job.json``; after each job and at the end, ``sweep.md`` / ``sweep.csv`` (one row per job of this
multirun) and ``best.json``, and one console line per job (``job_line``). ``python -m tea.experiments.sweep
results/sweeps/NAME`` rebuilds them.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import logging
import math
import os
import time
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

from hydra.core.hydra_config import HydraConfig
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.experimental.callback import Callback
from hydra.types import RunMode
from omegaconf import OmegaConf

from tea.core import secrets
from tea.core.jsonio import atomic_write_json, atomic_write_text

log = logging.getLogger("tea.experiments.sweep")

JOB_FILE = "job.json"
TABLE_MD, TABLE_CSV, BEST_FILE, SWEEP_FILE = "sweep.md", "sweep.csv", "best.json", "sweep.json"
GROUPS = ("low", "high", "all")
METRICS = ("SR", "NE", "ISR")
# objective name -> (metric, group, sign); sign -1: smaller is better, returned negated
OBJECTIVES: dict[str, tuple[str, str, int]] = {}
for _m, _sign in (("SR", 1), ("NE", -1), ("ISR", 1)):
    OBJECTIVES[_m] = (_m, "all", _sign)
    for _g in ("low", "high"):
        OBJECTIVES[f"{_m}_{_g}"] = (_m, _g, _sign)
# synthetic ground truth only (summary["traversability"]): TEA's accuracy
TEA_OBJECTIVES = {
    "map_accuracy": ("overall", "accuracy"),
    "zone_accuracy": ("zone", "accuracy"),
    "alarm_precision": ("alarm", "precision"),
    "alarm_recall": ("alarm", "recall"),
}


class NoObjective(RuntimeError):
    """This run has no objective value (a failed trial)."""


def check_objective(name: str) -> None:
    if name not in OBJECTIVES and name not in TEA_OBJECTIVES:
        raise ValueError(f"objective={name!r} is not known; choose one of {', '.join([*OBJECTIVES, *TEA_OBJECTIVES])}")


def metric_of(summary: Mapping[str, Any], metric: str, group: str = "all") -> float | None:
    if group == "all":
        return summary.get(metric)
    return ((summary.get("breakdown") or {}).get("subtasks") or {}).get(group, {}).get(metric)


def objective_value(summary: Mapping[str, Any], name: str = "SR") -> float:
    """The objective of a finished run (larger is better). Raises NoObjective when the run has none."""
    check_objective(name)
    if not summary.get("count"):
        raise NoObjective("no episode was scored")
    if summary.get("interrupted"):
        raise NoObjective("the run was interrupted")
    if summary.get("infra_errors"):
        raise NoObjective(f"{summary['infra_errors']} episode(s) lost to model-service failures (rerun to resume)")
    if name in TEA_OBJECTIVES:
        part, key = TEA_OBJECTIVES[name]
        value = ((summary.get("traversability") or {}).get(part) or {}).get(key)
        if value is None:
            raise NoObjective(f"objective={name} needs TEA on a split with traversability ground truth")
        return float(value)
    metric, group, sign = OBJECTIVES[name]
    value = metric_of(summary, metric, group)
    if value is None:
        raise NoObjective(f"objective={name}: no episode in group {group!r}")
    return sign * float(value)


# --------------------------------------------------------------------------- the sweep table


def swept_keys_of(overrides: Iterable[Any], params: Mapping[str, Any] | None = None) -> list[str]:
    """The keys a multirun sweeps: its command line's sweep overrides (``a=1,2``, ``range(...)``,
    ``hydra.sweeper.params.a=...``) and its sweeper's ``params`` (basic and Optuna sweepers alike)."""
    overrides = [str(o) for o in overrides or ()]
    keys: list[str] = []
    for text, ov in zip(overrides, OverridesParser.create().parse_overrides(overrides=overrides)):
        key = text.partition("=")[0].lstrip("+~")
        if key.startswith("hydra.sweeper.params."):
            keys.append(key.removeprefix("hydra.sweeper.params."))
        elif ov.is_sweep_override() and not key.startswith("hydra"):
            keys.append(key)
    return list(dict.fromkeys(keys + [str(k) for k in params or {}]))


def sweep_record(config) -> dict[str, Any]:
    """sweep.json: what this multirun sweeps and how (the sweeper, its direction, sampler and seed, n_trials, the
    search space), its launcher and overrides (secrets redacted); jobs carry its ``id``."""
    def plain(node):  # redacted with the whole record
        try:
            return OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else node
        except Exception:  # an interpolation only a job can resolve: the raw text says what it is
            return OmegaConf.to_container(node, resolve=False)

    sweeper = config.hydra.sweeper
    overrides = [str(o) for o in config.hydra.overrides.task]
    params = plain(sweeper.get("params")) or {}
    space = dict(params)
    for o in overrides:  # the command line's grid (a=1,2) and search space (hydra.sweeper.params.a=...)
        key, _, value = o.partition("=")
        if key.lstrip("+~") in swept_keys_of([o]):
            space[key.lstrip("+~").removeprefix("hydra.sweeper.params.")] = value
    sampler = plain(sweeper.get("sampler"))
    return secrets.redact({
        "id": f"{time.strftime('%Y%m%dT%H%M%S')}-{os.getpid()}",
        "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
        "dir": str(config.hydra.sweep.dir),
        "sweeper": str(sweeper.get("_target_")),
        "direction": plain(sweeper.get("direction")),
        "sampler": sampler,
        "seed": (sampler or {}).get("seed") if isinstance(sampler, dict) else None,
        "n_trials": plain(sweeper.get("n_trials")),
        "search_space": {k: space[k] for k in swept_keys_of(overrides, params) if k in space},
        "swept_keys": swept_keys_of(overrides, params),
        "objective": str(config.get("objective", "SR")),
        "launcher": str(config.hydra.launcher.get("_target_")),
        "overrides": [secrets.scrub(o) for o in secrets.redact_argv(overrides)],
    })


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def job_dirs(sweep_dir: Path) -> list[Path]:
    """Job folders of a sweep: those with a job.json or a summary.json (at any depth: an override value holding a
    "/" nests the folder), in job order."""
    sweep_dir = Path(sweep_dir)
    found = sorted({p.parent for name in (JOB_FILE, "summary.json") for p in sweep_dir.rglob(name)} - {sweep_dir})
    sweep_id = (_read_json(sweep_dir / SWEEP_FILE) or {}).get("id")
    if sweep_id:  # the last multirun's jobs only (an earlier one into the same sweep_name= is not mixed in)
        found = [p for p in found if (_read_json(p / JOB_FILE) or {}).get("sweep_id") == sweep_id]

    def order(p: Path):
        job = _read_json(p / JOB_FILE) or {}
        return (job.get("num") if isinstance(job.get("num"), int) else 1 << 30, p.name)

    return sorted(found, key=order)


def job_record(job_dir: Path) -> dict[str, Any]:
    """What the table needs about one job, from its folder alone."""
    job = _read_json(job_dir / JOB_FILE) or {}
    summary = _read_json(job_dir / "summary.json") or {}
    overrides = job.get("overrides")
    if overrides is None:  # a folder from before job.json: its name is Hydra's override_dirname
        overrides = [p for p in job_dir.name.split(",") if "=" in p]  # (a value holding "," or "/" is cut)
    status = job.get("status") or ("completed" if summary else "unknown")
    objective = job.get("objective")
    rec: dict[str, Any] = {
        "dir": job_dir, "num": job.get("num"), "status": status, "error": job.get("error"),
        "overrides": {k.lstrip("+~"): v for k, _, v in (o.partition("=") for o in overrides)},
        "objective": objective if isinstance(objective, (int, float)) and math.isfinite(objective) else None,
        "objective_name": job.get("objective_name"), "summary": summary,
        "stand_in": bool(summary.get("stand_in")), "count": summary.get("count"),
    }
    rec.update({f"{m}_{g}": metric_of(summary, m, g) if summary else None for g in GROUPS for m in METRICS})
    return rec


def swept_keys(records: Sequence[Mapping[str, Any]], declared: Sequence[str] = ()) -> list[str]:
    """The table's key columns: the keys the sweep declares (sweep.json), then override keys whose value differs
    between jobs (a key equal in every job is no column)."""
    keys = list(dict.fromkeys(k for r in records for k in r["overrides"]))
    varying = [k for k in keys if len({r["overrides"].get(k) for r in records}) > 1]
    out = [k for k in declared if any(k in r["overrides"] for r in records)]
    out += [k for k in varying if k not in out]
    return out or ([] if declared or len(records) > 1 else keys)


def _cell(x: Any) -> str:
    return "-" if x is None else f"{x:.3f}" if isinstance(x, float) else str(x)


def _short(v: Any) -> Any:
    """An override value for the table and the console: long floats (Optuna's samples) to 4 significant digits."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        return v
    return f"{f:.4g}" if "." in str(v) else v


def table_rows(records: Sequence[Mapping[str, Any]], keys: Sequence[str]) -> tuple[list[str], list[list[Any]]]:
    header = ["job", *keys] + [f"{m} {g}" for g in GROUPS for m in METRICS] + ["n", "objective", "status"]
    rows = []
    for r in records:
        status = r["status"] + (" (stand-in)" if r["stand_in"] else "")
        rows.append([r["num"] if r["num"] is not None else r["dir"].name, *[r["overrides"].get(k) for k in keys],
                     *[r[f"{m}_{g}"] for g in GROUPS for m in METRICS], r["count"], r["objective"], status])
    return header, rows


def format_markdown(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    cells = [[_cell(c) for c in row] for row in rows]
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(c.replace("|", "\\|") for c in row) + " |" for row in cells]
    return "\n".join(out)


def format_csv(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows([header, *(["" if c is None else c for c in row] for row in rows)])
    return buf.getvalue()


def write_sweep_table(sweep_dir: Path | str, quiet: bool = True) -> dict[str, Any] | None:
    """(Re)write sweep.md, sweep.csv and best.json in ``sweep_dir``; returns best.json's content (or None)."""

    sweep_dir = Path(sweep_dir)
    records = [job_record(d) for d in job_dirs(sweep_dir)]
    if not records:
        if not quiet:
            print(f"{sweep_dir}: no job folders (job.json / summary.json) yet")
        return None
    declared = (_read_json(sweep_dir / SWEEP_FILE) or {}).get("swept_keys") or ()
    keys = swept_keys(records, declared)
    header, rows = table_rows(records, keys)
    md_rows = [[row[0], *[_short(v) for v in row[1:1 + len(keys)]], *row[1 + len(keys):]] for row in rows]
    done = [r for r in records if r["status"] == "completed" and r["objective"] is not None]
    best = max(done, key=lambda r: r["objective"]) if done else None
    failed = [r for r in records if r["status"] == "failed"]
    md = [f"# sweep {sweep_dir.name}: {len(records)} jobs, {len(failed)} failed", "", format_markdown(header, md_rows)]
    best_json = None
    if best is not None:
        name = best["objective_name"] or "objective"
        best_json = {"job": best["num"], "dir": str(best["dir"]), "overrides": best["overrides"],
                     "objective": best["objective"], "objective_name": best["objective_name"],
                     **{f"{m}_{g}": best[f"{m}_{g}"] for g in GROUPS for m in METRICS}}
        md += ["", f"best: job {best['num']} ({name} {best['objective']:.4f}): "
               + " ".join(f"{k}={_short(best['overrides'][k])}" for k in keys if k in best["overrides"])
               + f"  -> {best['dir']}"]
    for r in failed:
        md.append(f"failed: job {r['num']} ({r['dir'].name}): {r['error'] or 'see its run.log'}")
    text = "\n".join(md) + "\n"
    atomic_write_text(sweep_dir / TABLE_MD, text)
    atomic_write_text(sweep_dir / TABLE_CSV, format_csv(header, rows))
    if best_json is not None:
        atomic_write_json(sweep_dir / BEST_FILE, best_json)
    if not quiet:
        print(text, end="")
        print(f"sweep table: {sweep_dir / TABLE_MD} and {sweep_dir / TABLE_CSV}")
    return best_json


# --------------------------------------------------------------------------- console lines


class PluginNoiseFilter(logging.Filter):
    """Hydra's own logging (``conf/hydra/hydra_logging/tea.yaml``) without the sweep plugins' setup lines (each job
    prints its own line, the sweep table has the best trial): the launchers' "Launching N jobs" / "#i : overrides",
    the Optuna sweeper's study settings and best trial, optuna's alembic "setup plugin". Warnings and errors pass."""

    QUIET = ("alembic", "hydra_plugins.hydra_optuna_sweeper", "hydra_plugins.hydra_joblib_launcher",
             "hydra._internal.core_plugins.basic_launcher")

    def filter(self, record: logging.LogRecord) -> bool:
        quiet = any(record.name == q or record.name.startswith(q + ".") for q in self.QUIET)
        return record.levelno >= logging.WARNING or not quiet


def job_line(record: Mapping[str, Any], keys: Sequence[str] | None = None) -> str:
    """One console line for a finished multirun job: its number, overrides (floats rounded), headline figures
    (or its error) and folder."""
    keys = list(record["overrides"]) if keys is None else keys
    ov = " ".join(f"{k}={_short(record['overrides'][k])}" for k in keys if k in record["overrides"])
    head = f"job {record['num']}" + (f"  {ov}" if ov else "")
    if record["status"] != "completed":
        return f"{head}: FAILED: {record['error'] or 'see its run.log'}"
    figures = "  ".join(f"{m} {_cell(record[f'{m}_all'])}" for m in METRICS)
    obj = record["objective"]
    name = record.get("objective_name") or "objective"
    tail = f"  ({record['count']} episodes" + (", stand-in" if record["stand_in"] else "") + ")"
    return f"{head}: {figures}" + (f"  objective {name} {obj:.4f}" if obj is not None else "") + tail \
        + f" -> {record['dir']}"


# --------------------------------------------------------------------------- the Hydra callback


def _is_multirun(config) -> bool:
    mode = config.hydra.get("mode") if "hydra" in config else None
    return mode == RunMode.MULTIRUN or str(mode) == "MULTIRUN"


def in_multirun() -> bool:
    """Whether this process runs a job of a Hydra multirun (sweep)."""
    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN


_RUN_DIR: list[Path] = []  # the folder the current job's run writes (set by the app; a shard's is a sub-folder)


def set_run_dir(path: Path | str | None) -> None:
    """Record where this process's current job writes its run (``tea.runtime.app`` calls it once the runner knows:
    a job of ``shard=i/n`` writes ``<job dir>/shard-i-of-n/``, which its job.json and console line describe)."""
    _RUN_DIR[:] = [] if path is None else [Path(path)]


def run_dir_of(config) -> Path:
    """The current job's run folder: the one the app recorded when it lies in this job's Hydra output folder (one an
    earlier run of this process recorded never applies), else the job's Hydra output folder."""
    out = Path(config.hydra.runtime.output_dir)
    if _RUN_DIR:
        rec, job = _RUN_DIR[0].resolve(), out.resolve()
        if rec == job or job in rec.parents:
            return _RUN_DIR[0]
    return out


class SweepSummary(Callback):
    """Hydra callback: one job.json per multirun job; the sweep table after each job and at the end."""

    def on_multirun_start(self, config, **kwargs: Any) -> None:
        try:
            sweep_dir = Path(str(config.hydra.sweep.dir))
            sweep_dir.mkdir(parents=True, exist_ok=True)
            atomic_write_json(sweep_dir / SWEEP_FILE, sweep_record(config))
        except Exception as e:  # the record must never stop the sweep it describes
            log.warning("sweep.json: could not record this multirun: %s", e)
        if "optuna" in str(config.hydra.sweeper.get("_target_", "")).lower():
            try:  # "A new study created in memory ...": the sweep table says what ran
                import optuna
            except ImportError:  # the sweeper itself reports the missing [sweep] extra
                return
            optuna.logging.set_verbosity(optuna.logging.WARNING)

    def on_job_start(self, config, **kwargs: Any) -> None:
        set_run_dir(None)  # a launcher may run several jobs in one process
        if not _is_multirun(config):
            return
        # the console shows warnings and errors only (the job's own line comes at its end); run.log keeps everything
        for h in logging.getLogger().handlers:
            if isinstance(h, logging.StreamHandler) and not isinstance(h, logging.FileHandler):
                h.setLevel(max(h.level, logging.WARNING))

    def on_job_end(self, config, job_return, **kwargs: Any) -> None:
        if not _is_multirun(config):
            return
        from hydra.core.utils import JobStatus

        try:
            out = run_dir_of(config)  # a shard's own folder: the shards of one job share its Hydra folder
            set_run_dir(None)  # used once: the next job records its own
            failed = job_return.status != JobStatus.COMPLETED
            value = job_return._return_value  # the objective, or what failed the job
            error = (f"{type(value).__name__}: {value}" if isinstance(value, BaseException) else str(value)) \
                if failed else None
            sweep = _read_json(Path(config.hydra.sweep.dir) / SWEEP_FILE) or {}
            out.mkdir(parents=True, exist_ok=True)
            atomic_write_json(out / JOB_FILE, {
                "num": int(config.hydra.job.num), "overrides": list(job_return.overrides or []),
                "status": "failed" if failed else "completed",
                "objective": float(value) if not failed and isinstance(value, (int, float)) else None,
                "objective_name": str(config.get("objective", "SR")), "error": error,
                "pid": os.getpid(), "sweep_id": sweep.get("id"),
            })
            write_sweep_table(Path(config.hydra.sweep.dir))
            rec = job_record(out)
            declared = sweep.get("swept_keys")
            quiet = {str(k) for k in (config.hydra.job.config.override_dirname.get("exclude_keys") or [])}
            print(job_line(rec, declared or [k for k in rec["overrides"] if k not in quiet]), flush=True)
        except Exception as e:  # the summary must never fail the job it describes
            log.warning("sweep table: could not record this job: %s", e)

    def on_multirun_end(self, config, **kwargs: Any) -> None:
        try:
            write_sweep_table(Path(config.hydra.sweep.dir), quiet=False)
        except Exception as e:
            log.warning("sweep table: could not write it: %s", e)


def main(argv: Iterable[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m tea.experiments.sweep", description="(Re)write a sweep folder's table and best job.")
    ap.add_argument("sweep_dirs", nargs="+", type=Path, help="results/sweeps/<name>")
    a = ap.parse_args(list(argv) if argv is not None else None)
    rc = 0
    for d in a.sweep_dirs:
        if not d.is_dir():
            print(f"{d}: not a folder")
            rc = 1
            continue
        write_sweep_table(d, quiet=False)
    return rc


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
