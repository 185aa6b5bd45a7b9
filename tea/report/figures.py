"""Figures from run folders, as PNG and PDF:

  by_scene / by_ground   SR and NE per scene class / ground category, one bar per run (paper tables 4, 5)
  alarm_rates            how often the alarm fires on decided [FORWARD] / [STOP] (TEA steps), and how often a
                         rethink flips the action
  sweep_<key>            SR (and the objective) against each numeric swept parameter of a sweep folder

    tea-report figures RUN_OR_SWEEP_DIR... [--out DIR]     (default: <first dir>/figures)

Runs are named by their experiment and overrides (tea.report.labels), at one page width, with constrained layout
and one legend below the axes; each method keeps its colour in every figure (tea.report.palette).
"""

from __future__ import annotations

import argparse
import sys
import textwrap
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from tea.core.types import GROUND_CATEGORIES, SCENES
from tea.experiments.sweep import job_dirs, job_record, swept_keys
from tea.report.episodes import episode_dirs, read_steps
from tea.report.labels import KEY_LABELS
from tea.report.palette import colours
from tea.report.tables import RunFolderError, load_runs

ACTIONS = ("[FORWARD]", "[STOP]")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def layout_problems(fig) -> list[str]:
    """What a reader would trip over in a drawn figure: tick labels of one axis that overlap, text or a legend past
    the figure's edge, a legend over an axes (and so over its bars)."""
    fig.canvas.draw()
    r = fig.canvas.get_renderer()
    edge = fig.bbox
    out: list[str] = []

    def inside(bb) -> bool:
        return bb.x0 >= edge.x0 - 1 and bb.y0 >= edge.y0 - 1 and bb.x1 <= edge.x1 + 1 and bb.y1 <= edge.y1 + 1

    for k, ax in enumerate(fig.axes):
        lo, hi = sorted(ax.get_xlim())
        ticks = [t for t in ax.get_xticklabels()  # ticks beyond the view limits are not drawn
                 if t.get_visible() and t.get_text() and lo - 1e-9 <= t.get_position()[0] <= hi + 1e-9]
        boxes = [t.get_window_extent(r) for t in ticks]
        for i in range(len(boxes) - 1):
            if boxes[i].overlaps(boxes[i + 1]):
                out.append(f"axes {k}: x tick labels {ticks[i].get_text()!r} and {ticks[i + 1].get_text()!r} overlap")
        for t in [*ticks, ax.title, ax.xaxis.label]:
            if t.get_text() and not inside(t.get_window_extent(r)):
                out.append(f"axes {k}: {t.get_text()!r} is cut off at the figure's edge")
    titles = [ax.title for ax in fig.axes if ax.title.get_text()]
    for i in range(len(titles)):
        for j in range(i + 1, len(titles)):
            if titles[i].get_window_extent(r).overlaps(titles[j].get_window_extent(r)):
                out.append(f"titles {titles[i].get_text()!r} and {titles[j].get_text()!r} overlap")
    for leg in [*fig.legends, *[ax.get_legend() for ax in fig.axes if ax.get_legend()]]:
        bb = leg.get_window_extent(r)
        if not inside(bb):
            out.append("the legend runs past the figure's edge")
        if any(bb.overlaps(ax.get_window_extent(r)) for ax in fig.axes):
            out.append("the legend covers an axes")
    return out


def _save(fig, out: Path, name: str) -> list[Path]:
    """PNG and PDF at the figure's own size (constrained layout: nothing overlaps, nothing is cut); what still
    would is said on stderr."""
    for problem in layout_problems(fig):
        print(f"figure {name}: {problem}", file=sys.stderr)
    out.mkdir(parents=True, exist_ok=True)
    paths = [out / f"{name}.png", out / f"{name}.pdf"]
    for p in paths:
        fig.savefig(p, dpi=DPI)
    _plt().close(fig)
    return paths


DPI = 110
WIDTH_IN = 10.0  # one page width at DPI: figures grow downwards, never to 28 inches wide


