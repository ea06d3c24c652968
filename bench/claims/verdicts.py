"""Three-way verdicts from confidence intervals (the decision core of the claims engine).

A claim is checked through one or more *parts*, each a statistic with a 95 % bootstrap CI and a
*band*: the set of values the paper's claim allows (a tolerance band around a published number,
or one side of zero for an ordering). For each part:

- ``reproduces`` when the whole CI lies inside the band;
- ``deviates`` when the whole CI lies outside it (on the wrong side);
- ``inconclusive`` otherwise, with an estimate of the number of experiments that would make the
  CI narrow enough to decide: a CI's half-width shrinks like 1/√n, so
  n* ≈ n · (half-width / distance from the estimate to the nearest band edge)²
  (an estimate, not a guarantee; none when the estimate sits on the edge).

Degenerate parts never pass: a statistic undefined in more than :data:`MAX_UNDEFINED` of the
resamples, or in more than :data:`MAX_LEFT_OUT` of the experiments (or pairs) it is computed
on, is ``inconclusive`` with the reason; a censored value (a level never
reached, a curve that never settles) is carried as its bound (or +inf) so that it can only make a
CI wider; two identical cells give the point CI [0, 0], which lies outside an open band such as
(0, ∞) and so ``deviates``.

A claim's verdict combines its parts: ``deviates`` if any part deviates, ``reproduces`` if all
reproduce, else ``inconclusive`` (needing the largest n of its parts). Across base seeds
(:func:`across_seeds`) a verdict counts only if it is the same under each: otherwise the claim is
``seed-sensitive``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

REPRODUCES = "reproduces"
DEVIATES = "deviates"
INCONCLUSIVE = "inconclusive"
SEED_SENSITIVE = "seed-sensitive"
VERDICTS = (REPRODUCES, DEVIATES, INCONCLUSIVE)
RECORDABLE = (*VERDICTS, SEED_SENSITIVE)
MAX_UNDEFINED = 0.05
"""A CI computed on fewer than 95 % of the resamples is conditional on the statistic being
defined (its 2.5 % tails are not known); such a part cannot decide a claim."""
MAX_LEFT_OUT = 0.5
"""A per-experiment statistic may leave out experiments (or pairs) where it is undefined, as
long as most are kept: when more than half are undefined (a level that neither cell reaches)
the part cannot decide a claim."""


@dataclass(frozen=True)
class Band:
    """An interval of the real line, each end open or closed (±inf allowed)."""

    low: float
    high: float
    low_open: bool = False
    high_open: bool = False

    def contains(self, x: float) -> bool:
        above = x > self.low if self.low_open else x >= self.low
        below = x < self.high if self.high_open else x <= self.high
        return above and below

    def covers(self, low: float, high: float) -> bool:
        """[low, high] ⊂ band."""
        return self.contains(low) and self.contains(high)

    def misses(self, low: float, high: float) -> bool:
        """[low, high] ∩ band = ∅."""
        left = high < self.low or (self.low_open and high == self.low)
        right = low > self.high or (self.high_open and low == self.high)
        return left or right

    def distance(self, x: float) -> float:
        """Distance from x to the nearest end of the band (0 on an end)."""
        return min(abs(x - self.low), abs(x - self.high))

    def text(self) -> str:
        def end(v: float) -> str:
            return "∞" if v == math.inf else "−∞" if v == -math.inf else f"{v:.4g}"
        return (("(" if self.low_open else "[") + f"{end(self.low)}, {end(self.high)}"
                + (")" if self.high_open else "]"))


def tolerance_band(paper: float, tolerance: float) -> Band:
    """paper · (1 ± tolerance), ordered (a negative paper value flips the ends)."""
    a, b = paper * (1.0 - tolerance), paper * (1.0 + tolerance)
    return Band(min(a, b), max(a, b))


# Closed at infinity: a difference that is +inf (one curve never settles, the other does) is
# on the claimed side.
ABOVE_ZERO = Band(0.0, math.inf, low_open=True)
BELOW_ZERO = Band(-math.inf, 0.0, high_open=True)


@dataclass(frozen=True)
class Part:
    """One statistic of a claim with its CI and the band the paper's claim allows."""

    name: str
    estimate: float
    low: float
    high: float
    band: Band
    n: int
    """Experiments (or paired experiments) the statistic used."""
    defined: float = 1.0
    """Share of the resamples (or of the experiments, pairs: ``defined_of``) where the
    statistic is defined."""
    defined_of: str = "resamples"
    note: str = ""
    """Why a part is degenerate (set by the kind), shown with the verdict."""
    unit: str | None = None
    """The part's unit when it is not the claim's (e.g. a settling time in a claim on errors)."""
    verdict: str = field(init=False)
    needs: int | None = field(init=False)
    """For an inconclusive part: about how many experiments would decide it (None: no n)."""
    reason: str = field(init=False)

    def __post_init__(self) -> None:
        verdict, needs, reason = _decide(self)
        object.__setattr__(self, "verdict", verdict)
        object.__setattr__(self, "needs", needs)
        object.__setattr__(self, "reason", reason)


def _decide(p: Part) -> tuple[str, int | None, str]:
    undefined = 1.0 - p.defined
    limit = MAX_UNDEFINED if p.defined_of == "resamples" else MAX_LEFT_OUT
    if undefined > limit:
        why = f"undefined in {100 * undefined:.0f} % of the {p.defined_of}"
        return INCONCLUSIVE, None, "; ".join(x for x in (p.note, why) if x)
    if math.isnan(p.estimate) or math.isnan(p.low) or math.isnan(p.high):
        return INCONCLUSIVE, None, p.note or "the statistic is undefined on these results"
    if p.band.covers(p.low, p.high):
        return REPRODUCES, None, p.note
    if p.band.misses(p.low, p.high):
        return DEVIATES, None, p.note
    return INCONCLUSIVE, _needs(p), p.note


def _needs(p: Part) -> int | None:
    half = (p.high - p.low) / 2.0
    d = p.band.distance(p.estimate)
    if not (math.isfinite(half) and math.isfinite(d)) or d == 0.0 or p.n < 1:
        return None
    return max(p.n + 1, math.ceil(p.n * (half / d) ** 2))


def combine(parts: list[Part]) -> tuple[str, int | None]:
    """A claim's verdict from its parts, and the n an inconclusive one needs (None: unknown)."""
    verdicts = [p.verdict for p in parts]
    if DEVIATES in verdicts:
        return DEVIATES, None
    if all(v == REPRODUCES for v in verdicts):
        return REPRODUCES, None
    needs = [p.needs for p in parts if p.verdict == INCONCLUSIVE]
    return INCONCLUSIVE, (None if any(n is None for n in needs) else max(needs))


def across_seeds(verdicts: list[str]) -> str:
    """The verdict that counts: the same under every base seed, else seed-sensitive."""
    if not verdicts:
        raise ValueError("no verdicts")
    return verdicts[0] if all(v == verdicts[0] for v in verdicts) else SEED_SENSITIVE
