"""Experiment trackers mirror the local run folder (the source of truth); they never hold the only copy.

``NullTracker`` is the default. ``WandbTracker`` logs the redacted config, one row per finished episode and the
summary; wandb reads its own key from ``WANDB_API_KEY`` (never from our config).
"""

from __future__ import annotations

from typing import Any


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


class WandbTracker(NullTracker):
    name = "wandb"

    def __init__(self, project: str = "tea-agrivln", entity: str | None = None, mode: str = "online",
                 group: str | None = None, tags: list[str] | None = None, dir: str | None = None):
        self.kw = dict(project=project, entity=entity, mode=mode, group=group, tags=list(tags or []), dir=dir)
        self.run = None

    def start(self, run_name: str, config: dict[str, Any]) -> None:
        import wandb  # lazy: heavy

        from tea.secrets import redacted_argv

        with redacted_argv():  # wandb records sys.argv: an override carrying a key must not reach it
            self.run = wandb.init(name=run_name, config=config, reinit=True,
                                  **{k: v for k, v in self.kw.items() if v is not None})

    def log_episode(self, row: dict[str, Any]) -> None:
        if self.run is not None:
            self.run.log({f"episode/{k}": v for k, v in row.items() if isinstance(v, (int, float)) and not isinstance(v, bool)})

    def log_summary(self, summary: dict[str, Any]) -> None:
        if self.run is None:
            return
        flat = {}
        for k in ("SR", "NE", "ISR", "count", "model_calls", "agent_steps", "infra_errors"):
            if summary.get(k) is not None:
                flat[k] = summary[k]
        for by, groups in summary.get("breakdown", {}).items():
            for g, agg in groups.items():
                for m in ("SR", "NE"):
                    if agg.get(m) is not None:
                        flat[f"{by}/{g}/{m}"] = agg[m]
        self.run.summary.update(flat)

    def log_metrics(self, metrics: dict[str, Any], step: int | None = None) -> None:
        if self.run is not None:
            row = {k: v for k, v in metrics.items() if isinstance(v, (int, float)) and not isinstance(v, bool)}
            self.run.log(row, step=step) if step is not None else self.run.log(row)

    def log_images(self, images: dict[str, Any], step: int | None = None) -> None:
        if self.run is None or not images:
            return
        import wandb

        row = {k: wandb.Image(v[..., ::-1].copy()) for k, v in images.items()}  # wandb wants RGB
        self.run.log(row, step=step) if step is not None else self.run.log(row)

    def finish(self) -> None:
        if self.run is not None:
            self.run.finish()
            self.run = None
