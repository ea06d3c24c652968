"""Claims N1-N3 of the reward-shaping navigation paper on the full shaping grid under both base
seeds of its claims file (thresholds are ours, see bench/papers/shaping/claims.toml): each claim
as recorded, and whether it reproduces (see claim_params); plus the metrics they use."""

import numpy as np
import pytest
from claim_params import check_claim, claim_params

from bench.claims import engine as claims
from bench.claims.metrics import MetricError
from bench.papers.shaping import metrics as nav_metrics

PAPER = "shaping"
CLAIMS = claims.load_claims(PAPER).claims


@pytest.mark.parametrize("claim_id, what", claim_params(PAPER))
def test_claim(paper_check, claim_id, what):
    check_claim(paper_check(PAPER), claim_id, what)


# ---------------------------------------------------------------- the metrics behind them

def test_rate_curve_is_a_moving_window_per_1000_steps():
    counts = np.array([[2.0, 4.0, 6.0, 8.0]])  # goals per 1000-step block
    assert np.array_equal(nav_metrics.rate_curve(counts, 1000, 1000), counts)
    assert np.allclose(nav_metrics.rate_curve(counts, 1000, 2000), [[2.0, 3.0, 5.0, 7.0]])
    assert np.allclose(nav_metrics.rate_curve(counts, 500, 1000), [[4.0, 6.0, 10.0, 14.0]])
    with pytest.raises(MetricError, match="whole number"):
        nav_metrics.rate_curve(counts, 1000, 1500)


def test_final_rate_and_steps_per_goal():
    counts = np.tile(np.r_[np.zeros(18), [5.0, 7.0]], (2, 1))
    counts[1] = 0.0
    assert np.allclose(nav_metrics.final_rate(counts, 1000), [6.0, 0.0])
    spg = nav_metrics.steps_per_goal(counts, 1000)
    assert spg[0] == pytest.approx(2000 / 12) and np.isnan(spg[1])
    assert nav_metrics.final_blocks(200) == 20 and nav_metrics.final_blocks(3) == 1


def test_time_to_80_percent_of_the_final_value_and_censoring():
    curve = np.r_[np.linspace(0.5, 10.0, 20), np.full(80, 10.0)]
    r = nav_metrics.time_to_fraction(curve, 1000)
    first = int(np.flatnonzero(curve >= 8.0)[0]) + 1
    assert r.steps == first * 1000 and r.final == 10.0 and not r.censored
    flat = np.full(100, 0.4)  # never rose: censored at the whole training
    r = nav_metrics.time_to_fraction(flat, 1000)
    assert r.censored and r.steps == 100_000
    low = np.r_[np.full(50, 3.0), np.full(50, 4.0)]  # final < 2 x initial: no learning seen
    assert nav_metrics.time_to_fraction(low, 1000).censored


def test_r_bar_trend_and_mismatch():
    flat = np.r_[np.linspace(0.0, 1.0, 180), np.full(20, 1.0)]
    assert nav_metrics.relative_trend(flat) == pytest.approx(0.0, abs=1e-12)
    rising = np.linspace(0.5, 1.5, 200)  # +1 over 200 blocks: +0.1 (of ~1.45) over the last 20
    assert nav_metrics.relative_trend(rising) == pytest.approx(20 * (1 / 199) / rising[-20:].mean())
    assert nav_metrics.relative_change(rising) == pytest.approx((1.5 - rising[-21]) / 1.5)
    est, act = np.full(100, 1.05), np.full(100, 1.0)
    assert nav_metrics.relative_mismatch(est, act) == pytest.approx(0.05)


def test_claims_file_names_only_known_kinds_metrics_and_says_thresholds_are_ours():
    cf = claims.load_claims(PAPER)
    for c in CLAIMS:
        assert c.kind in cf.kinds and c.metric in cf.module.metrics
        assert c.reason.startswith("ours")
