"""tea.score.stats: intervals, paired comparisons, Holm and power against independent computations, and an A/A
calibration of the paired SR interval."""

import math

import numpy as np
import pytest
from scipy import stats as sps
from statsmodels.stats.contingency_tables import mcnemar
from statsmodels.stats.proportion import proportion_confint

from tea.score import stats as S


@pytest.mark.parametrize("alpha", [0.05, 0.1, 0.01])
def test_wilson_equals_statsmodels_bit_for_bit(alpha):
    # summary.json's SR_ci must not move when the closed form replaced statsmodels' call
    for n in [*range(1, 120), 780, 1559, 1560]:
        lo, hi = proportion_confint(np.arange(n + 1), n, alpha=alpha, method="wilson")  # every k at once
        assert [S.wilson(k, n, alpha) for k in range(n + 1)] == list(zip(lo.tolist(), hi.tolist())), n


def test_wilson_and_mean_se():
    assert S.wilson(7, 12) == pytest.approx(proportion_confint(7, 12, method="wilson"))
    lo, hi = S.wilson(12, 12)
    assert hi == pytest.approx(1.0) and 0.7 < lo < 0.8  # not the degenerate [1, 1] of the normal interval
    assert S.wilson(0, 0) is None
    m, se = S.mean_se([1.0, 2.0, 4.0])
    assert m == pytest.approx(7 / 3) and se == pytest.approx(np.std([1, 2, 4], ddof=1) / math.sqrt(3))
    assert S.mean_se([3.0]) == (3.0, None) and S.mean_se([]) == (None, None)


def test_describe_shows_the_no_stop_quirks():
    # a no-stop episode gets NE = 0 and nearly all subtasks from the published scorer: the stopped-only fields
    # must not reward it
    d = S.describe([1, 0, 0], [0.5, 4.0, 0.0], [(2, 2), (1, 3), (2, 3)], ["valid_stop", "deviation", "no_stop"])
    assert d["stopped"] == 2 and d["no_stop_rate"] == pytest.approx(1 / 3)
    assert d["NE_stopped"] == pytest.approx(2.25) and d["ISR_stopped"] == pytest.approx(3 / 5)
    assert d["SR_ci"] == pytest.approx(list(proportion_confint(1, 3, method="wilson")))
    empty = S.describe([], [], [], [])
    assert empty["SR_ci"] is None and empty["no_stop_rate"] is None and empty["NE_stopped"] is None


def test_pair_counts_discordant_episodes_on_the_intersection():
    base = {"a": (1, 0.5), "b": (0, 3.0), "c": (1, 1.0), "d": (0, 2.0), "only_base": (1, 0.0)}
    run = {"a": (1, 0.4), "b": (1, 1.0), "c": (0, 5.0), "d": (1, 0.5), "only_run": (0, 9.0)}
    p = S.pair(base, run)
    assert (p.n, p.dropped_base, p.dropped_run) == (4, 1, 1)
    assert (p.b, p.c) == (2, 1)
    assert p.sr_diff == pytest.approx(0.25) and p.ne_diff == pytest.approx((-0.1 - 2.0 + 4.0 - 1.5) / 4)
    assert p.p_mcnemar == pytest.approx(mcnemar([[1, 2], [1, 0]], exact=True).pvalue)
    with pytest.raises(S.NoCommonEpisodes, match="no common episode"):
        S.pair({"x": (1, 0.0)}, {"y": (1, 0.0)})


def test_paired_bootstrap_matches_scipy_and_is_seeded():
    rng = np.random.default_rng(7)
    d = rng.integers(-1, 2, size=200).astype(float)
    ours = S.paired_bootstrap(d[None, :], n_boot=10_000, seed=1)[0]
    ref = sps.bootstrap((d,), np.mean, n_resamples=10_000, method="percentile", random_state=3).confidence_interval
    assert ours == pytest.approx([ref.low, ref.high], abs=0.015)  # Monte Carlo error of two independent resamplings
    assert np.array_equal(ours, S.paired_bootstrap(d[None, :], n_boot=10_000, seed=1)[0])


def test_holm_matches_its_definition():
    p = [0.01, 0.04, 0.03, 0.5]
    order = np.argsort(p)
    m = len(p)
    expect = np.empty(m)
    running = 0.0
    for rank, i in enumerate(order):  # Holm's step-down: max over the ranks so far of (m - rank) p
        running = max(running, min(1.0, (m - rank) * p[i]))
        expect[i] = running
    assert S.holm(p) == pytest.approx(list(expect))
    assert S.holm([]) == []


def test_power_figures_of_the_issue():
    # A2A's 1,560 episodes: an unpaired comparison cannot detect less than ~5 points; paired, with 15 % of the
    # episodes discordant, ~2.7 points
    assert S.mdd_unpaired(1560, 0.47) == pytest.approx(0.050, abs=0.002)
    assert S.mdd_paired(1560, 0.15) == pytest.approx(0.027, abs=0.002)
    n_u, n_p = S.n_unpaired(0.47, 0.03), S.n_paired(0.03, 0.15)
    assert 4000 < n_u < 4700 and 1200 < n_p < 1400
    # Connor's McNemar sample size (null variance in z_alpha): close to the normal approximation used here
    za, zb = sps.norm.ppf(0.975), sps.norm.ppf(0.8)
    connor = (za * math.sqrt(0.15) + zb * math.sqrt(0.15 - 0.03 ** 2)) ** 2 / 0.03 ** 2
    assert n_p == pytest.approx(connor, rel=0.02)
    with pytest.raises(ValueError):
        S.n_paired(0.3, 0.05)


def test_a_a_calibration_of_the_paired_interval(tea_run_dir):
    """A/A: two runs of one stochastic configuration on the same episodes. Each episode's success probability
    comes from a real run's outcomes (a success 0.8, a failure 0.25, each shifted by a random episode difficulty),
    tiled to 150 episodes; both runs draw their
    outcomes independently. The paired bootstrap interval of the SR difference must cover 0 in 93-97 % of 1,000
    trials, and the exact McNemar test reject at most ~5 % of them (seeded: the same figures every time)."""
    from tea.eval.results import episode_outcomes

    real = np.array([sr for sr, _ in episode_outcomes(tea_run_dir).values()], dtype=float)
    rng = np.random.default_rng(2026)
    # heterogeneous episodes: easy and hard ones, as in any split
    p = np.clip(np.resize(np.where(real > 0, 0.8, 0.25), 150) + rng.uniform(-0.2, 0.6, 150), 0.02, 0.98)
    covered = rejected = 0
    trials = 1000
    for t in range(trials):
        a = (rng.random(p.size) < p).astype(float)
        b = (rng.random(p.size) < p).astype(float)
        lo, hi = S.paired_bootstrap((b - a)[None, :], n_boot=1000, seed=t)[0]
        covered += lo <= 0 <= hi
        rejected += S.mcnemar_exact(int(np.sum((b > 0) & (a == 0))), int(np.sum((a > 0) & (b == 0)))) < 0.05
    assert 0.93 <= covered / trials <= 0.97
    assert rejected / trials <= 0.06
