"""Experiment trackers mirror the local run folder (the source of truth); they never hold the only copy.

``NullTracker`` is the default. ``WandbTracker`` (``tracker=wandb``; what it logs: docs/research.md, "wandb") logs
the redacted config and per-episode scalars as episodes finish, and at the end, read back from the run folder (so a
resumed run is complete), the episodes table, the summary with its breakdowns, a few evidence images and the run
files as an artifact. It writes under ``<run>/wandb/``, offline unless the user says otherwise, reads its key from
``WANDB_API_KEY`` (never from our config); any wandb error gives one warning line and the run goes on locally.
"""

from __future__ import annotations

import contextlib
import json
import logging
import netrc
import os
import re
from pathlib import Path
from typing import Annotated, Any, Literal

from tea.core.errors import PreflightError, require_extra
from tea.core.params import NONNEG, POS
from tea.core.records import RunSummary
from tea.core.secrets import redacted_argv
from tea.experiments.sweep import in_multirun
from tea.report.case_study import find_cases
from tea.report.episodes import episode_rows

log = logging.getLogger("tea.callbacks.trackers")


class NullTracker:
    name = "none"

    def start(self, run_name: str, config: dict[str, Any]) -> None:
        pass

    def log_episode(self, row: dict[str, Any]) -> None:
        pass

    def log_summary(self, summary: dict[str, Any]) -> None:
        pass

    def log_metrics(self, metrics: dict[str, Any], step: int | None = None) -> None:
        """Generic numeric metrics (e.g. training losses, learning rate, eval scores) at an optional step."""

    def log_images(self, images: dict[str, Any], step: int | None = None) -> None:
        """Named BGR uint8 images (h, w, 3), e.g. predicted vs GT masks."""

    def finish(self) -> None:
        pass

    def fail(self) -> None:
        """The run raised: close the tracker's run as failed."""
        self.finish()


# --------------------------------------------------------------------------- pure pieces (tested without wandb)

EPISODE_COLUMNS = ("id", "scene", "ground", "subtasks", "type", "SR", "NE", "ISR", "calls", "alarms")


def summary_metrics(summary: dict[str, Any]) -> dict[str, Any]:
    """The summary flattened for a tracker: totals, the paper's breakdowns (subtasks / scene / ground, each with
    SR, NE, ISR, n), verdict types and TEA's accuracy against synthetic ground truth."""
    flat = _given(summary, ("SR", "NE", "ISR", "count", "model_calls", "agent_steps", "infra_errors", "plan_failed",
                            "missing"))
    flat.update(_uncertainty(summary))
    flat.update({f"types/{t}": n for t, n in (summary.get("types") or {}).items()})
    for by, groups in (summary.get("breakdown") or {}).items():
        for g, agg in groups.items():
            flat.update(_given(agg, ("SR", "NE", "ISR"), f"{by}/{g}/"))
            flat[f"{by}/{g}/n"] = agg.get("count", 0)
            flat.update(_uncertainty(agg, f"{by}/{g}/"))
    trav = summary.get("traversability") or {}
    for part in ("overall", "zone", "alarm"):
        for k, v in (trav.get(part) or {}).items():
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                flat[f"tea/{part}/{k}"] = v
    flat.update(_given(trav, ("steps",), "tea/"))
    return flat


def _given(d: dict[str, Any], keys: tuple[str, ...], prefix: str = "") -> dict[str, Any]:
    """``d``'s values under ``keys`` that are not None, their keys prefixed."""
    return {prefix + k: d[k] for k in keys if d.get(k) is not None}


