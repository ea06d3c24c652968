"""Metrics of Engel et al. (``001_04568ab9104054c1``): pure functions of numpy arrays.

Shapes, batch axis first: E experiments, T trials, S steps a trial.

- Returns and the learning curve: Eq. (5), Eq. (A.1); its normalisation, final value (A.2),
  settling time (A.3) and rise time (A.4, A.5).
- Cumulative reward components, discounted and undiscounted: Eqs. (8) and (9).
- The summary of Table 3's steady-state errors (the errors themselves, and the step-response
  characteristics of the final greedy trial, are :mod:`bench.claims.metrics`).

Metrics that average over experiments (:func:`learning_curve`, :func:`steady_state_summary`)
take a ``valid`` mask ``(E,)`` (e.g. ``~diverged``) and raise :class:`MetricError` if a selected
row is not finite.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from bench.claims.metrics import MetricError, valid_rows

# --- returns and the learning curve ---------------------------------------------------------

class Returns(NamedTuple):
    undiscounted: np.ndarray
    """(E, T): Σ_i r_{i+1}, the learning curve's value (Appendix A)."""
    discounted: np.ndarray
    """(E, T): Σ_i γ^i r_{i+1}, Eq. (5)."""


def trial_returns(rewards: np.ndarray, gamma: float) -> Returns:
    """Returns of every trial, Eq. (5): ``R = Σ_{i=0}^{S−1} γ^i r_{i+1}`` and its undiscounted twin.

    ``rewards`` is (E, T, S), ``rewards[..., i]`` = r_{i+1}. Eq. (5) writes the upper limit as
    N_s; a trial of N_s samples has N_s rewards, so the sum runs over those (i = 0 … S − 1).
    """
    r = np.asarray(rewards, dtype=np.float64)
    weights = gamma ** np.arange(r.shape[-1])
    return Returns(undiscounted=r.sum(axis=-1), discounted=r @ weights)


def learning_curve(returns: np.ndarray, valid: np.ndarray | None = None) -> np.ndarray:
    """Mean undiscounted return per trial over experiments, Eq. (A.1): R̄_j = (1/N_e) Σ_l R_{j,l}.

    ``returns`` (E, T) → (T,). ``valid`` (E,) selects the experiments (default: all); a selected
    row with a non-finite value raises :class:`MetricError`.
    """
    return valid_rows(returns, valid, "learning curve").mean(axis=0)


def normalise_curve(curve: np.ndarray, exclude_first: bool = False) -> np.ndarray:
    """The curve mapped to [0, 1] by (R̄ − min) / (max − min) (Appendix A, Figs. 6 and 7).

    Appendix A says the sequence "is normalized so that the maximum value of this sequence is 1";
    the returns are negative, so dividing by the maximum cannot give 1, and Sec. 5 and Figs. 6
    and 7 say and show the range [0, 1]: we read it as min–max normalisation. The rise time
    (A.5) does not depend on this choice (it is invariant to any increasing affine map); the
    settling band ε R̄_f (A.3) does. ``exclude_first`` takes the min and max over trials 2 … N
    only (the first trial of an untrained learner can dwarf the rest); trial 1 then maps below
    0. A flat or non-finite curve has no normalisation and raises :class:`MetricError`.
    """
    curve = np.asarray(curve, dtype=np.float64)
    if curve.ndim != 1 or curve.size < (2 if exclude_first else 1) or \
            not np.isfinite(curve).all():
        raise MetricError("normalise_curve needs a finite 1-D curve",
                          "average finite experiments with learning_curve first")
    ref = curve[1:] if exclude_first else curve
    low, high = ref.min(), ref.max()
    if high == low:
        raise MetricError("flat curve: (R − min)/(max − min) is undefined",
                          "a constant learning curve has no settling or rise time")
    return (curve - low) / (high - low)


def final_value(norm_curve: np.ndarray, c: int = 25) -> float:
    """Performance at the end of learning, Eq. (A.2): the mean of the last c trials' R̄_j."""
    curve = np.asarray(norm_curve, dtype=np.float64)
    if not 1 <= c <= curve.shape[-1]:
        raise MetricError(f"final_value: c = {c} for {curve.shape[-1]} trials",
                          "use 1 <= c <= number of trials")
    return float(curve[-c:].mean())


class SettlingTime(NamedTuple):
    time: float
    """τ_s = T_t · trial [s]; 0 if no trial is outside the band; NaN if not settled."""
    trial: int
    """The last trial j (1-based) outside the band; 0 if none; N_t if not settled."""
    settled: bool
    """False when even the last trial is outside the band (a result, not an error)."""


