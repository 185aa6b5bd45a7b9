"""Closed-loop rows read from run folders (summary.json / closed_loop.json / run.json), and the comparison
table beside the open-loop A2A numbers of the same agents."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterable, Mapping

from tea.core.jsonio import read_json

from .run_files import read_closed_loop
from . import metrics

CLOSED_SUFFIX = "-closed_loop"


def _read(p: Path) -> dict[str, Any]:
    return read_json(p) if p.is_file() else {}


def closed_loop_row(run_dir: Path | str) -> dict[str, Any]:
    """One closed-loop run as a table row: agent, SR, NE, SPL, oracle SR, collisions, early stops, TEA counts.

    Reads ``summary.json["closed_loop"]``; a run without a summary yet is aggregated from its closed_loop.json."""
    run_dir = Path(run_dir)
    summary = _read(run_dir / "summary.json")
    run = _read(run_dir / "run.json")
    agg = summary.get("closed_loop") or metrics.aggregate(read_closed_loop(run_dir))
    if not agg.get("count"):
        raise ValueError(f"{run_dir}: no closed-loop episodes (is it a mode=closed_loop run folder?)")
    tea = agg.get("tea", {})
    return {
        "run": run_dir.name, "name": run.get("name", run_dir.name), "agent": run.get("agent", "?"),
        "stand_in": bool(run.get("stand_in", summary.get("stand_in", False))), "count": agg["count"],
        "SR": agg["SR"], "NE": agg["NE"], "SPL": agg["SPL"], "oracle_SR": agg["oracle_SR"],
        "collisions_per_episode": agg["collisions_per_episode"], "collisions_per_m": agg["collisions_per_m"],
        "contact_s_per_episode": agg["contact_s_per_episode"], "early_stops": agg["early_stops"],
        **{k: tea.get(k, 0) for k in ("alarms", "rethinks_changed", "prevented_collisions", "corrected_early_stops",
                                      "caused_collisions", "overrode_good_stops")},
    }


def open_loop_row(run_dir: Path | str) -> dict[str, Any]:
    run_dir = Path(run_dir)
    s = _read(run_dir / "summary.json")
    if not s:
        raise ValueError(f"{run_dir}: no summary.json")
    return {"name": s.get("name", run_dir.name), "agent": s.get("agent"), "SR": s.get("SR"), "NE": s.get("NE")}


def _f(v, nd=2) -> str:
    return "-" if v is None else f"{v:.{nd}f}"


def closed_vs_open_table(closed_dirs: Iterable[Path | str], open_dirs: Iterable[Path | str] = ()) -> str:
    """Markdown table: per closed-loop run its closed-loop numbers and, when an open-loop run of the same name
    (the closed-loop name without ``-closed_loop``) is given, its A2A SR / NE."""
    opened = {r["name"]: r for r in map(open_loop_row, open_dirs)}
    head = ("| run | agent | A2A SR / NE (m) | CL SR | CL NE (m) | SPL | oracle SR | collisions / ep | collisions / m "
            "| contact s / ep | early stops | alarms | rethinks changed | prevented coll. | corrected stops | caused coll. |")
    lines = [head, "|" + "|".join(["---"] * (head.count("|") - 1)) + "|"]
    for d in closed_dirs:
        r = closed_loop_row(d)
        base = r["name"].removesuffix(CLOSED_SUFFIX)
        o = opened.get(base)
        a2a = f"{_f(o['SR'])} / {_f(o['NE'])}" if o else "-"
        name = r["name"] + (" (stand-in)" if r["stand_in"] else "")
        lines.append(
            f"| {name} | {r['agent']} | {a2a} | {_f(r['SR'])} | {_f(r['NE'])} | {_f(r['SPL'])} | {_f(r['oracle_SR'])} "
            f"| {_f(r['collisions_per_episode'])} | {_f(r['collisions_per_m'], 3)} | {_f(r['contact_s_per_episode'], 1)} "
            f"| {r['early_stops']} "
            f"| {r['alarms']} | {r['rethinks_changed']} | {r['prevented_collisions']} | {r['corrected_early_stops']} "
            f"| {r['caused_collisions']} |"
        )
    return "\n".join(lines)


def format_closed_loop(agg: Mapping[str, Any]) -> str:
    """Console block printed at the end of a closed-loop run."""
    t = agg.get("tea", {})
    lines = [
        f"closed loop over {agg['count']} episodes: SR {_f(agg['SR'], 3)}  NE {_f(agg['NE'], 3)} m  "
        f"SPL {_f(agg['SPL'], 3)}  oracle SR {_f(agg['oracle_SR'], 3)}",
        f"  collisions {agg['collisions']} ({_f(agg['collisions_per_episode'], 2)} / episode, "
        f"{_f(agg['collisions_per_m'], 3)} / m)  contact {_f(agg['contact_s_per_episode'], 2)} s / episode  "
        f"early stops {agg['early_stops']}  ends {agg['ends']}",
    ]
    if t.get("tea_steps"):
        lines.append(
            f"  TEA: {t['alarms']} alarms over {t['tea_steps']} steps, {t['rethinks_changed']} rethinks changed the "
            f"action: {t['prevented_collisions']} prevented a collision, {t['corrected_early_stops']} corrected an "
            f"early stop; {t['caused_collisions']} caused a collision, {t['overrode_good_stops']} overrode a [STOP] already within 2 m")
    return "\n".join(lines)
