"""``tea.run``: the names ``run.py``, ``tea-run`` and older code import, re-exported from their homes.

The run folder ``results/<name>/`` (the local source of truth; trackers only mirror it):
  ``config.yaml``        the resolved config (secrets redacted); ``run.json`` its hash, prompt hashes, models,
                         argv (redacted), git commit + dirty flag, package and library versions
  ``{episode_id}/``      ``STL.json``, ``log.json``, ``predict.json``, ``evaluate.json`` (the published format, so
                         ``tea-eval`` rescores it), ``steps.jsonl``, ``plan.json``, ``episode.json``; from callbacks:
                         ``tea_metrics.json`` (synthetic GT only), ``evidence/`` (alarm steps); closed loop adds
                         ``trajectory.json``, ``closed_loop.json`` and ``topdown.png``
  ``summary.json``       the aggregate and the paper's breakdowns; ``errors.json`` what was skipped and why;
                         ``run.log`` the run's log, ending with its final metrics and wall time
Start-up order (docs/fail_fast.md): validate -> build -> pre-flight -> lock -> episodes -> summary
(``tea.runtime.runner``); the Hydra app is ``tea.runtime.app``; callbacks are ``tea.callbacks``.
"""

from tea.runtime.app import Interrupted, JobFailed, cli, config_path, main, run
from tea.runtime.console import format_traversability, print_summary
from tea.runtime.context import CallbackError, EpisodeContext, RunContext
from tea.runtime.episode import Cancelled
from tea.runtime.run_folder import _decision_json, config_hash, plain_config, prompt_hashes, step_json
from tea.runtime.runner import RUN_LOG, STAND_IN, Runner
from tea.runtime.writers import Writer

__all__ = ["Runner", "run", "main", "cli", "config_path", "JobFailed", "Interrupted", "Writer", "Cancelled",
           "CallbackError", "RunContext", "EpisodeContext", "config_hash", "plain_config", "prompt_hashes",
           "step_json", "print_summary", "format_traversability", "RUN_LOG", "STAND_IN", "_decision_json"]