def learning_settling_time(norm_curve: np.ndarray, trial_duration: float, c: int = 25,
                           eps: float = 0.05) -> SettlingTime:
    """Learning-curve settling time, Eq. (A.3): τ_s = T_t · arg max_j (|R̄_f − R̄_j| ≥ ε R̄_f).

    ``arg max_j`` is read as the *last* trial j (1-based) outside the ε band around R̄_f of
    Eq. (A.2): the curve "enters and remains within" the band after it, and T_t · j is the time
    at the end of trial j. The band's half-width is ε |R̄_f|: on a normalised curve (R̄_f > 0)
    that is Eq. (A.3) as written; on the raw (negative) returns it is the reading "ε times the
    size of the final return". c = 25 and ε = 0.05 are the paper's values.
    """
    curve = np.asarray(norm_curve, dtype=np.float64)
    if not np.isfinite(curve).all():
        raise MetricError("learning_settling_time needs a finite curve", "normalise it first")
    r_f = final_value(curve, c)
    outside = np.flatnonzero(np.abs(r_f - curve) >= eps * abs(r_f))
    trial = int(outside[-1]) + 1 if outside.size else 0
    if trial == curve.size:
        return SettlingTime(time=float("nan"), trial=trial, settled=False)
    return SettlingTime(time=trial_duration * trial, trial=trial, settled=True)


class RiseTime(NamedTuple):
    rise: float
    """τ_rise = τ_90 − τ_10 [s], Eq. (A.4); NaN unless both levels are reached."""
    tau10: float
    """τ_10 = T_t · trial10 [s], Eq. (A.5); NaN if the level is never reached."""
    tau90: float
    trial10: int
    """First trial (1-based) at or above 10 % of the way from R̄_1 to R̄_f; 0 if none."""
    trial90: int
    defined: bool
    """True when both levels are reached (R̄_f ≠ R̄_1)."""


def learning_rise_time(norm_curve: np.ndarray, trial_duration: float, c: int = 25,
                       levels: tuple[float, float] = (10.0, 90.0)) -> RiseTime:
    """Learning-curve rise time, Eqs. (A.4) and (A.5): τ_rise = τ_90 − τ_10 with
    τ_p = T_t · arg max_j ((R̄_j − R̄_1)/(R̄_f − R̄_1) ≥ p/100).

    ``arg max_j`` is read as the *first* trial j (1-based) where the condition holds. If
    R̄_f = R̄_1 the ratio is undefined and so is every τ_p. If R̄_f < R̄_1 the formula, applied as
    written, measures the fall. The result does not depend on the curve's normalisation.
    Since R̄_f is a mean of the last c trials, one of them reaches 100 %: with R̄_f ≠ R̄_1 the
    10 % and 90 % levels are always reached (only a level above 100 % can be missed).
    """
    curve = np.asarray(norm_curve, dtype=np.float64)
    if not np.isfinite(curve).all():
        raise MetricError("learning_rise_time needs a finite curve", "normalise it first")
    r_f, r_1 = final_value(curve, c), curve[0]
    nan = float("nan")
    if r_f == r_1:
        return RiseTime(nan, nan, nan, 0, 0, False)
    # (R̄_j − R̄_1)/(R̄_f − R̄_1) ≥ p/100, multiplied out (no overflow for a tiny R̄_f − R̄_1).
    way, climbed = abs(r_f - r_1), (curve - r_1) * np.sign(r_f - r_1)
    trials, taus = [], []
    for p in levels:
        reached = np.flatnonzero(climbed >= p / 100.0 * way)
        j = int(reached[0]) + 1 if reached.size else 0
        trials.append(j)
        taus.append(trial_duration * j if j else nan)
    defined = all(trials)
    return RiseTime(rise=taus[1] - taus[0] if defined else nan, tau10=taus[0], tau90=taus[1],
                    trial10=trials[0], trial90=trials[1], defined=defined)


# --- cumulative reward components ------------------------------------------------------------

class CumulativeRewards(NamedTuple):
    discounted: dict[str, np.ndarray]
    """name → (E, S): R^γ_name(k) = Σ_{i=0}^{k} γ^i r_name,{i+1}, Eq. (8)."""
    undiscounted: dict[str, np.ndarray]
    """name → (E, S): R_name(k) = Σ_{i=0}^{k} r_name,{i+1}, Eq. (9)."""


def cumulative_reward_parts(components: dict[str, np.ndarray], gamma: float) -> CumulativeRewards:
    """Cumulative reward per component up to sample k, discounted (Eq. (8)) and not (Eq. (9)).

    ``components`` maps a name (e.g. ``phi``, ``omega``, ``action`` from a reward's
    ``components``) to its per-step parts (E, S), column i holding the part of r_{i+1}. Column k
    of each result is the sum over i = 0 … k; the parts' sum is R^γ(k) (resp. R(k)).
    """
    discounted, undiscounted = {}, {}
    for name, part in components.items():
        part = np.asarray(part, dtype=np.float64)
        weights = gamma ** np.arange(part.shape[-1])
        discounted[name] = np.cumsum(part * weights, axis=-1)
        undiscounted[name] = np.cumsum(part, axis=-1)
    return CumulativeRewards(discounted, undiscounted)


class SteadyStateSummary(NamedTuple):
    mean: float
    """Mean over experiments (Table 3's number)."""
    median: float
    share_stuck: float
    """Share of experiments with error > ``stuck`` rad: they never left the bottom."""
    n: int
    """Experiments summarised."""


def steady_state_summary(errors: np.ndarray, valid: np.ndarray | None = None,
                         stuck: float = 1.0) -> SteadyStateSummary:
    """Mean (Table 3), median and share of stuck experiments of per-experiment errors (E,)."""
    e = valid_rows(errors, valid, "steady-state error")
    return SteadyStateSummary(float(e.mean()), float(np.median(e)), float((e > stuck).mean()),
                              int(e.size))
