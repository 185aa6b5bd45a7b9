"""A case-study figure like the paper's: per case, top to bottom, the camera image, the decision thought, the
traversability map (alarming zone drawn), the classifier's thought, and the rethinking thought."""

from __future__ import annotations

import json
import textwrap
from pathlib import Path
from typing import Any


def find_cases(run_dir: Path, max_cases: int = 4, changed_only: bool = True, alarm_only: bool = True) -> list[Path]:
    """Evidence folders of alarm steps, preferring ones whose action changed, one per scene and decided action."""
    cands = []
    for ev in sorted(Path(run_dir).glob("*/evidence/*/evidence.json")):
        d = json.loads(ev.read_text())
        if alarm_only and not d.get("alarm"):
            continue
        changed = d.get("final") != d.get("decided")
        cands.append((not changed, ev.parent, d))
    if changed_only and any(not c[0] for c in cands):
        cands = [c for c in cands if not c[0]]
    out, seen = [], set()
    for _, folder, d in sorted(cands, key=lambda c: c[0]):
        key = (d["episode_id"].rsplit("_", 1)[0], d["decided"])
        if key in seen:
            continue
        seen.add(key)
        out.append(folder)
        if len(out) >= max_cases:
            break
    for _, folder, _ in cands:  # fill up if there were fewer distinct ones
        if len(out) >= max_cases:
            break
        if folder not in out:
            out.append(folder)
    return out


def _wrap(s: str | None, width: int = 46, lines: int = 7) -> str:
    t = textwrap.wrap((s or "").strip(), width)
    if len(t) > lines:
        t = t[: lines - 1] + [t[lines - 1][: width - 3] + "..."]
    return "\n".join(t)


def render(cases: list[Path], out: Path, title: str = "") -> Path:
    import cv2
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(cases)
    if n == 0:
        raise ValueError("no alarm steps with evidence in this run (evidence.save=alarm keeps them)")
    fig, axes = plt.subplots(5, n, figsize=(4.2 * n, 13), squeeze=False,
                             gridspec_kw={"height_ratios": [1.0, 0.9, 1.0, 0.9, 0.9]})
    for j, folder in enumerate(cases):
        d: dict[str, Any] = json.loads((folder / "evidence.json").read_text())
        img = cv2.cvtColor(cv2.imread(str(folder / "image.jpg")), cv2.COLOR_BGR2RGB)
        tmap = cv2.cvtColor(cv2.imread(str(folder / "map.png")), cv2.COLOR_BGR2RGB)
        cells = [
            ("image", img, f"{d['episode_id']}  t={d['time']}"),
            ("text", f"decided {d['decided']}\n\n" + _wrap(d.get("decision_thought")), "decision-maker"),
            ("image", tmap, f"S+ {d['s_plus']:.2f}  S- {d['s_minus']:.2f}  alarm {'on' if d['alarm'] else 'off'}"),
            ("text", f"G+ {d['positive']}  G- {d['negative']}\n\n" + _wrap(d.get("tea_thought")), "TEA classifier"),
            ("text", (f"rethought {d['final']}\n\n" + _wrap(d.get("rethink_thought")))
             if d.get("alarm") else "no alarm: no rethinking", "rethinking"),
        ]
        for i, (kind, content, label) in enumerate(cells):
            ax = axes[i][j]
            ax.set_xticks([])
            ax.set_yticks([])
            if kind == "image":
                ax.imshow(content)
            else:
                ax.text(0.03, 0.95, content, va="top", ha="left", fontsize=8.5, family="DejaVu Sans",
                        transform=ax.transAxes)
                ax.set_facecolor("#f7f7f2")
            ax.set_title(label, fontsize=9)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _has_tea(run_dir: Path) -> bool | None:
    """Whether the run used TEA (from its config.yaml); None when unknown."""
    cfg = Path(run_dir) / "config.yaml"
    if not cfg.is_file():
        return None
    from omegaconf import OmegaConf

    try:
        agent = OmegaConf.load(cfg).get("agent") or {}
    except Exception:
        return None
    return bool(agent.get("tea")) if "tea" in agent else False


def main(argv=None) -> int:
    """``python scripts/case_study.py RUN_DIR [--out PNG]``: writes RUN_DIR/case_study.png by default."""
    import argparse

    ap = argparse.ArgumentParser(prog="case_study.py", description="Render a case-study figure (like the paper's) "
                                 "from the evidence of a run folder.")
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--out", type=Path, help="default: RUN_DIR/case_study.png (the committed docs/ figure is "
                    "only rewritten when you name it)")
    ap.add_argument("--cases", type=int, default=4)
    ap.add_argument("--title", default="")
    ap.add_argument("--all-steps", action="store_true", help="also steps without an alarm (evidence.save=tea)")
    a = ap.parse_args(argv)
    if not (a.run_dir / "summary.json").is_file() and not (a.run_dir / "run.json").is_file():
        print(f"{a.run_dir}: not a run folder (no run.json / summary.json)")
        return 2
    cases = find_cases(a.run_dir, a.cases, alarm_only=not a.all_steps)
    if not cases and not a.all_steps:
        cases = find_cases(a.run_dir, a.cases, alarm_only=False)
    if not cases:
        if _has_tea(a.run_dir) is False:
            print(f"{a.run_dir}: this run did not use TEA (agent.tea is false, e.g. experiment=agrivln / random / "
                  "fixed / oracle), so it has no traversability evidence to show. Run a TEA experiment, e.g. "
                  "python run.py experiment=tea_agrivln.")
        else:
            print(f"{a.run_dir}: no evidence folders ({{episode}}/evidence/). Evidence is kept for alarm steps by "
                  "default (evidence.save=alarm); rerun with evidence.save=tea to keep every TEA step.")
        return 1
    out = a.out or a.run_dir / "case_study.png"
    print(render(cases, out, a.title or f"TEA case study: {a.run_dir.name}"))
    return 0
