"""Pre-flight: build, find and load everything the agent needs before the first episode, so a missing weight file,
API key, server, dataset or tracker login stops the run at once with one line, instead of failing every episode.

Order (cheapest first, so the common mistakes are reported in seconds):
  1. each model the agent uses: the API key is set; the server answers ``GET <base_url>/models`` within
     ``preflight.timeout_s`` and serves the configured model; local weights are on disk (the hub only with
     ``allow_download``); the segmenter's weights likewise;
  2. the tracker: wandb importable and logged in (or ``WANDB_MODE`` offline/disabled);
  3. the dataset root: exists, holds episodes (a synthetic split is generated here on first use);
  4. the loads: local models and the segmenter are loaded now, not on the first step.
Baselines that need no model (random, fixed, oracle) check only the dataset and the tracker.
"""

from __future__ import annotations

import json
import logging
import time
from typing import Any, Callable, Sequence

from hydra.utils import instantiate

from tea.core.errors import FatalError, PreflightError
from tea.core.secrets import scrub
from tea.data.a2a import EpisodeError, reason_counts, warning_lines
from tea.method.agent import AgriVLNAgent
from tea.runtime.build import load_dataset, role_configs
from tea.runtime.shard import load_error_rows
from tea.segment.sam2 import Sam2Segmenter, Sam2WeightsNotFound, resolve_sam2_weights
from tea.vlm.hf import HFChatModel, MissingWeightsError
from tea.vlm.openai_backend import MissingAPIKeyError, OpenAIChatModel, ServiceUnreachable
from tea.vlm.registry import build_models

log = logging.getLogger(__name__)

DEFAULT_TIMEOUT_S = 5.0


def one_line(text: str) -> str:
    """Multi-line library messages (SAM 2's "Looked at:" list) as one line."""
    lines = [ln.strip().lstrip("- ").strip() for ln in str(text).splitlines()]
    return scrub("; ".join(ln for ln in lines if ln).replace(":;", ":"))


def unwrap(exc: BaseException) -> BaseException:
    """The error under Hydra's ``InstantiationException`` (a ``MissingExtra`` raised by a component's constructor
    reads as itself: one line naming the extra, not Hydra's wrapper)."""
    seen = exc
    while type(seen).__name__ == "InstantiationException" and seen.__cause__ is not None:
        seen = seen.__cause__
    return seen


def _fail(what: str, exc: BaseException) -> PreflightError:
    exc = unwrap(exc)
    msg = str(exc) or type(exc).__name__
    if not isinstance(exc, (FileNotFoundError, PreflightError)) and type(exc).__name__ not in msg:
        msg = f"{type(exc).__name__}: {msg}"
    return PreflightError(one_line(f"{what}: {msg}"))


# --------------------------------------------------------------------------- models


def used_models(agent: Any, components: Any) -> dict[str, Any]:
    """"planner/decider/..." -> backend (unwrapped from the reply cache): the roles ``agent`` really uses, one entry
    per model instance (``components.models``: built here when the agent uses any)."""
    if not isinstance(agent, AgriVLNAgent):
        return {}
    roles = ["planner", "decider"] + (["classifier"] if agent.uses_tea else [])
    by_id: dict[int, tuple[list[str], Any]] = {}
    for r in roles:
        m = components.models[r]
        while getattr(m, "inner", None) is not None:  # the reply cache, then a batching scheduler, then the backend
            m = m.inner
        by_id.setdefault(id(m), ([], m))[0].append(r)
    return {"/".join(rs): m for rs, m in by_id.values()}


def probe_server(model: Any, timeout_s: float) -> None:
    """``GET <base_url>/models`` through the backend's own client (its proxies, TLS, redirects): the server is up,
    takes our key and serves ``model.model``."""

    url = model.url + "/models"
    what = f"{model.name}: server {model.url}"
    try:
        status, body = model.get("models", timeout_s)
    except ServiceUnreachable as e:
        if e.timed_out:
            raise PreflightError(f"{what} did not answer within {timeout_s:g} s (GET {url}); is it running? "
                                 "(preflight.timeout_s=, vlm.base_url=)") from None
        if "refused" in str(e).lower():
            raise PreflightError(f"{what} refused the connection (GET {url}): nothing listens there; is the server "
                                 "running and the port right? (vlm.base_url=)") from None
        raise PreflightError(one_line(f"{what} is unreachable (GET {url}: {e}); is it running and is the URL "
                                      "right? (vlm.base_url=)")) from None
    if status in (401, 403):
        env = model.api_key_env or "(none: api_key_env is null)"
        raise PreflightError(f"{what} refused the API key from {env} (HTTP {status} on GET {url})")
    if status >= 400:
        # reachable: a server without /models (404) or a transient fault is left to the run's retries
        log.warning("%s: GET %s answered HTTP %d; going on", model.name, url, status)
        return
    try:
        ids = [str(m.get("id")) for m in json.loads(body).get("data", []) if isinstance(m, dict)]
    except Exception:
        ids = []
    if ids and model.model not in ids:
        shown = ", ".join(ids[:6]) + (", ..." if len(ids) > 6 else "")
        raise PreflightError(f"{what} does not serve {model.model!r} (it serves: {shown}); set vlm.model= "
                             "(or VLLM_MODEL) to one of those")


