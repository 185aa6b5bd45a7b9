"""A case-study figure like the paper's: per case, top to bottom, the camera image, the decision thought, the
traversability map (alarming zone drawn), the classifier's thought, and the rethinking thought. Each case is headed
by the label action beside the decided and rethought ones and whether the rethink was right; the cases are picked
to differ (a FORWARD overturned, a STOP overturned, an alarm on a right decision, a kept action).

    tea-report case-study RUN_DIR [--out PNG]      (or python -m tea.report.case_study RUN_DIR)
"""

from __future__ import annotations

import argparse
import json
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Sequence

from tea.core.types import FORWARD, STOP
from tea.score.protocol import label_action_at, prediction_right
from tea.report.episodes import _json, dataset_episode, dataset_root, run_config
from tea.report.labels import run_label, run_meta
from tea.report.palette import method_colour

# the kinds of alarm step a case study should show, in the order they are picked
KINDS = ("FORWARD overturned", "STOP overturned", "wrong alarm", "rethink kept the action")


@dataclass
class Case:
    folder: Path
    evidence: dict[str, Any]
    label: str | None = None  # the label action at the step (None: the dataset was not found)
    decided_right: bool | None = None
    final_right: bool | None = None

    @property
    def scene(self) -> str:
        return str(self.evidence.get("episode_id", "")).rsplit("_", 1)[0]

    @property
    def changed(self) -> bool:
        return self.evidence.get("final") != self.evidence.get("decided")

    def kinds(self) -> list[str]:
        d, f = self.evidence.get("decided"), self.evidence.get("final")
        out = []
        if self.evidence.get("alarm"):
            if d == FORWARD and f == STOP:
                out.append("FORWARD overturned")
            if d == STOP and f == FORWARD:
                out.append("STOP overturned")
            if self.decided_right:  # the alarm questioned a right decision
                out.append("wrong alarm")
            if not self.changed:
                out.append("rethink kept the action")
        return out

    @property
    def verdict(self) -> str:
        """Whether the rethink (or, without an alarm, the decision) was right by the label."""
        if self.final_right is None:
            return "label unknown"
        if not self.evidence.get("alarm"):
            return "decision right" if self.final_right else "decision wrong"
        if self.changed:
            return "rethink right" if self.final_right else "rethink wrong"
        return "kept, right" if self.final_right else "kept, wrong"


def collect_cases(run_dir: Path, alarm_only: bool = True, data_root: Path | None = None) -> list[Case]:
    """Every evidence step of a run, with its label action and whether the decided and final actions were right
    (from the dataset the run read, when it can be found)."""

    run_dir = Path(run_dir)
    root = data_root if data_root is not None else dataset_root(run_dir)
    episodes: dict[str, Any] = {}
    out = []
    for ev in sorted(run_dir.glob("*/evidence/*/evidence.json")):
        try:
            d = json.loads(ev.read_text(encoding="utf-8"))
        except (OSError, ValueError):
            continue
        if not isinstance(d, dict) or (alarm_only and not d.get("alarm")):
            continue
        c = Case(ev.parent, d)
        ep = ev.parent.parent.parent.name
        if ep not in episodes:
            episodes[ep] = dataset_episode(root, ep)
        labels, tick = getattr(episodes[ep], "labels", None), d.get("tick")
        if labels is not None and isinstance(tick, int):
            c.label = label_action_at(labels, tick)
            c.decided_right = prediction_right(labels, tick, d.get("decided"))
            c.final_right = prediction_right(labels, tick, d.get("final"))
        out.append(c)
    return out


def pick_cases(cases: Sequence[Case], n: int = 4) -> list[Case]:
    """Diverse cases: one of each kind in KINDS (a FORWARD overturned, a STOP overturned, a wrong alarm, a kept
    action), each from a scene not shown yet where possible; then the rest by unseen (kind, verdict, scene)."""
    out: list[Case] = []

    def take(pool: Iterable[Case]) -> bool:
        pool = [c for c in pool if c not in out]
        if not pool:
            return False
        seen = {c.scene for c in out}
        out.append(next((c for c in pool if c.scene not in seen), pool[0]))
        return True

    for kind in KINDS:
        if len(out) >= n:
            break
        take(c for c in cases if kind in c.kinds())
    while len(out) < n:
        seen = {(tuple(c.kinds()), c.verdict, c.scene) for c in out}
        fresh = [c for c in cases if (tuple(c.kinds()), c.verdict, c.scene) not in seen]
        if not take(fresh or cases):
            break
    return out


