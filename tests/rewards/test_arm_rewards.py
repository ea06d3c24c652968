"""Rewards against Eqs. (3), (10), (11) on hand-computed cases."""

import numpy as np
import pytest

from bench.plan import registry


def make(name, **params):
    R = registry.load("reward", name)
    P = registry.load("plant", "arm")
    plant = P(P.Config())
    return R(R.Config(**params), plant.state_spec, plant.action_spec)


X = np.array([[np.pi, 0.0]])
U = np.array([[3.0]])
XN = np.array([[np.pi / 2 + 0.5, -2.0]])  # e = (-0.5, 2.0)


def test_quadratic_eq3():
    r = make("quadratic")(X, U, XN)
    assert r[0] == pytest.approx(-(5 * 0.25 + 0.1 * 4.0))


def test_quadratic_with_action_weight():
    r = make("quadratic", p=(0.2,))(X, U, XN)
    assert r[0] == pytest.approx(-(5 * 0.25 + 0.1 * 4.0) - 0.2 * 9.0)
    assert make("quadratic", p=(0.2,)).action_gradient(U)[0, 0] == pytest.approx(-1.2)


def test_absolute_eq10():
    assert make("absolute")(X, U, XN)[0] == pytest.approx(-(5 * 0.5 + 0.1 * 2.0))


def test_sqrt_eq11():
    assert make("sqrt")(X, U, XN)[0] == pytest.approx(-(5 * np.sqrt(0.5) + 0.1 * np.sqrt(2.0)))


def test_wrapped_angle_error():
    # φ = −3.0 is 0.2832 rad past the seam from π; the error to φd = 2.9 wraps to 0.3832 rad,
    # not the naive 5.9 rad.
    x = np.array([[-3.0, 0.0]])
    e = 2.9 - (-3.0) - 2 * np.pi
    for name, shape in (("quadratic", e * e), ("absolute", abs(e)), ("sqrt", np.sqrt(abs(e)))):
        r = make(name, target=(2.9, 0.0))(x, U, x)
        assert r[0] == pytest.approx(-5 * shape), name


def test_state_option_current_uses_x_k():
    r_next = make("absolute")(X, U, XN)
    r_cur = make("absolute", state="current")(X, U, XN)
    assert r_cur[0] == pytest.approx(-5 * np.pi / 2)
    assert r_next[0] != r_cur[0]


def test_components_are_the_position_and_velocity_parts_of_eq8():
    parts = make("quadratic").components(X, U, XN)
    assert parts["phi"][0] == pytest.approx(-5 * 0.25)
    assert parts["omega"][0] == pytest.approx(-0.1 * 4.0)
    assert parts["action"][0] == 0.0


def test_wrong_sizes_are_a_clear_error():
    with pytest.raises(Exception, match="q has 3 entries"):
        make("quadratic", q=(1.0, 2.0, 3.0))