def check_model(role: str, model: Any, cfg: Any) -> None:
    """Cheap checks of one backend (no weights loaded yet)."""
    if isinstance(model, OpenAIChatModel):
        try:
            model._read_key()
        except MissingAPIKeyError as e:  # its message starts with the model's name
            raise PreflightError(one_line(f"{role} model: {e}")) from None
        if _pf(cfg, "check_server", True):
            probe_server(model, float(_pf(cfg, "timeout_s", DEFAULT_TIMEOUT_S)))
    elif isinstance(model, HFChatModel):
        try:
            model.resolve_weights()
        except MissingWeightsError as e:
            raise _fail(f"{role} model {model.name}", e) from None


def check_segmenter(seg: Any) -> None:
    if isinstance(seg, Sam2Segmenter) and not seg.allow_download:
        try:
            resolve_sam2_weights(seg.model, seg.checkpoints_dir)
        except Sam2WeightsNotFound as e:
            raise _fail("segmenter sam2", e) from None


# --------------------------------------------------------------------------- tracker


def check_tracker(tracker: Any) -> None:
    """A tracker that can check itself (``check()``: wandb importable and logged in) does so now."""
    tracker = getattr(tracker, "inner", tracker)  # the tracker callback wraps trackers in its redaction
    check = getattr(tracker, "check", None)
    if callable(check):
        check()


# --------------------------------------------------------------------------- dataset


def load_dataset_checked(cfg: Any):
    """The run's dataset; a missing or empty root, or one without a single usable episode, is a PreflightError."""
    try:
        ds = load_dataset(cfg)
    except EpisodeError as e:
        hint = " (set dataset.root= or A2A_ROOT)" if "does not exist" in e.reason or "not a folder" in e.reason else ""
        raise PreflightError(one_line(f"dataset: {e}{hint}")) from None
    except (ValueError, OSError) as e:  # a bad selection (unknown scene), an unwritable cache for the generator
        raise _fail("dataset", e) from None
    if not ds.episodes:
        if ds.errors and cfg.get("shard"):
            return ds  # this shard's slice holds only broken episodes: they are reported, the other shards run
        if ds.errors:
            raise PreflightError(no_usable_episode(ds.root, ds.errors))
        sel = any(cfg.dataset.get(k) is not None for k in ("scenes", "ids", "limit"))
        raise PreflightError(f"dataset {ds.root}: no episode folders ({{scene}}_{{n}}/)"
                             + (" match the selection (dataset.scenes / ids / limit)" if sel else " in it"))
    return ds


def no_usable_episode(root, errors, shown: int = 5) -> str:
    """The one line of a dataset without a usable episode: the counts per reason, and where to see each one."""
    counts = reason_counts(errors)
    parts = [f"{n} x {rule}" for rule, n in counts[:shown]]
    if len(counts) > shown:
        parts.append(f"+{len(counts) - shown} more reasons")
    return one_line(f"dataset {root}: none of its {len(errors)} episode(s) is usable: " + "; ".join(parts)
                    + f" (every problem, file by file: tea-validate {root})")


SHOWN_ERRORS = 10  # broken episodes named in the log one by one; the rest are counted (errors.json has all)


def report_dataset(dataset) -> list[dict[str, Any]]:
    """Log the dataset's warnings (one line per kind, naming the episodes) and its broken episodes (each naming the
    file and the rule, the first ``SHOWN_ERRORS``, then ``+N more``); returns the errors.json rows of the latter."""
    for line in warning_lines(dataset.warnings):
        log.warning("%s", line)
    for e in dataset.errors[:SHOWN_ERRORS]:
        log.warning("skipped broken episode: %s", e)
    if len(dataset.errors) > SHOWN_ERRORS:
        log.warning("skipped broken episodes: +%d more (all in errors.json; every problem: tea-validate %s)",
                    len(dataset.errors) - SHOWN_ERRORS, dataset.root)
    return load_error_rows(dataset)


