"""Uncertainty of the A2A metrics, paired comparisons of two runs and power, as pure functions of episode outcomes.

One run: SR's Wilson 95 % interval, NE's standard error, NE and ISR over the episodes that stopped and the no-stop
rate (the published scorer gives a no-stop episode NE = 0 and all its subtasks but one, so the plain means reward
never stopping: these fields show it). Two runs on their common episodes (paired by id): SR / NE differences with
seeded paired-bootstrap 95 % intervals, the exact McNemar p, Holm across a table's rows, the minimum detectable SR
difference at 80 % power. Power: episodes needed unpaired (Cohen's h) and paired (McNemar design: mean delta,
variance p_disc - delta^2). scipy and statsmodels are imported where used: ``import tea.score.protocol`` stays fast.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any, Mapping, Sequence

import numpy as np

ALPHA = 0.05
POWER = 0.80
N_BOOT = 10_000
SEED = 0
NO_STOP = "no_stop"


class NoCommonEpisodes(ValueError):
    """Two runs share no episode id: nothing to pair."""


# --------------------------------------------------------------------------- one run


def wilson(successes: int, n: int, alpha: float = ALPHA) -> tuple[float, float] | None:
    """The Wilson score interval of a proportion k/n, clipped to [0, 1]; None for n = 0:
    (q + z^2/2n) / (1 + z^2/n) -/+ z sqrt(q(1-q)/n + z^2/4n^2) / (1 + z^2/n), q = k/n, z = the normal 1 - alpha/2
    quantile. Written out (in statsmodels' order of operations, so the bits are the same) because importing
    ``statsmodels.stats.proportion`` costs about 1.2 s of CPU at every run's end; ``scipy.special`` costs 0.2 s."""
    if n <= 0:
        return None
    from scipy.special import ndtri

    z = float(-ndtri(alpha / 2))
    z2, q = z**2, int(successes) / int(n)
    denom = 1 + z2 / n
    center = (q + z2 / (2 * n)) / denom
    dist = z * math.sqrt(q * (1.0 - q) / n + z2 / (4.0 * n**2)) / denom
    return min(max(center - dist, 0.0), 1.0), min(max(center + dist, 0.0), 1.0)


def mean_se(values: Sequence[float]) -> tuple[float | None, float | None]:
    """(mean, standard error with ddof=1); the SE is None below two values."""
    x = np.asarray(values, dtype=float)
    if x.size == 0:
        return None, None
    return float(x.mean()), (float(x.std(ddof=1) / math.sqrt(x.size)) if x.size > 1 else None)


def describe(sr: Sequence[int], ne: Sequence[float], isr: Sequence[tuple[int, int]], types: Sequence[str]) -> dict[str, Any]:
    """The interval fields of one set of episodes (added to ``tea.score.protocol.aggregate``'s dict):
    ``SR_ci`` [lo, hi] (Wilson 95 %), ``NE_se``, ``stopped`` (episodes that stopped), ``no_stop_rate``,
    ``NE_stopped`` and ``ISR_stopped`` (over the episodes that stopped), ``NE_stopped_se``."""
    n = len(sr)
    ci = wilson(sum(int(s) for s in sr), n)
    _, se = mean_se(ne)
    stopped = [i for i, t in enumerate(types) if t != NO_STOP]
    ne_s, ne_s_se = mean_se([ne[i] for i in stopped])
    done = sum(isr[i][0] for i in stopped)
    total = sum(isr[i][1] for i in stopped)
    return {
        "SR_ci": list(ci) if ci else None,
        "NE_se": se,
        "stopped": len(stopped),
        "no_stop_rate": (n - len(stopped)) / n if n else None,
        "NE_stopped": ne_s,
        "NE_stopped_se": ne_s_se,
        "ISR_stopped": done / total if total else None,
    }


# --------------------------------------------------------------------------- two runs


@dataclass
class Paired:
    """One run against a baseline on their common episodes. ``b``: episodes the run solves and the baseline does
    not; ``c``: the other way round. Differences are run - baseline."""

    n: int
    dropped_base: int  # the baseline's episodes the run lacks
    dropped_run: int  # the run's episodes the baseline lacks
    sr_base: float
    sr_run: float
    sr_diff: float
    sr_ci: tuple[float, float]
    b: int
    c: int
    p_mcnemar: float
    ne_base: float
    ne_run: float
    ne_diff: float
    ne_ci: tuple[float, float]
    mdd: float | None  # the smallest SR difference this comparison detects with 80 % power
    p_holm: float | None = None  # set by ``holm`` across the rows of a table

    def to_json(self) -> dict[str, Any]:
        return asdict(self)


def paired_bootstrap(diffs: np.ndarray, n_boot: int = N_BOOT, seed: int = SEED, alpha: float = ALPHA,
                     ) -> np.ndarray:
    """Percentile intervals of the mean of paired differences: ``diffs`` (k, n), one row per metric, resampled
    with the same episode indices; returns (k, 2). Vectorised over blocks of resamples (bounded memory)."""
    diffs = np.atleast_2d(np.asarray(diffs, dtype=float))
    n = diffs.shape[1]
    rng = np.random.default_rng(seed)
    chunk = max(1, min(n_boot, 2_000_000 // max(n, 1)))  # bounded memory at A2A's 1,560 episodes
    means = np.empty((diffs.shape[0], n_boot))
    for start in range(0, n_boot, chunk):
        idx = rng.integers(0, n, size=(min(chunk, n_boot - start), n))
        means[:, start:start + len(idx)] = diffs[:, idx].mean(axis=2)
    return np.quantile(means, [alpha / 2, 1 - alpha / 2], axis=1).T


def mcnemar_exact(b: int, c: int) -> float:
    """Exact two-sided McNemar p: a binomial test of b among the b + c discordant episodes at p = 1/2."""
    if b + c == 0:
        return 1.0
    from scipy.stats import binomtest

    return float(binomtest(int(b), int(b + c), 0.5).pvalue)


def holm(pvalues: Sequence[float]) -> list[float]:
    """Holm-adjusted p-values (statsmodels' multipletests), in the given order."""
    if not pvalues:
        return []
    from statsmodels.stats.multitest import multipletests

    return [float(p) for p in multipletests(list(pvalues), alpha=ALPHA, method="holm")[1]]


def pair(base: Mapping[str, tuple[int, float]], run: Mapping[str, tuple[int, float]], n_boot: int = N_BOOT,
         seed: int = SEED) -> Paired:
    """Compare ``run`` with ``base`` (episode id -> (SR, NE)) on their common episodes; raises NoCommonEpisodes."""
    common = sorted(set(base) & set(run))
    if not common:
        raise NoCommonEpisodes(f"no common episode ({len(base)} and {len(run)} episodes, none shared)")
    a = np.array([base[e] for e in common], dtype=float)
    r = np.array([run[e] for e in common], dtype=float)
    sr_a, sr_r = a[:, 0] > 0, r[:, 0] > 0
    b = int(np.sum(sr_r & ~sr_a))
    c = int(np.sum(sr_a & ~sr_r))
    ci = paired_bootstrap(np.stack([r[:, 0] - a[:, 0], r[:, 1] - a[:, 1]]), n_boot, seed)
    n = len(common)
    return Paired(
        n=n, dropped_base=len(base) - n, dropped_run=len(run) - n,
        sr_base=float(a[:, 0].mean()), sr_run=float(r[:, 0].mean()), sr_diff=float((r[:, 0] - a[:, 0]).mean()),
        sr_ci=(float(ci[0, 0]), float(ci[0, 1])), b=b, c=c, p_mcnemar=mcnemar_exact(b, c),
        ne_base=float(a[:, 1].mean()), ne_run=float(r[:, 1].mean()), ne_diff=float((r[:, 1] - a[:, 1]).mean()),
        ne_ci=(float(ci[1, 0]), float(ci[1, 1])), mdd=mdd_paired(n, (b + c) / n),
    )


def compare(base: Mapping[str, tuple[int, float]], runs: Sequence[Mapping[str, tuple[int, float]]],
            n_boot: int = N_BOOT, seed: int = SEED) -> list[Paired]:
    """Every run against the baseline, with Holm-adjusted McNemar p-values across them."""
    rows = [pair(base, r, n_boot, seed) for r in runs]
    for row, p in zip(rows, holm([r.p_mcnemar for r in rows])):
        row.p_holm = p
    return rows


# --------------------------------------------------------------------------- power


def n_unpaired(sr: float, delta: float, alpha: float = ALPHA, power: float = POWER) -> int:
    """Episodes per run to detect SR ``sr`` vs ``sr + delta`` with two independent runs (Cohen's h, normal test)."""
    from statsmodels.stats.power import NormalIndPower
    from statsmodels.stats.proportion import proportion_effectsize

    h = abs(float(proportion_effectsize(sr + delta, sr)))
    return math.ceil(NormalIndPower().solve_power(effect_size=h, alpha=alpha, power=power, ratio=1.0))


def independent_discordance(sr: float, delta: float) -> float:
    """The discordant proportion of two runs whose successes are independent (p1 (1-p2) + p2 (1-p1)): paired runs
    of one agent family agree more often, so this is a cautious default."""
    p2 = sr + delta
    return sr * (1 - p2) + p2 * (1 - sr)


def n_paired(delta: float, discordant: float, alpha: float = ALPHA, power: float = POWER) -> int:
    """Episodes to detect an SR difference ``delta`` on the same episodes, with ``discordant`` the share of episodes
    the two runs disagree on: the per-episode difference has mean delta and variance discordant - delta^2."""
    from statsmodels.stats.power import NormalIndPower

    var = discordant - delta ** 2
    if var <= 0:
        raise ValueError(f"a discordant proportion of {discordant} cannot give an SR difference of {delta}")
    d = abs(delta) / math.sqrt(var)
    return math.ceil(NormalIndPower().solve_power(effect_size=d, nobs1=None, alpha=alpha, power=power, ratio=0.0))


def mdd_paired(n: int, discordant: float, alpha: float = ALPHA, power: float = POWER) -> float | None:
    """The smallest SR difference ``n`` paired episodes detect with ``power``, at the observed discordant
    proportion (None when no episode is discordant: nothing to scale by)."""
    if n < 2 or discordant <= 0:
        return None
    from statsmodels.stats.power import NormalIndPower

    d = float(NormalIndPower().solve_power(effect_size=None, nobs1=n, alpha=alpha, power=power, ratio=0.0))
    return min(discordant, d * math.sqrt(discordant) / math.sqrt(1 + d * d))  # d = delta / sqrt(pd - delta^2)


def mdd_unpaired(n: int, sr: float, alpha: float = ALPHA, power: float = POWER) -> float | None:
    """The smallest SR increase over ``sr`` two independent runs of ``n`` episodes each detect with ``power``."""
    if n < 2:
        return None
    from statsmodels.stats.power import NormalIndPower

    h = float(NormalIndPower().solve_power(effect_size=None, nobs1=n, alpha=alpha, power=power, ratio=1.0))
    phi = 2 * math.asin(math.sqrt(sr)) + h  # Cohen's h = 2 asin sqrt(p2) - 2 asin sqrt(p1)
    return min(1.0, math.sin(min(phi, math.pi) / 2) ** 2) - sr
