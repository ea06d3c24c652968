"""Metrics of stored trajectories that any paper may use: pure functions of numpy arrays.

Shapes, batch axis first: E experiments, S steps of a trial (S + 1 states).

- Closed-loop quality of a trial whose first state column is a wrapped angle driven to a set
  point: the steady-state error over its last samples, and the step-response characteristics
  in python-control's ``step_info`` conventions (rise time, settling time, overshoot).
- :class:`MetricError` and :func:`valid_rows`, the checks every paper's metrics share.

Diverged experiments (NaN/inf): per-experiment metrics return NaN in that row. Metrics that
average over experiments take a ``valid`` mask ``(E,)`` (e.g. ``~diverged``) and raise
:class:`MetricError` if a selected row is not finite (:func:`valid_rows`), so a NaN never
silently poisons a mean and dropping experiments is always the caller's choice.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from bench.errors import RewardlabError
from bench.types import wrap_angle


class MetricError(RewardlabError, ValueError):
    """Input a metric cannot be computed from (shape, empty, non-finite rows)."""


def valid_rows(x: np.ndarray, valid: np.ndarray | None, what: str) -> np.ndarray:
    """The rows of ``x`` that ``valid`` selects; every one must be finite."""
    x = np.asarray(x, dtype=np.float64)
    if valid is not None:
        valid = np.asarray(valid, dtype=bool)
        if valid.shape != x.shape[:1]:
            raise MetricError(f"{what}: valid has shape {valid.shape}, expected {x.shape[:1]}",
                              "give one flag per experiment")
        x = x[valid]
    if x.shape[0] == 0:
        raise MetricError(f"{what}: no experiment to average", "select at least one experiment")
    bad = ~np.isfinite(x.reshape(x.shape[0], -1)).all(axis=1)
    if bad.any():
        raise MetricError(f"{what}: {int(bad.sum())} of {x.shape[0]} experiments hold "
                          "non-finite values", "pass valid=~diverged to drop them")
    return x


# --- the set-point response of a trial ------------------------------------------------------

def steady_state_error(phi: np.ndarray, phi_target: float, last: int = 25) -> np.ndarray:
    """Per-experiment steady-state error: mean |wrap(φ^d − φ_k)| over the last ``last``
    samples x_{S−last+1} … x_S of a trial.

    ``phi`` (E, S + 1) → (E,); the difference is wrapped to (−π, π] as the reward wraps it.
    A diverged row gives NaN.
    """
    phi = np.asarray(phi, dtype=np.float64)
    if not 1 <= last <= phi.shape[-1]:
        raise MetricError(f"steady_state_error: last = {last} for {phi.shape[-1]} samples",
                          "use 1 <= last <= number of samples")
    return np.abs(wrap_angle(phi_target - phi[..., -last:])).mean(axis=-1)


def normalised_response(phi: np.ndarray, phi0: float, phi_target: float) -> np.ndarray:
    """The angle path as a unit step response, y = (φ − φ_0)/Δ, for :func:`step_response_metrics`.

    The wrapped path ``phi`` (E, S + 1) is unwrapped along time (steps below π a sample) and
    shifted by a multiple of 2π so that it starts on φ_0's branch. The step Δ = wrap(φ^d − φ_0)
    is the shortest way to the target, so y goes 0 → 1 on the direct way; a response that turns
    the other way round ends near 1 − 2π/Δ and never settles.
    """
    path = np.unwrap(np.asarray(phi, dtype=np.float64), axis=-1)
    path = path + 2.0 * np.pi * np.round((phi0 - path[..., :1]) / (2.0 * np.pi))
    step = float(wrap_angle(np.float64(phi_target - phi0)))
    if step == 0.0:
        raise MetricError("step response: the target equals the start", "use a non-zero step")
    return (path - phi0) / step


class StepResponse(NamedTuple):
    """Per experiment (E,), on the normalised response y (target 1); NaN where undefined."""
    rise_time: np.ndarray
    """Time from first y ≥ 0.1 to first y ≥ 0.9 [s] (NaN if either is never reached)."""
    settling_time: np.ndarray
    """First time after which |y − 1| < 0.02 for good [s] (NaN if the last sample is outside)."""
    overshoot: np.ndarray
    """100 · max(0, max_k y_k − 1) [%]."""
    reach_time: np.ndarray
    """Time of the first y ≥ 0.9 [s] (NaN if never)."""


def step_response_metrics(phi: np.ndarray, phi0: float, phi_target: float, dt: float,
                          settling_threshold: float = 0.02,
                          rise_limits: tuple[float, float] = (0.1, 0.9)) -> StepResponse:
    """Step-response characteristics of a trial's angle path.

    ``phi`` (E, S + 1) holds x_0 … x_S, sampled at t_k = k · dt. On y of
    :func:`normalised_response` these follow ``control.step_info(y, T=t, yfinal=1,
    SettlingTimeThreshold=0.02, RiseTimeLimits=(0.1, 0.9))``: first samples with y ≥ 0.1 and
    y ≥ 0.9 for the rise time; settling at the sample after the last one with |y − 1| ≥ 0.02.
    Differences: a level never reached gives NaN (``step_info`` raises IndexError), and the
    overshoot is max(0, max y − 1) (``step_info`` uses |max y| − 1, which reports an overshoot
    for a response that stays below −1). A diverged (non-finite) row gives NaN everywhere.
    """
    y = np.atleast_2d(normalised_response(phi, phi0, phi_target))
    n = y.shape[-1]
    t = dt * np.arange(n)
    finite = np.isfinite(y).all(axis=-1)
    y = np.where(finite[:, None], y, 0.0)

    def first_time(mask: np.ndarray) -> np.ndarray:
        return np.where(mask.any(axis=-1), t[mask.argmax(axis=-1)], np.nan)

    t_low, t_high = first_time(y >= rise_limits[0]), first_time(y >= rise_limits[1])
    outside = np.abs(y - 1.0) >= settling_threshold
    inside_at_end = np.where(outside.any(axis=-1), outside[:, ::-1].argmax(axis=-1), n)
    settle_index = n - inside_at_end  # the sample after the last one outside the band
    settling = np.where(settle_index < n, t[np.minimum(settle_index, n - 1)], np.nan)
    overshoot = 100.0 * np.maximum(0.0, y.max(axis=-1) - 1.0)
    metrics = (t_high - t_low, settling, overshoot, t_high)
    return StepResponse(*(np.where(finite, m, np.nan) for m in metrics))
