"""``tea-report power --sr 0.47 --delta 0.03 [--discordant 0.15] [--n 1560]``: the episodes an SR difference needs.

Prints the episodes needed for 80 % power at alpha 0.05 (two-sided) to detect an SR change from ``--sr`` to
``--sr + --delta``: unpaired (two independent runs, each that many episodes: two proportions, Cohen's h) and paired
(both runs on the same episodes, a McNemar design; ``--discordant`` is the share of episodes the two runs disagree
on: from a pilot pair, ``(b + c) / n`` of ``tea-report compare``; without it, the share two independent runs would
give, an upper bound for related agents). With ``--n``: the minimum detectable difference at that many episodes.
See tea.score.stats and docs/research.md.
"""

from __future__ import annotations

import argparse
from typing import Sequence

from tea.score import stats


def report(sr: float, delta: float, discordant: float | None = None, n: int | None = None,
           power: float = stats.POWER, alpha: float = stats.ALPHA) -> str:
    pd = discordant if discordant is not None else stats.independent_discordance(sr, delta)
    how = "given" if discordant is not None else "if the runs' successes were independent"
    lines = [f"SR {sr:g} -> {sr + delta:g} (delta {delta:+g}), {power:.0%} power, alpha {alpha:g} two-sided:",
             f"  unpaired (two runs on different episodes): {stats.n_unpaired(sr, delta, alpha, power)} episodes per run",
             f"  paired (the same episodes, McNemar; discordant share {pd:.3g}, {how}): "
             f"{stats.n_paired(delta, pd, alpha, power)} episodes"]
    if n:
        mp, mu = stats.mdd_paired(n, pd, alpha, power), stats.mdd_unpaired(n, sr, alpha, power)
        lines.append(f"  at n = {n}: minimum detectable difference {mp:.3f} paired, {mu:.3f} unpaired")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None, prog: str = "python -m tea.report.power") -> int:
    ap = argparse.ArgumentParser(prog=prog, description=__doc__.split("\n\n")[0])
    ap.add_argument("--sr", type=float, required=True, help="the baseline's success rate (0-1)")
    ap.add_argument("--delta", type=float, required=True, help="the SR difference to detect (e.g. 0.03)")
    ap.add_argument("--discordant", type=float, help="share of episodes the two runs disagree on (paired design)")
    ap.add_argument("--n", type=int, help="also print the minimum detectable difference at this many episodes")
    ap.add_argument("--power", type=float, default=stats.POWER)
    ap.add_argument("--alpha", type=float, default=stats.ALPHA)
    a = ap.parse_args(argv)
    if not (0 < a.sr < 1 and 0 < a.sr + a.delta < 1 and a.delta != 0):
        ap.error("--sr and --sr + --delta must lie strictly between 0 and 1, and --delta must not be 0")
    if a.discordant is not None and not a.delta ** 2 < a.discordant <= 1:
        ap.error(f"--discordant must lie in (delta^2, 1]: a share of {a.discordant} cannot give a difference of {a.delta}")
    print(report(a.sr, a.delta, a.discordant, a.n, a.power, a.alpha))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
