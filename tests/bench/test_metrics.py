"""Metrics of Engel et al. (bench/papers/engel2014/metrics.py) and the generic step-response
metrics (bench/claims/metrics.py): hand-computed cases, the step_info cross-check, properties."""

import math

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from bench.claims.metrics import (
    MetricError,
    normalised_response,
    steady_state_error,
    step_response_metrics,
)
from bench.papers.engel2014.metrics import (
    cumulative_reward_parts,
    final_value,
    learning_curve,
    learning_rise_time,
    learning_settling_time,
    normalise_curve,
    steady_state_summary,
    trial_returns,
)
from bench.types import ArraySpec, wrap_angle
from rewards.arm import Quadratic, SetPointConfig

PI = math.pi
finite = st.floats(-1e3, 1e3, allow_nan=False)


# --- returns and the learning curve --------------------------------------------------------

def test_trial_returns_by_hand():
    r = np.array([[[1.0, 2.0, 3.0], [-1.0, 0.0, 1.0]]])  # (E=1, T=2, S=3)
    out = trial_returns(r, gamma=0.5)
    np.testing.assert_allclose(out.undiscounted, [[6.0, 0.0]])
    np.testing.assert_allclose(out.discounted, [[1 + 1 + 0.75, -1 + 0 + 0.25]])


def test_learning_curve_mean_and_valid_mask():
    returns = np.array([[1.0, 2.0], [3.0, 4.0], [np.nan, 0.0]])
    with pytest.raises(MetricError, match="1 of 3 experiments"):
        learning_curve(returns)
    np.testing.assert_allclose(learning_curve(returns, valid=[True, True, False]), [2.0, 3.0])
    with pytest.raises(MetricError, match="no experiment"):
        learning_curve(returns, valid=[False, False, False])
    with pytest.raises(MetricError, match="valid has shape"):
        learning_curve(returns, valid=[True, False])


def test_normalise_curve():
    np.testing.assert_allclose(normalise_curve(np.array([-10.0, -5.0, 0.0, -2.5])),
                               [0.0, 0.5, 1.0, 0.75])
    with pytest.raises(MetricError, match="flat"):
        normalise_curve(np.full(5, -3.0))
    with pytest.raises(MetricError):
        normalise_curve(np.array([0.0, np.nan]))


@given(arrays(np.float64, st.integers(2, 60), elements=finite))
def test_normalised_curve_in_unit_interval(curve):
    if np.ptp(curve) == 0:
        return
    norm = normalise_curve(curve)
    assert norm.min() == 0.0 and norm.max() == 1.0
    assert np.all((norm >= 0) & (norm <= 1))


def test_final_value():
    curve = np.arange(1.0, 101.0)
    assert final_value(curve, c=25) == pytest.approx(np.mean(np.arange(76.0, 101.0)))
    assert final_value(curve, c=1) == 100.0
    with pytest.raises(MetricError):
        final_value(curve, c=101)


def ramp(trials=200, rise=50):
    """R̄_j = min(j/rise, 1), j = 1 … trials."""
    return np.minimum(np.arange(1, trials + 1) / rise, 1.0)


def test_settling_time_of_a_ramp():
    # R̄_f = 1; outside the band while j/50 <= 0.95, i.e. up to j = 47.
    out = learning_settling_time(ramp(), trial_duration=2.0)
    assert out == (94.0, 47, True)
    # The same through min-max normalisation of negative returns: (j/50 − 0.02)/0.98 <= 0.95
    # up to j = 47 as well.
    raw = -100.0 * (1.0 - ramp())
    assert learning_settling_time(normalise_curve(raw), 2.0).trial == 47


def test_settling_time_counts_a_late_excursion():
    curve = ramp()
    curve[119] = 0.9  # trial 120 leaves the band
    assert learning_settling_time(curve, 2.0) == (240.0, 120, True)
    curve[119] = 0.951  # |R̄_f − R̄_j| = 0.049 < ε R̄_f: inside
    assert learning_settling_time(curve, 2.0).trial == 47


