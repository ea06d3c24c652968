"""A small statistical core in the spirit of rliable (Agarwal et al., 2021), on
scipy.stats.bootstrap: bootstrap CIs of the mean, IQM and std, paired differences, and
statistics of the mean learning curve (Appendix A of ``001_04568ab9104054c1``).

Every function takes the numpy Generator it draws from (the caller takes it from the seed tree,
``bench.plan.seeding.generator(base_seed, seed, Role.STATISTICS)``); there is no global RNG, so a
given generator state gives the same interval. Values are per-experiment scalars (E,); they must
be finite (drop diverged experiments first: :class:`bench.claims.metrics.MetricError` otherwise).

Experiments of two cells with the same seeds share their random numbers (initial states,
exploration), so comparisons resample the pairs together (``paired``).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import scipy.stats

from bench.claims.metrics import MetricError, valid_rows

Statistic = Callable[..., np.ndarray]


class Interval(NamedTuple):
    estimate: float
    """The statistic of the data."""
    low: float
    high: float


class CurveInterval(NamedTuple):
    estimate: float
    """fn of the mean curve of all experiments (NaN where fn is undefined there)."""
    low: float
    """Percentile interval over the resamples where fn is defined (NaN if none is)."""
    high: float
    defined_share: float
    """Share of the resamples where fn is defined (finite)."""


def iqm(values: np.ndarray, axis: int = -1) -> np.ndarray:
    """Interquartile mean, as in rliable: the mean of the middle 50 % (``trim_mean(·, 0.25)``)."""
    return scipy.stats.trim_mean(values, 0.25, axis=axis)


def std(values: np.ndarray, axis: int = -1) -> np.ndarray:
    """Sample standard deviation (ddof = 1)."""
    return np.std(values, axis=axis, ddof=1)


def _values(values: np.ndarray, what: str) -> np.ndarray:
    x = valid_rows(values, None, what)
    if x.ndim != 1 or x.size < 2:
        raise MetricError(f"{what}: need a 1-D array of at least 2 experiments, got {x.shape}",
                          "give one value per experiment")
    return x


def _bootstrap(data: tuple[np.ndarray, ...], statistic: Statistic, rng: np.random.Generator,
               confidence: float, n_resamples: int, method: str, paired: bool) -> Interval:
    """scipy.stats.bootstrap, with two degenerate cases made explicit: if every resample gives
    the same value (e.g. two identical paired cells) the interval is that point; if BCa is
    undefined although the resamples differ (a constant jackknife, e.g. IQM of heavily tied
    values) the interval is the percentile one of the same resamples."""
    estimate = float(statistic(*data, axis=-1))
    with warnings.catch_warnings(), np.errstate(invalid="ignore", divide="ignore"):
        warnings.simplefilter("ignore", scipy.stats.DegenerateDataWarning)
        res = scipy.stats.bootstrap(data, statistic, n_resamples=n_resamples, vectorized=True,
                                    paired=paired, confidence_level=confidence, method=method,
                                    rng=rng)
    resampled = res.bootstrap_distribution
    if np.ptp(resampled) == 0.0:
        return Interval(estimate, estimate, estimate)
    low, high = res.confidence_interval
    if not (np.isfinite(low) and np.isfinite(high)):
        alpha = 100.0 * (1.0 - confidence) / 2.0
        low, high = np.percentile(resampled, [alpha, 100.0 - alpha])
    return Interval(estimate, float(low), float(high))


def bootstrap_ci(values: np.ndarray, rng: np.random.Generator, statistic: Statistic = np.mean,
                 confidence: float = 0.95, n_resamples: int = 9999,
                 method: str = "BCa") -> Interval:
    """Bootstrap CI of ``statistic`` (vectorised, takes ``axis``: np.mean, :func:`iqm`,
    :func:`std`, np.median) over experiments (E,), by ``scipy.stats.bootstrap``.

    ``method`` is scipy's: BCa (default, second-order accurate), percentile or basic.
    """
    x = _values(values, "bootstrap_ci")
    return _bootstrap((x,), statistic, rng, confidence, n_resamples, method, paired=False)


def paired_difference_ci(a: np.ndarray, b: np.ndarray, rng: np.random.Generator,
                         statistic: Statistic = np.mean, confidence: float = 0.95,
                         n_resamples: int = 9999, method: str = "BCa") -> Interval:
    """CI of ``statistic(a − b)`` (default: mean(a) − mean(b)) for paired experiments.

    Row i of ``a`` and ``b`` must come from the same seed (common random numbers); resampling
    the differences keeps the pairs together and removes the shared seed-to-seed variance.
    Note: for a statistic other than the mean, statistic(a − b) ≠ statistic(a) − statistic(b).
    """
    a, b = _values(a, "paired_difference_ci a"), _values(b, "paired_difference_ci b")
    if a.shape != b.shape:
        raise MetricError(f"paired_difference_ci: a has shape {a.shape}, b {b.shape}",
                          "give both cells the same seeds, in the same order")
    return bootstrap_ci(a - b, rng, statistic, confidence, n_resamples, method)


def std_ci(values: np.ndarray, rng: np.random.Generator, confidence: float = 0.95,
           n_resamples: int = 9999, method: str = "BCa") -> Interval:
    """Bootstrap CI of the sample standard deviation (ddof = 1) over experiments."""
    return bootstrap_ci(values, rng, std, confidence, n_resamples, method)


def std_difference_ci(a: np.ndarray, b: np.ndarray, rng: np.random.Generator,
                      paired: bool = True, confidence: float = 0.95, n_resamples: int = 9999,
                      method: str = "BCa") -> Interval:
    """Bootstrap CI of std(a) − std(b) (ddof = 1).

    ``paired=True`` (default: the cells share their seeds) resamples the pairs (a_i, b_i)
    together, which keeps their correlation; ``paired=False`` resamples each group on its own
    (independent groups, which may differ in size).
    """
    a, b = _values(a, "std_difference_ci a"), _values(b, "std_difference_ci b")
    if paired and a.shape != b.shape:
        raise MetricError(f"std_difference_ci: a has shape {a.shape}, b {b.shape}",
                          "paired groups need the same seeds; or pass paired=False")

    def difference(x: np.ndarray, y: np.ndarray, axis: int = -1) -> np.ndarray:
        return std(x, axis=axis) - std(y, axis=axis)

    return _bootstrap((a, b), difference, rng, confidence, n_resamples, method, paired=paired)


def curve_statistic_ci(returns: np.ndarray, fn: Callable[[np.ndarray], float],
                       rng: np.random.Generator, confidence: float = 0.95,
                       n_resamples: int = 9999, valid: np.ndarray | None = None) -> CurveInterval:
    """Bootstrap CI of a statistic of the mean learning curve (Eq. (A.1)), such as the
    settling time (A.3) or the rise time (A.4).

    Resamples the experiments (rows of ``returns`` (E, T), with replacement), averages each
    resample into a curve (T,) and applies ``fn`` to it, e.g.
    the settling time of a normalised curve. ``fn`` returns NaN where
    the statistic is undefined, and +inf where it is censored late (a curve that never settles
    is later than any time). The interval is taken over the resamples where ``fn`` is defined
    and ``defined_share`` says how many those are (a low share means the statistic is "n.a.",
    like the square-root reward in Table 2; the interval is then conditional on being defined).
    An interval end is +inf when more than its tail of the resamples are censored.

    This is a plain percentile bootstrap drawn with ``rng.integers``, not scipy.stats.bootstrap:
    the statistic is a step function of the curve (multiples of T_t), may be undefined or
    censored on some resamples, and is not a statistic of independent per-experiment values,
    which rules out BCa's jackknife and scipy's NaN handling. The ends are order statistics of
    the resamples (the lower end rounded down, the upper up: never an interpolation between
    two resamples, which would be meaningless for censored values). ``valid`` (E,) selects
    experiments as in :func:`bench.claims.metrics.valid_rows`.
    """
    rows = valid_rows(returns, valid, "curve_statistic_ci")
    e = rows.shape[0]
    estimate = float(fn(rows.mean(axis=0)))
    index = rng.integers(0, e, size=(n_resamples, e))
    # counts[b, i]: how often resample b drew experiment i; its mean curve is counts @ rows / e.
    flat = (index + e * np.arange(n_resamples)[:, None]).ravel()
    counts = np.bincount(flat, minlength=n_resamples * e).reshape(n_resamples, e)
    curves = counts @ rows / e
    values = np.array([fn(curve) for curve in curves], dtype=np.float64)
    defined = ~np.isnan(values)
    if not defined.any():
        return CurveInterval(estimate, float("nan"), float("nan"), 0.0)
    alpha = 100.0 * (1.0 - confidence) / 2.0
    kept = values[defined]
    low = np.percentile(kept, alpha, method="lower")
    high = np.percentile(kept, 100.0 - alpha, method="higher")
    return CurveInterval(estimate, float(low), float(high), float(defined.mean()))
