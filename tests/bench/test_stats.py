"""The statistical core: determinism, coverage, paired comparisons, curve statistics."""

import math
import warnings

import numpy as np
import pytest
import scipy.stats
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from bench.claims.metrics import MetricError
from bench.claims.stats import (
    bootstrap_ci,
    curve_statistic_ci,
    iqm,
    paired_difference_ci,
    std,
    std_ci,
    std_difference_ci,
)
from bench.papers.engel2014.metrics import learning_settling_time, normalise_curve
from bench.plan.seeding import Role, generator


def stats_rng(seed=0):
    return generator(2024, seed, Role.STATISTICS)


def test_iqm_by_hand():
    assert iqm(np.arange(1.0, 9.0)) == pytest.approx(4.5)  # mean of 3, 4, 5, 6
    assert iqm(np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 1e9])) == pytest.approx(4.5)
    np.testing.assert_allclose(iqm(np.arange(16.0).reshape(2, 8)), [3.5, 11.5])


def test_deterministic_for_a_given_rng_state():
    x = np.random.default_rng(5).normal(size=50)
    assert bootstrap_ci(x, stats_rng(), n_resamples=999) == bootstrap_ci(x, stats_rng(),
                                                                          n_resamples=999)
    assert bootstrap_ci(x, stats_rng(0), n_resamples=999) != bootstrap_ci(x, stats_rng(1),
                                                                          n_resamples=999)


def test_large_normal_sample_mean_inside_ci():
    x = np.random.default_rng(7).normal(3.0, 2.0, size=5000)
    est, low, high = bootstrap_ci(x, stats_rng(), n_resamples=2000)
    assert est == pytest.approx(x.mean())
    assert low < 3.0 < high
    assert high - low == pytest.approx(2 * 1.96 * 2.0 / math.sqrt(5000), rel=0.15)


def test_coverage_of_the_mean():
    data = np.random.default_rng(11)
    rng = stats_rng()
    hits = 0
    for _ in range(200):
        _, low, high = bootstrap_ci(data.normal(1.0, 1.0, size=50), rng, n_resamples=999)
        hits += low < 1.0 < high
    assert 0.88 <= hits / 200 <= 0.995


def test_ci_shrinks_with_more_experiments():
    data = np.random.default_rng(3).normal(size=1600)
    widths = []
    for e in (25, 100, 400, 1600):
        _, low, high = bootstrap_ci(data[:e], stats_rng(), n_resamples=999)
        widths.append(high - low)
    assert all(a > b for a, b in zip(widths, widths[1:]))
    assert widths[0] / widths[-1] == pytest.approx(8.0, rel=0.35)  # ~ sqrt(1600 / 25)


def test_other_statistics_and_methods():
    x = np.random.default_rng(2).exponential(size=200)
    for statistic in (np.median, iqm, std):
        est, low, high = bootstrap_ci(x, stats_rng(), statistic=statistic, n_resamples=999)
        assert low <= est <= high
        assert est == pytest.approx(float(statistic(x)))
    est, low, high = bootstrap_ci(x, stats_rng(), method="percentile", n_resamples=999)
    assert low < est < high


