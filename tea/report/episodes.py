"""Read a run folder's episodes back: one plain row per finished episode, and its steps. The tracker, the HTML
browser and the figures all read the run folder through here (the folder is the source of truth)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any, Iterator, Sequence

from omegaconf import OmegaConf

from tea.core.records import EpisodeRow
from tea.core.types import SCENES, Episode
from tea.data.a2a import load_episode
from tea.data.synth.generate import split_name, split_params


def _json(path: Path, default: Any = None) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return default


def episode_dirs(run_dir: Path | str) -> list[Path]:
    """Finished episodes (those with evaluate.json), in scene order (SPEC) then by number."""
    run_dir = Path(run_dir)
    dirs = [p.parent for p in run_dir.glob("*/evaluate.json") if not p.parent.name.startswith(".")]

    def key(p: Path):
        scene, _, n = p.name.rpartition("_")
        return (SCENES.index(scene) if scene in SCENES else len(SCENES), scene, int(n) if n.isdigit() else 0, p.name)

    return sorted(dirs, key=key)


def read_steps(ep_dir: Path) -> list[dict[str, Any]]:
    path = Path(ep_dir) / "steps.jsonl"
    if not path.is_file():
        return []
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        line = line.strip()
        if line:
            try:
                out.append(json.loads(line))
            except ValueError:
                continue  # a torn last line of a killed run: the rest is still worth showing
    return out


def episode_row(ep_dir: Path) -> EpisodeRow:
    """id, scene, ground, subtasks, type, SR, NE, ISR (done/total and fraction), calls, steps, alarms, rethinks."""
    ev = _json(ep_dir / "evaluate.json", {}) or {}
    info = _json(ep_dir / "episode.json", {}) or {}
    stl = _json(ep_dir / "STL.json", None)
    steps = read_steps(ep_dir)
    isr = ev.get("ISR") or [0, 0]
    n_sub = info.get("n_subtasks") or (len(stl) if isinstance(stl, list) and stl else None)
    eid = ev.get("episode_id") or ep_dir.name
    return EpisodeRow(
        id=eid,
        scene=info.get("scene") or eid.rpartition("_")[0],
        ground=info.get("ground"),
        subtasks=n_sub,
        type=ev.get("type"),
        SR=ev.get("SR"),
        NE=ev.get("NE"),
        ISR_done=isr[0] if len(isr) > 1 else None,
        ISR_total=isr[1] if len(isr) > 1 else None,
        ISR=(isr[0] / isr[1]) if len(isr) > 1 and isr[1] else None,
        calls=info.get("calls"),
        steps=info.get("steps", len(steps)),
        alarms=sum(1 for s in steps if s.get("alarm")),
        tea_steps=sum(1 for s in steps if s.get("s_minus") is not None),
        rethinks=sum(1 for s in steps if s.get("rethink")),
        flips=sum(1 for s in steps if s.get("rethink") and s.get("decision")
                  and (s["decision"] or {}).get("action") != s.get("action")),
        error=info.get("error"),
    )


def episode_rows(run_dir: Path | str) -> list[EpisodeRow]:
    return [episode_row(d) for d in episode_dirs(run_dir)]


def run_config(run_dir: Path | str) -> dict[str, Any] | None:
    """A run folder's config.yaml as plain data (interpolations unresolved); None when absent or unreadable."""
    path = Path(run_dir) / "config.yaml"
    try:
        return OmegaConf.to_container(OmegaConf.load(path)) if path.is_file() else None
    except Exception:
        return None


def dataset_root(run_dir: Path | str) -> Path | None:
    """The dataset a run read, from its config.yaml, without generating anything."""
    try:
        root = (run_config(run_dir) or {}).get("dataset", {}).get("root")
    except AttributeError:
        return None
    if isinstance(root, dict) and str(root.get("_target_", "")).endswith("ensure_synthetic"):
        kw = {k: v for k, v in root.items() if k in ("scenes", "robots", "jpeg_quality", "write_gt", "preset")}
        params = split_params(int(root["episodes_per_scene"]), int(root["seed"]), **kw)
        p = Path(root["cache_dir"]) / split_name(params)
        return p if p.is_dir() else None
    if isinstance(root, str) and Path(root).is_dir():
        return Path(root)
    return None


def dataset_episode(root: Path | None, name: str, strict: bool = True) -> Episode | None:
    """The episode ``root/name`` of the dataset a run read, or None when it is not there or is damaged (the
    reports then show it without labels or frames rather than failing)."""
    if root is None or not (root / name / "label.json").is_file():
        return None
    try:
        return load_episode(root / name, strict=strict)
    except Exception:
        return None


def iter_evidence(ep_dir: Path) -> Iterator[tuple[Path, dict[str, Any]]]:
    for p in sorted(Path(ep_dir).glob("evidence/*/evidence.json")):
        d = _json(p)
        if isinstance(d, dict):
            yield p.parent, d


EPISODE_COLUMNS = ("id", "scene", "ground", "subtasks", "type", "SR", "NE", "ISR", "calls", "steps", "alarms", "flips")


def main(argv: Sequence[str] | None = None, prog: str = "python -m tea.report.episodes") -> int:
    """Print one row per finished episode of a run folder (tab-separated, with a header)."""

    ap = argparse.ArgumentParser(prog=prog, description="One row per finished episode of a run folder (TSV).")
    ap.add_argument("run_dir", type=Path)
    a = ap.parse_args(argv)
    rows = episode_rows(a.run_dir)
    if not rows:
        print(f"{a.run_dir}: no finished episode (no */evaluate.json): not a run folder, or nothing ran yet",
              file=sys.stderr)
        return 2
    fmt = lambda v: "-" if v is None else f"{v:.2f}" if isinstance(v, float) else str(v)  # noqa: E731
    print("\t".join(EPISODE_COLUMNS))
    for r in rows:
        print("\t".join(fmt(getattr(r, c)) for c in EPISODE_COLUMNS))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