def test_not_settled_is_a_result():
    curve = ramp()
    curve[-1] = 0.5  # R̄_f = 0.98, the last trial is outside the band
    out = learning_settling_time(curve, 2.0)
    assert not out.settled and out.trial == 200 and math.isnan(out.time)


def test_settled_from_the_start():
    assert learning_settling_time(np.ones(30), 2.0) == (0.0, 0, True)


def test_rise_time_of_a_ramp():
    # R̄_1 = 0.02, R̄_f = 1: progress (j/50 − 0.02)/0.98 reaches 0.1 at j = 6, 0.9 at j = 46.
    out = learning_rise_time(ramp(), trial_duration=2.0)
    assert (out.trial10, out.trial90) == (6, 46)
    assert (out.tau10, out.tau90, out.rise) == (12.0, 92.0, 80.0)
    assert out.defined
    # Invariant under the normalisation.
    raw = -100.0 * (1.0 - ramp())
    assert learning_rise_time(normalise_curve(raw), 2.0) == out


def test_rise_time_undefined():
    curve = np.zeros(100)
    curve[10] = 1.0  # R̄_f = R̄_1 = 0
    out = learning_rise_time(curve, 2.0)
    assert not out.defined and math.isnan(out.rise) and math.isnan(out.tau10)
    # A level above 100 % is never reached: τ_p NaN, trial 0.
    out = learning_rise_time(ramp(), 2.0, levels=(10.0, 150.0))
    assert out.tau10 == 12.0 and out.trial90 == 0 and math.isnan(out.rise) and not out.defined


@settings(max_examples=200)
@given(arrays(np.float64, st.integers(25, 80), elements=st.floats(0, 1)))
def test_learning_times_properties(curve):
    settle = learning_settling_time(curve, 2.0)
    assert 0 <= settle.trial <= curve.size
    assert settle.settled == (settle.trial < curve.size)
    if settle.settled:
        assert settle.time == 2.0 * settle.trial
    rise = learning_rise_time(curve, 2.0)
    if rise.defined:
        assert rise.rise >= 0 and 1 <= rise.trial10 <= rise.trial90 <= curve.size


# --- cumulative rewards --------------------------------------------------------------------

def test_cumulative_reward_parts_by_hand():
    out = cumulative_reward_parts({"phi": np.array([[-1.0, -1.0, -1.0]]),
                                   "omega": np.array([[0.0, -2.0, 0.0]])}, gamma=0.5)
    np.testing.assert_allclose(out.discounted["phi"], [[-1.0, -1.5, -1.75]])
    np.testing.assert_allclose(out.undiscounted["phi"], [[-1.0, -2.0, -3.0]])
    np.testing.assert_allclose(out.discounted["omega"], [[0.0, -1.0, -1.0]])


def test_cumulative_parts_match_eq_8_and_the_return():
    rng = np.random.default_rng(1)
    spec = ArraySpec(("phi", "omega"), ("rad", "rad/s"), (-PI, -np.inf), (PI, np.inf),
                     (True, False))
    act = ArraySpec(("u",), ("V",), (-10.0,), (10.0,))
    reward = Quadratic(SetPointConfig(), spec, act)
    e, s, gamma = 3, 100, 0.97
    x = np.stack([wrap_angle(rng.uniform(-4, 4, (e, s + 1))), rng.normal(0, 5, (e, s + 1))], -1)
    u = rng.uniform(-10, 10, (e, s, 1))
    parts = [reward.components(x[:, i], u[:, i], x[:, i + 1]) for i in range(s)]
    components = {k: np.stack([p[k] for p in parts], axis=1) for k in parts[0]}
    rewards = np.stack([reward(x[:, i], u[:, i], x[:, i + 1]) for i in range(s)], axis=1)
    out = cumulative_reward_parts(components, gamma)
    # Eq. (8) written out: −Σ γ^i q_φ (φ^d − φ_{i+1})², with the angle difference wrapped.
    k = np.arange(s)
    r_phi = np.cumsum(-gamma ** k * 5.0 * wrap_angle(PI / 2 - x[:, 1:, 0]) ** 2, axis=1)
    np.testing.assert_allclose(out.discounted["phi"], r_phi)
    total = sum(out.discounted.values())
    returns = trial_returns(rewards[:, None, :], gamma)
    np.testing.assert_allclose(total[:, -1], returns.discounted[:, 0])
    np.testing.assert_allclose(sum(out.undiscounted.values())[:, -1], returns.undiscounted[:, 0])


