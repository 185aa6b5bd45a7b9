"""The summary of a configuration run K times (``repeat=K``): the mean over the repeats, the spread between them
and the typical within-run interval, for the totals and every breakdown group. Pure: summaries in, summary out.

Per metric m (SR, NE, ISR, NE_stopped, ISR_stopped, no_stop_rate): ``m`` the mean over the repeats, ``m_sd`` the
standard deviation between them (ddof = 1; None for one repeat), ``m_repeats`` each repeat's value. The within-run
uncertainty is the repeats' mean: ``SR_ci`` the mean of their Wilson bounds, ``NE_se`` the mean of their
standard errors. ``count`` is the episodes of one repeat (the mean when they differ).
"""

from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

METRICS = ("SR", "NE", "ISR", "NE_stopped", "ISR_stopped", "no_stop_rate")


def _mean(xs: Sequence[float]) -> float | None:
    return sum(xs) / len(xs) if xs else None


def _sd(xs: Sequence[float]) -> float | None:
    if len(xs) < 2:
        return None
    m = sum(xs) / len(xs)
    return math.sqrt(sum((x - m) ** 2 for x in xs) / (len(xs) - 1))


def combine(aggs: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """One aggregate (``tea.score.protocol.aggregate``'s keys) over the repeats' aggregates of the same group."""
    out: dict[str, Any] = {"repeats": len(aggs)}
    for m in METRICS:
        vals = [a.get(m) for a in aggs]
        xs = [float(v) for v in vals if isinstance(v, (int, float)) and not isinstance(v, bool)]
        out[m] = _mean(xs)
        out[f"{m}_sd"] = _sd(xs)
        out[f"{m}_repeats"] = vals
    cis = [a.get("SR_ci") for a in aggs if isinstance(a.get("SR_ci"), list) and len(a["SR_ci"]) == 2]
    out["SR_ci"] = [_mean([c[0] for c in cis]), _mean([c[1] for c in cis])] if cis else None
    ses = [float(a["NE_se"]) for a in aggs if isinstance(a.get("NE_se"), (int, float))]
    out["NE_se"] = _mean(ses)
    counts = [int(a.get("count") or 0) for a in aggs]
    out["count"] = counts[0] if len(set(counts)) == 1 else _mean(counts)
    return out


def repeats_summary(summaries: Sequence[Mapping[str, Any]], dirs: Sequence[str], **context: Any) -> dict[str, Any]:
    """The parent folder's summary.json of ``repeat=K``: totals and breakdowns combined over the repeats."""
    first = summaries[0]
    summary: dict[str, Any] = {k: first.get(k) for k in ("name", "agent", "models", "stand_in", "mode", "protocol")}
    summary.update(context)
    summary.update(combine(summaries))
    summary["repeat_dirs"] = list(dirs)
    summary["interrupted"] = any(s.get("interrupted") for s in summaries)
    breakdown: dict[str, dict[str, Any]] = {}
    for by, groups in (first.get("breakdown") or {}).items():
        breakdown[by] = {g: combine([((s.get("breakdown") or {}).get(by) or {}).get(g) or {} for s in summaries])
                         for g in groups}
    summary["breakdown"] = breakdown
    return summary