def find_cases(run_dir: Path, max_cases: int = 4, changed_only: bool = True, alarm_only: bool = True) -> list[Path]:
    """Evidence folders of diverse alarm steps (see pick_cases); ``changed_only`` prefers overturned actions when
    nothing else tells cases apart. Without alarm steps (``alarm_only=False``) any evidence step is taken."""
    cases = collect_cases(run_dir, alarm_only=alarm_only)
    if changed_only:
        cases = sorted(cases, key=lambda c: not c.changed)  # stable: overturns first within each kind
    return [c.folder for c in pick_cases(cases, max_cases)]


def _wrap(s: str | None, width: int = 46, lines: int = 7) -> str:
    t = textwrap.wrap((s or "").strip(), width)
    if len(t) > lines:
        t = t[: lines - 1] + [t[lines - 1][: width - 3] + "..."]
    return "\n".join(t)


def _as_case(c: Case | Path) -> Case:
    if isinstance(c, Case):
        return c
    folder = Path(c)
    found = [x for x in collect_cases(folder.parent.parent.parent, alarm_only=False) if x.folder == folder]
    return found[0] if found else Case(folder, json.loads((folder / "evidence.json").read_text(encoding="utf-8")))


OK, BAD, UNKNOWN = "#2e7d32", "#c0392b", "#555555"


STAND_IN_MARK = "(stand-in: heuristic models, not a paper result)"


def figure_title(run_dir: Path, title: str) -> str:
    """``title``, with the stand-in mark on a second line when the run used the heuristic stand-in (its run.json
    says so): like every table row of such a run, the figure is not a paper result."""
    run = _json(Path(run_dir) / "run.json")
    if isinstance(run, dict) and run.get("stand_in") and STAND_IN_MARK not in title:
        return f"{title}\n{STAND_IN_MARK}"
    return title


def _colour(right: bool | None) -> str:
    return UNKNOWN if right is None else OK if right else BAD


def render(cases: Sequence[Case | Path], out: Path, title: str = "", title_colour: str = "black") -> Path:
    import cv2
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cases = [_as_case(c) for c in cases]
    n = len(cases)
    if n == 0:
        raise ValueError("no alarm steps with evidence in this run (evidence.save=alarm keeps them)")
    fig, axes = plt.subplots(5, n, figsize=(4.4 * n, 13), squeeze=False, layout="constrained",
                             gridspec_kw={"height_ratios": [1.0, 0.8, 1.0, 0.8, 0.8]})
    for j, c in enumerate(cases):
        d: dict[str, Any] = c.evidence
        img = cv2.cvtColor(cv2.imread(str(c.folder / "image.jpg")), cv2.COLOR_BGR2RGB)
        tmap = cv2.cvtColor(cv2.imread(str(c.folder / "map.png")), cv2.COLOR_BGR2RGB)
        label = c.label or "unknown"
        kind = (c.kinds() or ["no alarm"])[0]
        bare = lambda a: str(a or "-").strip("[]")  # noqa: E731  (brackets cost a headline its width)
        head = (f"{kind}: {c.verdict}\n{d['episode_id']}  t={d['time']}\nlabel {bare(c.label) if c.label else '?'}"
                f"  |  decided {bare(d['decided'])}  |  rethought {bare(d['final']) if d.get('alarm') else '-'}")
        rethink = (f"rethought {d['final']} ({'changed' if c.changed else 'kept'})\n"
                   f"label {label}: {c.verdict}\n\n" + _wrap(d.get("rethink_thought"), lines=6)
                   if d.get("alarm") else "no alarm: no rethinking")
        judged = {True: "right", False: "wrong", None: "label unknown"}[c.decided_right]
        zone = f"S+ {d['s_plus']:.2f}  S- {d['s_minus']:.2f}  alarm {'on' if d['alarm'] else 'off'}"
        cells = [
            ("image", img, head, _colour(c.final_right)),
            ("text", f"decided {d['decided']} ({judged})\n\n" + _wrap(d.get("decision_thought")), "decision-maker",
             _colour(c.decided_right)),
            ("image", tmap, zone, "black"),
            ("text", f"G+ {d['positive']}  G- {d['negative']}\n\n" + _wrap(d.get("tea_thought")), "TEA classifier",
             "black"),
            ("text", rethink, "rethinking", _colour(c.final_right) if d.get("alarm") else "black"),
        ]
        for i, (kind_, content, caption, colour) in enumerate(cells):
            ax = axes[i][j]
            ax.set_xticks([])
            ax.set_yticks([])
            if kind_ == "image":
                ax.imshow(content)
            else:
                ax.text(0.03, 0.96, content, va="top", ha="left", fontsize=8.5, family="DejaVu Sans",
                        transform=ax.transAxes, wrap=False)
                ax.set_facecolor("#f7f7f2")
            ax.set_title(caption, fontsize=8.5 if i == 0 else 9, color=colour,
                         fontweight="bold" if i == 0 else "normal")
            if i in (1, 4) and colour != "black":
                for sp in ax.spines.values():
                    sp.set_edgecolor(colour)
                    sp.set_linewidth(2)
    if title:
        fig.suptitle(title, fontsize=11, color=title_colour)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _has_tea(run_dir: Path) -> bool | None:
    """Whether the run used TEA (from its config.yaml); None when unknown."""
    cfg = run_config(run_dir)
    if cfg is None:
        return None
    agent = cfg.get("agent") or {}
    return bool(agent.get("tea")) if "tea" in agent else False