def _uncertainty(agg: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    """SR's Wilson 95 % bounds, NE's standard error, the no-stop rate and NE / ISR over the stopped episodes."""
    ci = agg.get("SR_ci")
    out = {prefix + "SR_ci_lo": ci[0], prefix + "SR_ci_hi": ci[1]} if isinstance(ci, list) and len(ci) == 2 else {}
    return {**out, **_given(agg, ("NE_se", "no_stop_rate", "NE_stopped", "ISR_stopped"), prefix)}


def run_context(config: dict[str, Any]) -> dict[str, Any]:
    """Name, group and tags of a run, from its config and the run.json beside it (written before tracking starts)."""
    out = Path(str(config.get("out_dir") or "."))
    try:
        run = json.loads((out / "run.json").read_text())
    except (OSError, ValueError):
        run = {}
    choices = run.get("choices") or {}
    experiment = choices.get("experiment") or str(run.get("name") or config.get("name", "")).split("-")[0] or None
    multirun = in_multirun()
    sweep = config.get("sweep_name") or (out.parent.name if multirun else None)  # null: the folder named by its keys
    tags = [t for t in (
        experiment and f"experiment:{experiment}",
        choices.get("dataset") and f"dataset:{choices['dataset']}",
        choices.get("segmenter") and f"segmenter:{choices['segmenter']}",
        *[f"{role}:{m}" for role, m in sorted((run.get("models") or {}).items())],
        "stand-in" if run.get("stand_in") else None,
        multirun and f"sweep:{sweep}",
    ) if t]
    return {
        "name": out.name or str(config.get("name")),
        "group": str(sweep) if multirun else experiment,
        "tags": [t[:64] for t in tags],  # wandb's tag length limit
        "dir": str(out),
        "run": run,
    }


def wandb_logged_in() -> bool:
    if os.environ.get("WANDB_API_KEY", "").strip():
        return True
    try:
        rc = netrc.netrc(os.environ.get("NETRC") or None)
    except (OSError, netrc.NetrcParseError):
        return False
    host = os.environ.get("WANDB_BASE_URL", "https://api.wandb.ai").split("://")[-1].split("/")[0]
    return rc.authenticators(host) is not None


def artifact_name(name: str) -> str:
    return "run-" + re.sub(r"[^A-Za-z0-9._-]+", "_", name)[:120]


# --------------------------------------------------------------------------- wandb


class WandbTracker(NullTracker):
    name = "wandb"

    def __init__(self, project: str = "tea-agrivln", entity: str | None = None,
                 mode: Literal["online", "offline", "disabled", "shared"] = "offline", group: str | None = None,
                 tags: list[str] | None = None, dir: str | None = None, images: Annotated[int, NONNEG] = 4,
                 table: bool = True, artifact: bool = True, init_timeout: Annotated[float, POS] = 30.0):
        require_extra("tracker=wandb", "wandb", "wandb")
        self.project, self.entity, self.mode = project, entity, mode
        self.group, self.extra_tags, self.dir = group, list(tags or []), dir
        self.images, self.table, self.artifact, self.init_timeout = int(images), bool(table), bool(artifact), init_timeout
        self.run = None
        self.out: Path | None = None
        self._warned = False

    def check(self) -> None:
        """Pre-flight: in online mode, logged in (one line, before the first episode; ``__init__`` checked
        that wandb is installed)."""
        mode = self.mode or "online"  # the config resolves WANDB_MODE (conf/tracker/wandb.yaml)
        if mode == "online" and not wandb_logged_in():
            raise PreflightError("tracker=wandb: mode online needs a login: set WANDB_API_KEY (or run `wandb "
                                 "login`), or WANDB_MODE=offline / tracker.mode=offline, or tracker=none")

    def _disable(self, what: str, e: BaseException) -> None:
        """One line, then the run goes on locally without wandb."""
        if not self._warned:
            hint = " (set WANDB_API_KEY, or WANDB_MODE=offline)" if "key" in str(e).lower() or "login" in str(e).lower() else ""
            log.warning("wandb: %s failed: %s: %s%s; the run goes on locally (%s)", what, type(e).__name__,
                        str(e).splitlines()[0] if str(e) else "", hint, self.out or "its run folder")
            self._warned = True
        run, self.run = self.run, None
        if run is not None and what != "finish":
            with contextlib.suppress(Exception):
                run.finish(exit_code=1)

    def start(self, run_name: str, config: dict[str, Any]) -> None:
        ctx = run_context(config)
        self.out = Path(ctx["dir"])
        try:
            import wandb  # lazy: heavy

            wdir = Path(self.dir) if self.dir else self.out
            wdir.mkdir(parents=True, exist_ok=True)
            with redacted_argv():  # wandb records sys.argv: an override carrying a key must not reach it
                self.run = wandb.init(
                    project=self.project, entity=self.entity, mode=self.mode, dir=str(wdir),
                    name=ctx["name"], group=self.group or ctx["group"], tags=ctx["tags"] + self.extra_tags,
                    config=config, reinit="finish_previous",  # a multirun's next job closes the previous run
                    settings=wandb.Settings(init_timeout=float(self.init_timeout), console="off", silent=True),
                )
        except Exception as e:
            self._disable("init", e)

    def _log(self, row: dict[str, Any], step: int | None = None) -> None:
        """The numbers of ``row`` (not bools) logged at ``step``; a failure disables wandb (``_disable``)."""
        if self.run is None:
            return
        try:
            self.run.log({k: v for k, v in row.items() if isinstance(v, (int, float)) and not isinstance(v, bool)},
                         step=step)
        except Exception as e:
            self._disable("log", e)

    def log_episode(self, row: dict[str, Any]) -> None:
        scalars = {f"episode/{k}": v for k, v in row.items()}
        isr = row.get("ISR")
        if isinstance(isr, (list, tuple)) and len(isr) == 2 and isr[1]:
            scalars["episode/ISR"] = isr[0] / isr[1]
        self._log(scalars)

    def log_summary(self, summary: dict[str, Any]) -> None:
        if self.run is None:
            return
        try:
            import wandb

            self.run.summary.update(summary_metrics(summary))
            if self.out is not None and self.table:
                left_out = {i.episode for i in RunSummary.from_json(summary).ignored or []}  # untrusted folders
                rows = [r for r in episode_rows(self.out) if r.id not in left_out]
                self.run.log({"episodes": wandb.Table(columns=list(EPISODE_COLUMNS),
                                                      data=[[getattr(r, c) for c in EPISODE_COLUMNS] for r in rows])})
            if self.out is not None and self.images > 0:
                self._log_images(wandb)
            if self.out is not None and self.artifact:
                art = wandb.Artifact(artifact_name(self.out.name), type="run-summary",
                                     metadata={"SR": summary.get("SR"), "NE": summary.get("NE"), "ISR": summary.get("ISR")})
                for f in ("summary.json", "config.yaml", "run.json", "errors.json"):
                    if (self.out / f).is_file():
                        art.add_file(str(self.out / f), name=f)
                self.run.log_artifact(art)
        except Exception as e:
            self._disable("summary", e)

    def _log_images(self, wandb) -> None:
        frames, maps, overlays = [], [], []
        for folder in find_cases(self.out, self.images, alarm_only=False):
            d = json.loads((folder / "evidence.json").read_text())
            cap = (f"{d['episode_id']} t={d['time']} {d['decided']}->{d['final']} "
                   f"S+ {d['s_plus']:.2f} S- {d['s_minus']:.2f} alarm {'on' if d['alarm'] else 'off'}")
            frames.append(wandb.Image(str(folder / "image.jpg"), caption=cap))
            maps.append(wandb.Image(str(folder / "map.png"), caption=cap))
            seg = sorted(folder.glob("segment_*.jpg"))
            if seg:
                overlays.append(wandb.Image(str(seg[0]), caption=f"{cap} ({seg[0].stem})"))
        if frames:
            self.run.log({"evidence/frame": frames, "evidence/map_with_zone": maps,
                          **({"evidence/overlay": overlays} if overlays else {})})

    def log_metrics(self, metrics: dict[str, Any], step: int | None = None) -> None:
        self._log(metrics, step)

    def log_images(self, images: dict[str, Any], step: int | None = None) -> None:
        if self.run is None or not images:
            return
        try:
            import wandb

            row = {k: wandb.Image(v[..., ::-1].copy()) for k, v in images.items()}  # wandb wants RGB
            self.run.log(row, step=step)
        except Exception as e:
            self._disable("log", e)

    def finish(self, exit_code: int = 0) -> None:
        run, self.run = self.run, None
        if run is not None:
            try:
                online = self.mode in (None, "online")  # an offline run's .url logs "URL not available" itself
                where = where_line(self.mode, getattr(run, "dir", None), getattr(run, "url", None) if online else None)
                run.finish(exit_code=exit_code)
                log.info("%s", where)
            except Exception as e:
                self._disable("finish", e)

    def fail(self) -> None:
        self.finish(exit_code=1)


def where_line(mode: str | None, files_dir: str | None, url: str | None) -> str:
    """Where the tracker's run went and how to look at it (printed when it finishes)."""
    if mode in (None, "online") and url:
        return f"wandb: run at {url}"
    run_dir = Path(files_dir).parent if files_dir else None  # <dir>/wandb/offline-run-<time>-<id>/files
    if run_dir is None:
        return f"wandb: {mode} run (no local folder)"
    return (f"wandb: {mode} run saved in {run_dir}; view it here with `wandb leet {run_dir}` "
            f"or upload it with `wandb sync {run_dir}`")
