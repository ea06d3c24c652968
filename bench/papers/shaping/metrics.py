"""Metrics of the continuing navigation task (reward-shaping paper ``000_67690eca70a05920``).

Pure functions of numpy arrays, batch axis first: E experiments, T blocks ("trials" of a
continuing schedule: the plant is not reset between them) of S steps each. They read the
plant's events (``goal``, ``collision``: 0/1 per step) or their per-block counts, the learner's
diagnostics (``avg_reward``: R̄, averaged over each block by the runner) and the rewards.

- :func:`block_counts`: events per block, (E, T, S) → (E, T).
- :func:`rate_curve`: events per 1000 steps in a moving window of W steps, evaluated at every
  block end (goals per 1000 steps, collisions per 1000 steps).
- :func:`final_rate`: events per 1000 steps over the last ``share`` (10 %) of training.
- :func:`steps_per_goal`: steps per goal over the same window.
- :func:`time_to_fraction`: time (steps) at which a rate curve first reaches 80 % of its final
  value (the mean of its last 10 %), with the censoring rule for curves that never rise.
- :func:`relative_trend` (and the noisier :func:`relative_change`) and
  :func:`relative_mismatch`: whether R̄ has settled over the last 10 % of training and whether
  it matches the empirical reward rate of that window.

Where a mean over experiments is taken it is the caller's (the claims engine resamples the
experiments and applies these functions to the mean curves).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from bench.claims.metrics import MetricError

PER_STEPS = 1000.0
"""Rates are events per 1000 steps."""


def final_blocks(T: int, share: float = 0.1) -> int:
    """Number of blocks in the last ``share`` of training (at least 1)."""
    if T < 1 or not 0.0 < share <= 1.0:
        raise MetricError(f"final_blocks: T = {T}, share = {share}", "use T >= 1, 0 < share <= 1")
    return max(1, int(round(share * T)))


def block_counts(events: np.ndarray) -> np.ndarray:
    """Events per block: (E, T, S) 0/1 per step → (E, T) counts (NaN rows stay NaN)."""
    return np.asarray(events, dtype=np.float64).sum(axis=-1)


def rate_curve(counts: np.ndarray, block_steps: int, window_steps: int = 1000,
               per: float = PER_STEPS) -> np.ndarray:
    """Events per ``per`` steps in a moving window of ``window_steps`` steps ending at every
    block end: (..., T) block counts → (..., T) rates.

    The window must be a whole number of blocks (w = window_steps / block_steps); before w
    blocks have passed it covers the blocks so far. With a window of one block the rate is the
    block's count scaled to ``per`` steps.
    """
    c = np.asarray(counts, dtype=np.float64)
    if window_steps % block_steps:
        raise MetricError(f"rate_curve: a window of {window_steps} steps is not a whole number "
                          f"of {block_steps}-step blocks", "use a multiple of the block length")
    w = window_steps // block_steps
    T = c.shape[-1]
    cum = np.concatenate([np.zeros(c.shape[:-1] + (1,)), np.cumsum(c, axis=-1)], axis=-1)
    end = np.arange(1, T + 1)
    start = np.maximum(end - w, 0)
    return (cum[..., end] - cum[..., start]) * per / ((end - start) * block_steps)


def final_rate(counts: np.ndarray, block_steps: int, share: float = 0.1,
               per: float = PER_STEPS) -> np.ndarray:
    """Events per ``per`` steps over the last ``share`` of training: (E, T) → (E,)."""
    c = np.asarray(counts, dtype=np.float64)
    k = final_blocks(c.shape[-1], share)
    return c[..., -k:].sum(axis=-1) * per / (k * block_steps)


def steps_per_goal(goal_counts: np.ndarray, block_steps: int, share: float = 0.1) -> np.ndarray:
    """Steps per goal over the last ``share`` of training, (E, T) → (E,); NaN without a goal."""
    c = np.asarray(goal_counts, dtype=np.float64)
    k = final_blocks(c.shape[-1], share)
    goals = c[..., -k:].sum(axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(goals > 0, k * block_steps / goals, np.nan)


class TimeToFraction(NamedTuple):
    steps: float
    """Steps from the start of training to the end of the first block whose rate reaches
    ``fraction`` × final; the whole training length when censored."""
    final: float
    """The final value: mean of the last ``share`` of the curve."""
    initial: float
    """The first value of the curve."""
    censored: bool
    """True when the curve does not rise (see :func:`time_to_fraction`): the time is then the
    whole training (it needs at least that long)."""


def time_to_fraction(curve: np.ndarray, block_steps: int, fraction: float = 0.8,
                     share: float = 0.1, min_final: float = 1.0,
                     min_gain: float = 2.0) -> TimeToFraction:
    """Time to reach ``fraction`` (80 %) of the final value of a rate curve (T,).

    final = mean of the last ``share`` (10 %) of the curve; the time is the end of the first
    block j (1-based) with curve[j] ≥ fraction · final, i.e. j · block_steps steps.

    Censoring: "80 % of the final value" says nothing when the curve never rose (a learner that
    learned nothing reaches 80 % of its flat final value at once). A curve whose final value is
    below ``min_final`` (1 goal per 1000 steps) or below ``min_gain`` (2) times its first value
    has not learned within the run: its time is the whole training length and ``censored`` is
    True (it needs at least that long).
    """
    c = np.asarray(curve, dtype=np.float64)
    if c.ndim != 1 or c.size == 0 or not np.isfinite(c).all():
        raise MetricError("time_to_fraction needs a finite 1-D curve", "average finite rows")
    T = c.size
    k = final_blocks(T, share)
    final, initial = float(c[-k:].mean()), float(c[0])
    horizon = float(T * block_steps)
    if final < min_final or final < min_gain * initial:
        return TimeToFraction(horizon, final, initial, True)
    j = int(np.flatnonzero(c >= fraction * final)[0]) + 1  # exists: the last k average final
    return TimeToFraction(float(j * block_steps), final, initial, False)


def relative_change(curve: np.ndarray, share: float = 0.1) -> float:
    """|c_end − c_start| / |c_end| over the last ``share`` of a curve (T,): c_end is its last
    block, c_start the block just before the final window (the value when that window began)."""
    c = np.asarray(curve, dtype=np.float64)
    k = final_blocks(c.size, share)
    if c.size < k + 1:
        raise MetricError("relative_change needs more blocks than the final window",
                          "run more blocks")
    end, start = c[-1], c[-k - 1]
    return float(abs(end - start) / abs(end)) if end != 0 else float("inf")


def relative_trend(curve: np.ndarray, share: float = 0.1) -> float:
    """The drift of a curve (T,) over its last ``share``, relative to its level there:
    |slope| · k / |mean| for the least-squares line through the final k blocks.

    This is "the change over the last 10 %" with the block-to-block noise averaged out (a
    difference of two single blocks of a mean over 20 experiments still carries a few per cent
    of sampling noise per block). Needs at least 2 blocks in the window.
    """
    c = np.asarray(curve, dtype=np.float64)
    k = final_blocks(c.size, share)
    if k < 2:
        raise MetricError("relative_trend needs at least 2 blocks in the final window",
                          "run more blocks or use a larger share")
    y = c[-k:]
    t = np.arange(k, dtype=np.float64)
    t -= t.mean()
    slope = float((t * (y - y.mean())).sum() / (t * t).sum())
    level = float(y.mean())
    return abs(slope) * k / abs(level) if level != 0 else float("inf")


def relative_mismatch(estimate: np.ndarray, actual: np.ndarray, share: float = 0.1) -> float:
    """|mean(estimate) − mean(actual)| / |mean(actual)| over the last ``share`` of two curves
    (T,): e.g. R̄ against the empirical reward per step of the same blocks."""
    e = np.asarray(estimate, dtype=np.float64)
    a = np.asarray(actual, dtype=np.float64)
    k = final_blocks(a.size, share)
    me, ma = e[-k:].mean(), a[-k:].mean()
    return float(abs(me - ma) / abs(ma)) if ma != 0 else float("inf")