# --- steady-state error -------------------------------------------------------------------

def test_steady_state_error_last_samples_only():
    phi = np.full((2, 101), PI)  # first 76 samples far away
    phi[0, -25:] = PI / 2 + 0.2
    phi[1, -25:] = PI / 2 - np.linspace(0, 0.48, 25)  # mean 0.24
    np.testing.assert_allclose(steady_state_error(phi, PI / 2), [0.2, 0.24])
    np.testing.assert_allclose(steady_state_error(phi, PI / 2, last=26), [
        (0.2 * 25 + PI / 2) / 26, (0.24 * 25 + PI / 2) / 26])


def test_steady_state_error_across_the_seam():
    # Near the ±π seam: −π + 0.1 is 0.1 rad from π, not 2π − 0.1.
    phi = np.array([[0.0, -PI + 0.1, PI - 0.1, -PI + 0.1, PI - 0.1]])
    np.testing.assert_allclose(steady_state_error(phi, PI, last=4), [0.1])
    np.testing.assert_allclose(steady_state_error(phi, -PI + 0.05, last=2), [0.1])


def test_steady_state_summary():
    errors = np.array([0.1, 0.2, 1.5, 0.05, np.nan])
    with pytest.raises(MetricError):
        steady_state_summary(errors)
    out = steady_state_summary(errors, valid=np.isfinite(errors))
    assert out.mean == pytest.approx(1.85 / 4)
    assert out.median == pytest.approx(0.15)
    assert out.share_stuck == 0.25 and out.n == 4


@given(arrays(np.float64, (3, 30), elements=st.floats(-PI, PI)), st.floats(-PI, PI))
def test_steady_state_error_is_an_angle(phi, target):
    err = steady_state_error(phi, target)
    assert np.all((err >= 0) & (err <= PI + 1e-12))


# --- step response --------------------------------------------------------------------------

DT = 0.02
T = DT * np.arange(101)


def to_phi(y):
    """The arm's wrapped angle path for a normalised response y: π → π/2."""
    return wrap_angle(PI + np.atleast_2d(y) * (PI / 2 - PI))


def test_normalised_response_unwraps_the_seam():
    # The arm swings the wrong way first, across ±π (φ = π + 0.3 wraps to −π + 0.3).
    y = np.array([0.0, -0.1, -0.19, -0.1, 0.3, 0.9, 1.0])
    phi = to_phi(y)
    assert phi[0, 2] < 0  # wrapped
    np.testing.assert_allclose(normalised_response(phi, PI, PI / 2), [y], atol=1e-12)
    # A start given on another branch (−π) is the same start.
    np.testing.assert_allclose(normalised_response(phi, -PI, PI / 2 - 2 * PI), [y], atol=1e-12)


def second_order(zeta, wn):
    return control.step_response(control.tf([wn**2], [1, 2 * zeta * wn, wn**2]), T).outputs


ODD = {
    "non-minimum phase": control.step_response(control.tf([-1 / 8, 1], [1 / 64, 1 / 4, 1]),
                                               T).outputs,
    "first order": 1 - np.exp(-T / 0.3),
    "staircase": np.minimum(np.floor(T / 0.2) * 0.25, 1.0),
    "jumps at once": np.r_[0.0, np.ones(100)],
    "noisy": 1 - np.exp(-T / 0.2) + 0.015 * np.sin(37 * T),
}