def main(argv: Sequence[str] | None = None, prog: str = "python -m tea.report.case_study") -> int:
    """Writes RUN_DIR/case_study.png by default; a folder that is not a finished run: one line, exit 2."""

    ap = argparse.ArgumentParser(prog=prog, description="Render a case-study figure (like the paper's) from the "
                                 "evidence of a run folder: label, decided and rethought actions per case.")
    ap.add_argument("run_dir", type=Path)
    ap.add_argument("--out", type=Path, help="default: RUN_DIR/case_study.png (the committed docs/ figure is "
                    "only rewritten when you name it)")
    ap.add_argument("--cases", type=int, default=4)
    ap.add_argument("--title", default="")
    ap.add_argument("--all-steps", action="store_true", help="also steps without an alarm (evidence.save=tea)")
    a = ap.parse_args(argv)
    if not a.run_dir.is_dir():
        print(f"{a.run_dir}: no such folder", file=sys.stderr)
        return 2
    if not (a.run_dir / "summary.json").is_file() and not (a.run_dir / "run.json").is_file():
        print(f"{a.run_dir}: not a run folder (no run.json / summary.json)", file=sys.stderr)
        return 2
    if a.cases < 1:
        print(f"--cases {a.cases}: give at least 1", file=sys.stderr)
        return 2
    cases = pick_cases(collect_cases(a.run_dir, alarm_only=not a.all_steps), a.cases)
    if not cases and not a.all_steps:
        cases = pick_cases(collect_cases(a.run_dir, alarm_only=False), a.cases)
    if not cases:
        if _has_tea(a.run_dir) is False:
            print(f"{a.run_dir}: this run did not use TEA (agent.tea is false, e.g. experiment=agrivln / random / "
                  "fixed / oracle), so it has no traversability evidence to show. Run a TEA experiment, e.g. "
                  "python run.py experiment=tea_agrivln.", file=sys.stderr)
        else:
            print(f"{a.run_dir}: no evidence folders ({{episode}}/evidence/). Evidence is kept for alarm steps by "
                  "default (evidence.save=alarm); rerun with evidence.save=tea to keep every TEA step.", file=sys.stderr)
        return 1
    pool = collect_cases(a.run_dir, alarm_only=True)
    missing = [k for k in KINDS if not any(k in c.kinds() for c in pool)]
    if pool and missing:
        print(f"  none of the {len(pool)} alarm steps is a {' / '.join(missing)} case")
    out = a.out or a.run_dir / "case_study.png"

    meta = run_meta(a.run_dir)
    label = run_label(a.run_dir)
    title = figure_title(a.run_dir, a.title or f"TEA case study: {label} ({a.run_dir.name})")
    render(cases, out, title, method_colour(meta["experiment"], label, {label: "black"}))
    for c in cases:
        print(f"  {c.evidence.get('episode_id')} t={c.evidence.get('time')}: {', '.join(c.kinds()) or 'no alarm'}; "
              f"label {c.label or '?'}, decided {c.evidence.get('decided')}, final {c.evidence.get('final')} "
              f"({c.verdict})")
    print(out)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