def _legend(fig, handles, labels) -> None:
    """One legend for the figure, below its axes (never over a bar, never past the edge)."""
    if not labels:
        return

    wrapped = [textwrap.fill(lab, 38) for lab in labels]
    ncol = max(1, min(len(labels), int(WIDTH_IN // 3.2)))
    fig.legend(handles, wrapped, loc="outside lower center", ncols=ncol, fontsize=8, frameon=False)


def _tick_labels(ax, labels: Sequence[str], width: int = 12) -> None:
    """Tick labels wrapped onto two lines where long, rotated when there are many."""

    ax.set_xticks(range(len(labels)), [textwrap.fill(lab, width) for lab in labels],
                  rotation=30 if len(labels) > 5 else 0, ha="right" if len(labels) > 5 else "center", fontsize=8)


def alarm_stats(run_dir: Path) -> dict[str, Any]:
    """Per decided action: TEA steps, alarms, firing rate; flips (a rethink changed the action) over alarms."""

    st = {a: {"steps": 0, "alarms": 0, "flips": 0} for a in ACTIONS}
    for d in episode_dirs(run_dir):
        for s in read_steps(d):
            decided = (s.get("decision") or {}).get("action")
            if s.get("s_minus") is None or decided not in st:
                continue  # TEA did not run at this step
            st[decided]["steps"] += 1
            if s.get("alarm"):
                st[decided]["alarms"] += 1
                if s.get("action") != decided:
                    st[decided]["flips"] += 1
    st["all"] = {k: sum(st[a][k] for a in ACTIONS) for k in ("steps", "alarms", "flips")}
    for x in st.values():
        x["rate"] = x["alarms"] / x["steps"] if x["steps"] else None
        x["flip_rate"] = x["flips"] / x["alarms"] if x["alarms"] else None
    return st


def group_figure(runs: Sequence, by: str, out: Path, palette: dict[str, str] | None = None) -> list[Path]:
    """SR and NE per group, one bar per run; the two panels side by side, or stacked when there are many bars."""

    plt = _plt()
    palette = palette or colours(runs)
    groups = list(SCENES if by == "scene" else GROUND_CATEGORIES)
    groups += sorted({g for r in runs for g in ((r.summary.get("breakdown") or {}).get(by) or {})
                      if g not in groups and g not in ("all", "unknown") and r.count(by, g)})  # other places
    known = set(SCENES) | set(GROUND_CATEGORIES)
    labels = [g.replace("_", " ").capitalize() if g in known else g for g in groups]
    stacked = len(groups) * len(runs) > 24  # too many bars for half a page width each
    shape, size = ((2, 1), (WIDTH_IN, 7.2)) if stacked else ((1, 2), (WIDTH_IN, 4.2))
    fig, axes = plt.subplots(*shape, figsize=size, layout="constrained", squeeze=False)
    axes = axes.ravel()
    width = 0.8 / max(1, len(runs))
    x = np.arange(len(groups))
    for i, r in enumerate(runs):
        for ax, m in zip(axes, ("SR", "NE")):
            vals = [r.metric(by, g, m) if r.count(by, g) else None for g in groups]
            ax.bar(x + (i - (len(runs) - 1) / 2) * width, [np.nan if v is None else v for v in vals], width,
                   label=r.title, color=palette[r.label])
    for ax, m in zip(axes, ("SR (higher is better)", "NE in m (lower is better)")):
        _tick_labels(ax, labels)
        ax.set_title(m, fontsize=10)
        ax.grid(axis="y", alpha=0.3)
        ax.set_axisbelow(True)
    axes[0].set_ylim(0, 1.0)
    _legend(fig, *axes[0].get_legend_handles_labels())
    fig.suptitle(f"SR and NE by {'scene class' if by == 'scene' else 'ground category'}", fontsize=11)
    return _save(fig, out, f"by_{by}")


def alarm_figure(runs: Sequence, out: Path, palette: dict[str, str] | None = None) -> list[Path]:
    plt = _plt()
    palette = palette or colours(runs)  # before the runs without TEA steps are left out: colours stay
    stats = [alarm_stats(r.dir) for r in runs]
    runs, stats = [r for r, s in zip(runs, stats) if s["all"]["steps"]], [s for s in stats if s["all"]["steps"]]
    if not runs:  # no run used TEA: no alarm to show (runs without TEA would only add empty bars)
        return []
    cats = [*ACTIONS, "all"]
    fig, axes = plt.subplots(1, 2, figsize=(WIDTH_IN, 4.2), layout="constrained")
    width = 0.8 / len(runs)
    x = np.arange(len(cats))
    for i, (r, s) in enumerate(zip(runs, stats)):
        for ax, k, (num, den) in zip(axes, ("rate", "flip_rate"), (("alarms", "steps"), ("flips", "alarms"))):
            vals = [s[c][k] for c in cats]
            bars = ax.bar(x + (i - (len(runs) - 1) / 2) * width, [np.nan if v is None else v for v in vals], width,
                          label=r.title, color=palette[r.label])
            if len(runs) <= 3:  # the counts behind each rate (0 of 700 is not "no data")
                ax.bar_label(bars, [f"{s[c][num]}/{s[c][den]}" if s[c][den] else "n/a" for c in cats], fontsize=7,
                             padding=2)
    axes[0].set_title("alarm firing rate\n(alarms / TEA steps)", fontsize=10)
    axes[1].set_title("flip rate\n(rethink changed the action / alarms)", fontsize=10)
    for ax in axes:
        ax.set_xticks(x, ["decided\n" + c for c in ACTIONS] + ["all\nTEA steps"], fontsize=8)
        ax.set_ylim(0, 1.08)
        ax.grid(axis="y", alpha=0.3)
        ax.set_axisbelow(True)
    _legend(fig, *axes[0].get_legend_handles_labels())
    return _save(fig, out, "alarm_rates")


def sweep_figures(sweep_dir: Path, out: Path) -> list[Path]:
    """One figure per numeric swept key: SR of every completed job against the key (objective beside it)."""

    recs = [job_record(d) for d in job_dirs(sweep_dir)]
    recs = [r for r in recs if r["status"] == "completed" and r["SR_all"] is not None]
    paths: list[Path] = []
    if len(recs) < 2:
        return paths
    plt = _plt()
    for key in swept_keys(recs):
        try:
            xs = [float(r["overrides"][key]) for r in recs]
        except (KeyError, TypeError, ValueError):
            continue  # categorical: the table shows it
        order = sorted(range(len(xs)), key=lambda i: xs[i])
        fig, ax = plt.subplots(figsize=(6, 4), layout="constrained")
        ax.plot([xs[i] for i in order], [recs[i]["SR_all"] for i in order], "o-", label="SR")
        obj = [recs[i]["objective"] for i in order]
        name = recs[0].get("objective_name") or "objective"
        if name != "SR" and all(v is not None for v in obj):
            ax2 = ax.twinx()
            ax2.plot([xs[i] for i in order], obj, "s--", color="tab:orange", label=name)
            ax2.set_ylabel(f"objective ({name})", fontsize=8)

        ax.set_xlabel(KEY_LABELS.get(key, key))
        ax.set_ylabel("SR")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.set_title(f"sweep {Path(sweep_dir).name}: SR vs {KEY_LABELS.get(key, key)}", fontsize=10)
        paths += _save(fig, out, "sweep_" + key.replace("/", "_").replace(".", "_"))
    return paths


def make_figures(paths: Sequence[Path | str], out: Path | str | None = None) -> list[Path]:
    paths = [Path(p) for p in paths]
    out = Path(out) if out else paths[0] / "figures"
    runs = load_runs(paths)
    written: list[Path] = []
    if runs:
        palette = colours(runs)  # one colour per method across all the figures
        written += group_figure(runs, "scene", out, palette)
        written += group_figure(runs, "ground", out, palette)
        written += alarm_figure(runs, out, palette)
    for p in paths:
        if not (p / "summary.json").is_file() and p.is_dir() and job_dirs(p):
            written += sweep_figures(p, out)
    return written


def main(argv: Sequence[str] | None = None, prog: str = "python -m tea.report.figures") -> int:
    ap = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    ap.add_argument("dirs", nargs="+", type=Path, help="run folders or sweep folders")
    ap.add_argument("--out", type=Path, help="default: <first dir>/figures")
    a = ap.parse_args(argv)

    try:
        written = make_figures(a.dirs, a.out)
    except RunFolderError as e:
        print(e, file=sys.stderr)
        return 2
    if not written:
        print(f"{a.dirs[0]}: no figure to draw (no finished episode with a breakdown)", file=sys.stderr)
        return 2
    for p in written:
        print(p)
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