# --------------------------------------------------------------------------- the whole check


def _pf(cfg: Any, key: str, default: Any) -> Any:
    node = cfg.get("preflight") if hasattr(cfg, "get") else None
    return default if node is None or node.get(key) is None else node.get(key)


def problems_text(problems: Sequence[str]) -> str:
    """Every problem of the pre-flight at once, in one line, so a user fixes them in one go."""
    problems = list(dict.fromkeys(problems))
    if len(problems) == 1:
        return problems[0]
    return f"{len(problems)} problems stop this run: " + "; ".join(f"({i}) {p}" for i, p in enumerate(problems, 1))


def run_preflight(cfg: Any, models: dict[str, Any], segmenter: Any = None,
                  checks: Sequence[tuple[str, Callable[[], None]]] = (), dataset: bool = True):
    """Check and load the run's components; returns the loaded dataset. ``models``: role(s) -> backend
    (``used_models``); ``segmenter``: TEA's segmenter, or None when the agent runs no TEA; ``checks``: (name, fn)
    of the callbacks that check something themselves (a tracker's login). Raises ``PreflightError`` listing every
    problem found (in one line) before any load; writes nothing under the run folder. The time it reports leaves
    out the dataset's load (a synthetic split is generated then, on first use), reported apart. ``dataset=False``
    (the policy server, whose frames come from its clients): no dataset is loaded, None is returned."""
    t0 = time.perf_counter()
    found = []
    steps = [*((lambda r=role, m=m: check_model(r, m, cfg)) for role, m in models.items()),
             *([lambda: check_segmenter(segmenter)] if segmenter is not None else []),
             *(check for _name, check in checks)]
    for step in steps:  # every check runs: all missing models, weights, keys and servers are listed at once
        try:
            step()
        except FatalError as e:
            found.append(str(e))
        except Exception as e:  # a component that cannot even be checked is a start-up failure too
            found.append(str(_fail("pre-flight", e)))
    if found:
        raise PreflightError(problems_text(found))
    t_data = time.perf_counter()
    data = load_dataset_checked(cfg) if dataset else None
    t_data = time.perf_counter() - t_data
    loads = [(f"{role} model", m) for role, m in models.items()]
    loads += [("segmenter", segmenter)] if segmenter is not None else []
    for what, obj in loads:
        if callable(getattr(obj, "load", None)):
            try:
                obj.load()
            except Exception as e:
                raise _fail(f"{what} {getattr(obj, 'name', '?')}: could not load", e) from None
    names = ", ".join(f"{r}={getattr(m, 'name', '?')}" for r, m in models.items()) or "none"
    if data is None:
        log.info("pre-flight passed in %.1f s (models: %s)", time.perf_counter() - t0, names)
        return None
    log.info("pre-flight passed in %.1f s (models: %s); dataset ready in %.1f s (%d episodes)",
             time.perf_counter() - t0 - t_data, names, t_data, len(data.episodes))
    return data


def build_problem(what: str, exc: BaseException) -> str:
    """A component that could not be built (a missing extra, a bad argument), as one pre-flight line."""
    exc = unwrap(exc)
    if isinstance(exc, FatalError):
        return one_line(str(exc))
    return str(_fail(what, exc))


def build_problems(cfg: Any, error: BaseException) -> list[str]:
    """What stopped the run's components from being built (``error``), each model role and the segmenter tried
    alone, so every missing extra or bad setting is named at once (building is cheap: weights load later)."""
    agent = cfg.get("agent") or {}
    if "AgriVLNAgent" not in str(agent.get("_target_", "")):
        return [build_problem("could not build the run's components", error)]
    uses_tea = bool(agent.get("tea", False))
    out = []
    for role, node in role_configs(cfg).items():
        if role == "classifier" and not uses_tea:
            continue
        try:
            build_models({role: node}, cache_dir=None)
        except Exception as e:
            out.append(build_problem(f"{role} model", e))
    if uses_tea:
        try:
            instantiate(cfg.segmenter)
        except Exception as e:
            out.append(build_problem(f"segmenter {cfg.segmenter.get('_target_')}", e))
    return out or [build_problem("could not build the run's components", error)]
