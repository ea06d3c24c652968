"""The arm plant against an accurate ODE solver and the paper's equilibrium."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from bench.plan import registry
from bench.types import wrap_angle


@pytest.fixture
def arm():
    P = registry.load("plant", "arm")
    return P(P.Config())


def test_usable_as_documented(arm):
    x = arm.initial_state([None] * 3)
    assert x.shape == (3, 2) and np.array_equal(x[0], [np.pi, 0.0])
    assert arm.step(x, np.zeros((3, 1))).shape == (3, 2)


def test_matches_solve_ivp_over_100_steps_of_random_saturated_inputs(arm):
    c = arm.config
    rng = np.random.default_rng(42)
    u_seq = rng.uniform(-15.0, 15.0, size=100)  # beyond ±10 V too: the plant saturates

    def ode(t, s, u):
        phi, omega = s
        domega = (c.M * c.g * c.l * np.sin(phi) - (c.b + c.K ** 2 / c.R) * omega
                  + c.K / c.R * u) / c.J
        return [omega, domega]

    x = arm.initial_state([None])
    s = np.array([np.pi, 0.0])
    worst = 0.0
    for u in u_seq:
        x = arm.step(x, np.array([[u]]))
        sol = solve_ivp(ode, (0.0, c.dt), s, args=(np.clip(u, -10, 10),), method="DOP853",
                        rtol=1e-10, atol=1e-12)
        s = sol.y[:, -1]
        worst = max(worst, abs(wrap_angle(np.array(x[0, 0] - s[0]))))
        assert abs(x[0, 1] - s[1]) < 1e-5
        s = np.array([x[0, 0], x[0, 1]])  # both continue from the same (wrapped) state
    assert worst < 1e-6


def test_free_trajectory_matches_solve_ivp_without_resync(arm):
    c = arm.config
    x = np.array([[np.pi - 0.3, 0.0]])
    u = np.array([[2.0]])
    for _ in range(100):
        x = arm.step(x, u)

    def ode(t, s):
        return [s[1], (c.M * c.g * c.l * np.sin(s[0]) - (c.b + c.K ** 2 / c.R) * s[1]
                       + c.K / c.R * 2.0) / c.J]

    sol = solve_ivp(ode, (0, 100 * c.dt), [np.pi - 0.3, 0.0], method="DOP853", rtol=1e-10,
                    atol=1e-12)
    assert abs(wrap_angle(np.array(x[0, 0] - sol.y[0, -1]))) < 1e-6


def test_holding_voltage_keeps_the_arm_at_pi_over_2(arm):
    c = arm.config
    u_hold = -c.M * c.g * c.l * c.R / c.K
    assert u_hold == pytest.approx(-4.0164, abs=1e-4)
    x = np.array([[np.pi / 2, 0.0]])
    for _ in range(500):
        x = arm.step(x, np.array([[u_hold]]))
    assert abs(x[0, 0] - np.pi / 2) < 1e-9 and abs(x[0, 1]) < 1e-9


def test_wraps_phi_and_not_omega(arm):
    x = np.array([[np.pi - 1e-3, 30.0]])
    x1 = arm.step(x, np.array([[10.0]]))
    assert -np.pi < x1[0, 0] < 0  # crossed the seam
    assert x1[0, 1] > 20.0


def test_every_constant_overridable():
    P = registry.load("plant", "arm")
    heavy = P(P.Config(M=0.2, substeps=3))
    assert heavy.config.M == 0.2
    with pytest.raises(Exception, match="substeps"):
        P.Config(substeps=0)
