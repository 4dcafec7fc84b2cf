"""Noise as a statistical quantity: order statistics, fresh noise per candidate, run
statistics and their confidence intervals."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import beta, binom

from clearance.search.criteria import Criterion, candidate_noise_seeds, order_rank
from clearance.search.noise import clopper_pearson, run_statistics
from clearance.search.space import SearchSpace
from tests.search.helpers import cruise_spec


def test_order_rank_against_the_binomial_definition():
    for n in (5, 8, 22, 50):
        for q in (0.5, 0.7, 0.9):
            for c in (0.8, 0.9, 0.95):
                if 1 - q**n < c:
                    with pytest.raises(ValueError, match="too few"):
                        order_rank(n, q, c)
                    continue
                k = order_rank(n, q, c)
                # the k-th largest of n draws is >= the q-quantile iff >= k draws exceed it
                assert binom.sf(k - 1, n, 1 - q) >= c
                assert k == n or binom.sf(k, n, 1 - q) < c
    assert order_rank(8, 0.7, 0.9) == 1
    with pytest.raises(ValueError, match="need at least 29"):
        order_rank(8, 0.9, 0.95)


def test_order_statistic_bounds_the_quantile_at_the_stated_confidence():
    """Brute force: for a known distribution, the k-th largest of n draws lies above the
    q-quantile in at least a fraction c of 20 000 repetitions (binomial tolerance)."""
    rng = np.random.default_rng(0)
    n, q, c = 22, 0.9, 0.9
    k = order_rank(n, q, c)
    x = rng.standard_normal((20000, n))
    kth = -np.sort(-x, axis=1)[:, k - 1]
    from scipy.stats import norm

    cover = np.mean(kth >= norm.ppf(q))
    want = binom.sf(k - 1, n, 1 - q)  # exact coverage of this rank
    assert abs(cover - want) < 4 * np.sqrt(want * (1 - want) / 20000)
    assert want >= c


def test_reduce_keeps_the_kth_worst():
    from clearance.models.aircraft import load_envelope

    sp = SearchSpace(cruise_spec(), load_envelope())
    seeds = tuple(range(22))
    jf = Criterion("J_f", "false_alarm", sp, seeds, quantile=0.9, confidence=0.9)
    assert jf.rank == order_rank(22, 0.9, 0.9) and jf.rank >= 1
    sv = np.random.default_rng(1).random((5, 22))
    v, i = jf.reduce(sv)
    np.testing.assert_array_equal(v, -np.sort(-sv, axis=1)[:, jf.rank - 1])
    np.testing.assert_array_equal(sv[np.arange(5), i], v)
    plain = Criterion("J_f", "false_alarm", sp, seeds)
    np.testing.assert_array_equal(plain.reduce(sv)[0], sv.max(axis=1))


def test_candidate_noise_seeds_are_fresh_per_candidate_and_deterministic():
    X = np.random.default_rng(2).random((1000, 7))
    base = np.arange(8, dtype=np.int64) * 7919
    s1 = candidate_noise_seeds(X, base)
    assert s1.shape == (1000, 8) and s1.dtype == np.int64 and (s1 >= 0).all()
    np.testing.assert_array_equal(s1, candidate_noise_seeds(X.copy(), base))
    assert len(np.unique(s1)) == s1.size  # no two draws share a seed
    X2 = X.copy()
    X2[0, 3] = np.nextafter(X2[0, 3], 2.0)  # one ulp elsewhere is another candidate
    assert not np.any(np.isin(candidate_noise_seeds(X2, base)[0], s1[0]))
    np.testing.assert_array_equal(candidate_noise_seeds(X2, base)[1:], s1[1:])


def test_clopper_pearson_against_the_beta_quantiles_and_coverage():
    assert clopper_pearson(0, 100000)[0] == 0.0
    assert clopper_pearson(0, 100000)[1] == pytest.approx(1 - 0.025 ** (1 / 100000), rel=1e-9)
    lo, hi = clopper_pearson(7, 50)
    assert lo == pytest.approx(beta.ppf(0.025, 7, 44)) and hi == pytest.approx(
        beta.ppf(0.975, 8, 43))
    rng = np.random.default_rng(3)
    p, n = 0.03, 400
    ks = rng.binomial(n, p, 4000)
    cover = np.mean([clopper_pearson(k, n)[0] <= p <= clopper_pearson(k, n)[1] for k in ks])
    assert cover >= 0.95


def test_run_statistics_counts_alarms_and_bound_exceedances():
    sv = np.array([[0.1, 0.2, 0.8], [0.3, np.nan, 0.05]])
    st = run_statistics(sv, bound=0.25, threshold=0.7, sense=+1)
    assert st["runs"] == 5
    assert st["beyond_threshold"]["count"] == 1 and st["beyond_bound"]["count"] == 2
    sd = run_statistics(sv, bound=0.15, threshold=0.2, sense=-1)
    assert sd["beyond_threshold"]["count"] == 2 and sd["beyond_bound"]["count"] == 2
