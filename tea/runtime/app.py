"""The Hydra app: ``main`` (the task of ``python run.py`` and ``tea-run``), ``cli`` (the console script) and ``run``
(config -> objective). Exit status: 0 done; 2 a user's mistake before any episode (one line, nothing written);
1 no episode scored, a callback raised or the run folder could not be written (read-only, full: one line naming the
path); 130 / 143 stopped by SIGINT / SIGTERM (finished episodes are kept and the summary says interrupted; rerun the
same command to resume)."""

from __future__ import annotations

import logging
import os
import sys
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig, OmegaConf

from tea.core import secrets
from tea.runtime.config import composed, run_hydra
from tea.core.errors import FatalError, RunFailed, StorageError
from tea.runtime.context import CallbackError
from tea.runtime.repeat import REPEATS_JSON, run_repeats
from tea.runtime.runner import Runner
from tea.experiments.sweep import NoObjective, check_objective, in_multirun, objective_value, set_run_dir

log = logging.getLogger("tea")


class JobFailed(RuntimeError):
    """A multirun job that could not run (its one-line reason); Hydra records the job as failed."""


class Interrupted(RuntimeError):
    """The run was stopped (a signal, or a callback that raised): its summary is written, marked interrupted."""

    def __init__(self, code: int, summary: dict, abandoned: bool = False):
        self.code, self.summary, self.abandoned = code, summary, abandoned
        super().__init__(f"interrupted (exit {code})")


def run(cfg: DictConfig) -> float:
    """Run the configured experiment; returns ``objective=`` (SR by default; larger is better, see tea.experiments.sweep).
    A run that scored no episode raises ``RunFailed``, and a multirun job without an objective raises
    ``NoObjective``: the sweeper records a failed trial, never 0.0. A stopped run raises ``Interrupted``."""
    name = str(cfg.get("objective", "SR"))
    try:
        check_objective(name)
    except ValueError as e:  # a config mistake: one line, before the first episode
        raise FatalError(f"config error: {e}") from None
    if int(cfg.get("repeat") or 1) > 1:  # K normal runs in <out_dir>/repeat-<k>/, then their summary
        summary = run_repeats(cfg, _run_checked)
        set_run_dir(Path(str(cfg.out_dir)))  # the summary over the repeats is the job's result
    else:
        summary = _run_checked(cfg)
    try:
        return objective_value(summary, name)
    except NoObjective as e:
        if in_multirun():
            raise
        log.warning("objective %s: %s", name, e)
        return float("nan")


def _run_checked(cfg: DictConfig) -> dict:
    """One run's summary; raises Interrupted (a stop) or RunFailed (nothing scored)."""
    if (Path(str(cfg.out_dir)) / REPEATS_JSON).is_file():
        raise FatalError(f"{cfg.out_dir} holds repeats (repeats.json): rerun it with its repeat=K, or give this run "
                         "another name (name=...)")
    runner = Runner(cfg)
    set_run_dir(runner.out)  # a multirun job's job.json and console line describe this folder (a shard's own)
    summary = runner.run()
    if summary.get("interrupted"):  # non-zero even when some episodes were scored: the run is not complete
        raise Interrupted(runner.exit_code, summary, runner.abandoned)
    if not summary.get("count"):
        n = len(summary.get("errors") or [])
        raise RunFailed(f"no episode was scored ({n} error(s), {summary.get('missing', 0)} missing): see "
                        f"{Path(cfg.out_dir) / 'errors.json'}")
    return summary


def _drop_empty_folder(path: Path) -> None:
    """Hydra makes the job's folder before the task runs: a run stopped before its first write leaves none (in a
    multirun also the empty folders between it and the sweep folder: an override value with "/" nests them)."""
    stop = Path(str(HydraConfig.get().sweep.dir)).resolve() if in_multirun() else None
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
    composed()  # composition errors were one line (tea.runtime.config.run_hydra); from here Hydra reports as usual
    secrets.install()  # idempotent (run.py did it before Hydra parsed the command line)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    out = Path(str(cfg.get("out_dir"))) if OmegaConf.select(cfg, "out_dir", throw_on_resolution_failure=False) else None
    try:
        return run(cfg)
    except FatalError as e:
        if out is not None:
            _drop_empty_folder(out)
        msg = secrets.scrub(f"tea: {e}")
        if in_multirun():
            log.error("job failed: %s", msg)
            raise JobFailed(msg) from None  # the job is marked failed; the other jobs still run
        print(msg, file=sys.stderr)
        raise SystemExit(1 if isinstance(e, StorageError) else 2) from None
    except Interrupted as e:
        if e.abandoned:  # a thread stuck in a request (a library's pool thread too) must not hold the exit
            sys.stdout.flush()
            sys.stderr.flush()
            logging.shutdown()
            os._exit(e.code)
        raise SystemExit(e.code) from None  # a sweep stops too: stop means stop
    except CallbackError as e:
        print(secrets.scrub(f"tea: {e}; finished episodes are kept"), file=sys.stderr)
        raise SystemExit(1) from None
    except OSError as e:  # a file fault outside the run folder's own writes (repeats.json, ...): one line, the path
        if e.filename is None or in_multirun():
            raise
        print(secrets.scrub(f"tea: {e.filename}: {e.strerror or e}; finished episodes are kept"), file=sys.stderr)
        raise SystemExit(1) from None
    except KeyboardInterrupt as e:  # Ctrl-C outside the episodes (pre-flight, a split being generated)
        if out is not None:
            _drop_empty_folder(out)
        print(f"tea: {e}" if str(e) else "tea: interrupted", file=sys.stderr)  # the generator says what it kept
        raise SystemExit(130) from None


def config_path() -> str:
    """The source tree's conf/ when running from a checkout (an editable install), else the copy shipped in the
    wheel as the package tea.conf."""
    src = Path(__file__).resolve().parent.parent.parent / "conf"
    return str(src) if (src / "config.yaml").is_file() else "pkg://tea.conf"


def cli() -> None:
    """Console script ``tea-run``: the same Hydra app as ``python run.py``."""
    secrets.install()
    run_hydra(hydra.main(version_base="1.3", config_path=config_path(), config_name="config")(main), config_path())