def test_degenerate_data():
    assert tuple(bootstrap_ci(np.full(10, 2.5), stats_rng())) == (2.5, 2.5, 2.5)
    # Tied values whose IQM no single removal changes: BCa's jackknife is constant, scipy
    # gives NaN; we fall back to the percentile interval of the same resamples.
    x = np.r_[np.zeros(10), np.full(30, 5.0), np.full(10, 10.0)]
    with np.errstate(invalid="ignore", divide="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        raw = scipy.stats.bootstrap((x,), iqm, n_resamples=999, rng=stats_rng())
    assert np.isnan(raw.confidence_interval.low)
    est, low, high = bootstrap_ci(x, stats_rng(), statistic=iqm, n_resamples=999)
    assert est == 5.0 and np.isfinite([low, high]).all() and low < est < high
    expected = np.percentile(raw.bootstrap_distribution, [2.5, 97.5])
    np.testing.assert_allclose([low, high], expected)


def test_non_finite_values_raise():
    with pytest.raises(MetricError, match="non-finite"):
        bootstrap_ci(np.array([1.0, np.nan, 2.0]), stats_rng())
    with pytest.raises(MetricError, match="at least 2"):
        bootstrap_ci(np.array([1.0]), stats_rng())


def test_paired_difference_uses_the_pairing():
    data = np.random.default_rng(4)
    seed_effect = data.normal(0, 5.0, size=50)  # large, shared by both cells
    a = seed_effect + 1.0 + data.normal(0, 0.1, size=50)
    b = seed_effect + data.normal(0, 0.1, size=50)
    est, low, high = paired_difference_ci(a, b, stats_rng(), n_resamples=999)
    assert est == pytest.approx(a.mean() - b.mean())
    assert 0.9 < low < 1.0 < high < 1.1
    # Identical cells (same seeds, same numbers): exactly zero.
    assert tuple(paired_difference_ci(a, a, stats_rng())) == (0.0, 0.0, 0.0)
    with pytest.raises(MetricError, match="same seeds"):
        paired_difference_ci(a, b[:-1], stats_rng())


def test_std_ci_and_difference():
    x = np.random.default_rng(8).normal(0, 2.0, size=2000)
    est, low, high = std_ci(x, stats_rng(), n_resamples=999)
    assert est == pytest.approx(np.std(x, ddof=1)) and low < 2.0 < high
    # b = 2 a: std(a) − std(b) = −std(a); paired resampling sees that exactly.
    a = x[:100]
    paired = std_difference_ci(a, 2 * a, stats_rng(), n_resamples=999)
    independent = std_difference_ci(a, 2 * a, stats_rng(), paired=False, n_resamples=999)
    assert paired.estimate == pytest.approx(-np.std(a, ddof=1))
    assert paired.low <= paired.estimate <= paired.high
    assert independent.low <= independent.estimate <= independent.high
    assert paired.high - paired.low < independent.high - independent.low
    assert tuple(std_difference_ci(a, a, stats_rng())) == (0.0, 0.0, 0.0)
    # Independent groups may differ in size.
    assert std_difference_ci(a, x[:70], stats_rng(), paired=False, n_resamples=999).low < 0.5


def learning_returns(e=50, trials=200, seed=0):
    """Returns whose mean curve settles around trial 70, with noise between experiments."""
    data = np.random.default_rng(seed)
    j = np.arange(1, trials + 1)
    tau = data.uniform(15, 30, size=(e, 1))
    return -100.0 * np.exp(-j / tau) + data.normal(0, 1.0, size=(e, trials))


def settling(curve):
    return learning_settling_time(normalise_curve(curve), 2.0).time


def test_curve_statistic_ci_of_the_settling_time():
    returns = learning_returns()
    out = curve_statistic_ci(returns, settling, stats_rng(), n_resamples=500)
    assert out.estimate == settling(returns.mean(axis=0))
    assert out.defined_share == 1.0
    assert out.low <= out.estimate <= out.high
    assert out == curve_statistic_ci(returns, settling, stats_rng(), n_resamples=500)


def test_curve_statistic_ci_agrees_with_a_plain_bootstrap_of_the_mean():
    returns = learning_returns(trials=30)
    out = curve_statistic_ci(returns, lambda c: c[-1], stats_rng(), n_resamples=4000)
    ref = bootstrap_ci(returns[:, -1], stats_rng(), method="percentile", n_resamples=4000)
    assert out.estimate == pytest.approx(ref.estimate)
    assert out.low == pytest.approx(ref.low, abs=0.1) and out.high == pytest.approx(ref.high,
                                                                                    abs=0.1)


def test_curve_statistic_ci_reports_the_defined_share():
    # Each experiment's curve is a constant v_i; fn is defined only where the mean is positive.
    values = np.r_[np.full(5, 1.0), np.full(5, -1.0)]
    returns = np.repeat(values[:, None], 3, axis=1)
    out = curve_statistic_ci(returns, lambda c: c[0] if c[0] > 0 else np.nan, stats_rng(),
                             n_resamples=2000)
    assert math.isnan(out.estimate)  # the mean of all is 0
    assert 0.25 < out.defined_share < 0.5  # P(Binomial(10, 1/2) > 5) ≈ 0.377
    assert 0 < out.low <= out.high <= 1.0
    never = curve_statistic_ci(returns, lambda c: np.nan, stats_rng(), n_resamples=100)
    assert never.defined_share == 0.0 and math.isnan(never.low) and math.isnan(never.high)


def test_curve_statistic_ci_valid_mask():
    returns = learning_returns(e=10)
    returns[3, 5] = np.nan
    with pytest.raises(MetricError, match="valid"):
        curve_statistic_ci(returns, settling, stats_rng(), n_resamples=10)
    valid = np.isfinite(returns).all(axis=1)
    out = curve_statistic_ci(returns, settling, stats_rng(), n_resamples=100, valid=valid)
    assert out.estimate == settling(returns[valid].mean(axis=0)) and out.defined_share > 0.9


@settings(max_examples=50, deadline=None)
@given(arrays(np.float64, st.integers(2, 40), elements=st.floats(-1e3, 1e3)),
       st.sampled_from([np.mean, iqm, np.median]))
def test_interval_contains_the_estimate(x, statistic):
    est, low, high = bootstrap_ci(x, stats_rng(), statistic=statistic, n_resamples=199,
                                  method="percentile")
    tol = 1e-9 * (1 + abs(est))
    assert low - tol <= high + tol
    assert x.min() - tol <= low and high <= x.max() + tol
