"""What a run prints at its end: the paper-style tables of its summary (``tea.eval.results.run_summary``)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from tea.score.protocol import error_list_lines, format_summary, format_table
from tea.sim.report import format_closed_loop


def _f(x) -> str:
    return "-" if x is None else f"{x:.3f}"


def print_summary(summary: dict[str, Any], scored, out: Path) -> None:
    title = f"{summary.get('name')}  [agent: {summary.get('agent')}]"
    if summary.get("stand_in"):
        title += "  (heuristic stand-in models: not a paper result)"
    if summary.get("interrupted"):
        title += "  (INTERRUPTED: partial)"
    print(title)
    if summary.get("mode") == "closed_loop":  # the simulator's metrics only: the A2A verdict does not apply
        if "closed_loop" in summary:
            print(format_closed_loop(summary["closed_loop"]))
        errors = summary.get("errors") or []
        if errors:
            print(f"errors: {len(errors)}")
            for line in error_list_lines(errors):
                print(line)
    else:
        print(format_summary(summary))
        if scored:
            for by in ("subtasks", "scene", "ground"):
                print(format_table(scored, by, method=summary.get("agent")))
    if "traversability" in summary:
        print(format_traversability(summary["traversability"]))
    plan_failed = summary.get("plan_failed_ids") or []
    if plan_failed:
        print(f"plan failed (no usable subtask list; scored as no prediction): {len(plan_failed)}: "
              + ", ".join(plan_failed[:8]))
    discarded = summary.get("speculative_discarded") or 0
    spec = f" (+{discarded} speculative classifications discarded on rotations)" if discarded else ""
    print(f"model calls: {summary.get('model_calls', 0)} over {summary.get('agent_steps', 0)} agent steps{spec}; "
          f"results in {out}")


def selection_line(folder: dict[str, Any], sub: dict[str, Any], scored, path: Path) -> str:
    """The subset's figures beside the folder's (the folder rule: summary.json covers every finished episode)."""
    return (f"this run's selection ({sub.get('selection')}): {sub.get('count', 0)} episodes, SR {_f(sub.get('SR'))} "
            f"NE {_f(sub.get('NE'))} ISR {_f(sub.get('ISR'))} -> {path.name}; the tables above (summary.json) cover "
            f"all {folder.get('count', 0)} finished episodes of the folder")


def format_traversability(r: dict[str, Any]) -> str:
    a = r["alarm"]
    lines = [f"traversability map vs ground truth over {r['steps']} TEA steps:"]
    for part, m in (("overall:", r["overall"]), ("zone:   ", r["zone"])):
        lines.append(f"  {part} acc {_f(m['accuracy'])}  coverage {_f(m['coverage'])}  "
                     f"IoU+ {_f(m['iou_traversable'])}  IoU- {_f(m['iou_non_traversable'])}")
    lines.append(f"  alarm vs GT alarm: precision {_f(a['precision'])}  recall {_f(a['recall'])}  rate {_f(a['rate'])}  "
                 f"GT rate {_f(a['gt_rate'])}  (tp {a['tp']} fp {a['fp']} fn {a['fn']} tn {a['tn']})")
    return "\n".join(lines)


def final_line(summary: dict[str, Any], wall_s: float) -> str:
    """run.log's last line: the final metrics and the wall time."""
    what = "interrupted" if summary.get("interrupted") else "finished"
    extra = ""
    if summary.get("mode") == "closed_loop" and summary.get("SPL") is not None:
        extra = f" SPL {_f(summary.get('SPL'))}"
    return (f"run {what}: {summary.get('count', 0)} episodes scored, {summary.get('missing', 0)} missing: "
            f"SR {_f(summary.get('SR'))} NE {_f(summary.get('NE'))} ISR {_f(summary.get('ISR'))}{extra}; "
            f"{summary.get('agent_steps', 0)} agent steps, {summary.get('model_calls', 0)} model calls; "
            f"wall time {wall_s:.1f} s")