@pytest.mark.parametrize("y", [second_order(z, w) for z in (0.1, 0.3, 0.5, 0.7, 1.0, 1.5)
                               for w in (8.0, 20.0)] + list(ODD.values()),
                         ids=[f"z{z}-w{w}" for z in (0.1, 0.3, 0.5, 0.7, 1.0, 1.5)
                              for w in (8.0, 20.0)] + list(ODD))
def test_step_response_matches_step_info(y):
    phi = to_phi(y)
    out = step_response_metrics(phi, PI, PI / 2, DT)
    y_norm = normalised_response(phi, PI, PI / 2)[0]
    np.testing.assert_allclose(y_norm, y, atol=1e-12)
    info = control.step_info(y_norm, T, yfinal=1.0, SettlingTimeThreshold=0.02,
                             RiseTimeLimits=(0.1, 0.9))
    np.testing.assert_allclose(out.rise_time, [info["RiseTime"]], rtol=0, atol=1e-12)
    np.testing.assert_allclose(out.settling_time, [info["SettlingTime"]], atol=1e-12)
    np.testing.assert_allclose(out.overshoot, [info["Overshoot"]], atol=1e-9)
    first90 = np.flatnonzero(y_norm >= 0.9)[0]
    assert out.reach_time[0] == pytest.approx(T[first90])


def test_step_response_by_hand_and_batched():
    y = np.zeros((3, 11))
    y[0] = [0, 0.05, 0.1, 0.5, 0.9, 1.2, 1.03, 1.0, 1.0, 1.0, 1.0]
    y[1] = [0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.85, 0.85]  # never 90 %, never settles
    y[2] = y[0]
    phi = to_phi(y)
    phi[2, 5] = np.nan  # diverged
    out = step_response_metrics(phi, PI, PI / 2, dt=0.1)
    np.testing.assert_allclose(out.rise_time[0], 0.2)  # t(0.9) − t(0.1) = 0.4 − 0.2
    np.testing.assert_allclose(out.reach_time[0], 0.4)
    np.testing.assert_allclose(out.settling_time[0], 0.7)  # last outside is 1.03 at 0.6
    np.testing.assert_allclose(out.overshoot[0], 20.0)
    assert np.isnan(out.rise_time[1]) and np.isnan(out.reach_time[1])
    assert np.isnan(out.settling_time[1]) and out.overshoot[1] == 0.0
    assert all(np.isnan(m[2]) for m in out)


def test_step_info_raises_where_we_give_nan():
    y = np.r_[np.linspace(0, 0.5, 50), np.full(51, 0.5)]
    with pytest.raises(IndexError):
        control.step_info(y, T, yfinal=1.0)
    out = step_response_metrics(to_phi(y), PI, PI / 2, DT)
    assert np.isnan(out.rise_time[0]) and np.isnan(out.settling_time[0])


@settings(max_examples=300)
@given(arrays(np.float64, st.integers(2, 30), elements=st.floats(-0.4, 1.5)))
def test_step_response_matches_step_info_on_random_responses(head):
    # Steps below 2 in y stay below π in angle, so unwrapping recovers y; the final 1.0 makes
    # sure both rise levels are reached (step_info raises otherwise).
    y = np.r_[head, 1.0]
    t = 0.1 * np.arange(y.size)
    out = step_response_metrics(to_phi(y), PI, PI / 2, 0.1)
    y_norm = normalised_response(to_phi(y), PI, PI / 2)[0]
    np.testing.assert_allclose(y_norm, y, atol=1e-12)
    info = control.step_info(y_norm, t, yfinal=1.0)
    assert out.rise_time[0] == pytest.approx(info["RiseTime"]) and out.rise_time[0] >= 0
    np.testing.assert_allclose(out.settling_time, [info["SettlingTime"]])
    np.testing.assert_allclose(out.overshoot, [info["Overshoot"]], atol=1e-9)
