"""Two pytest parameters per claim of a paper.

- ``as_recorded``: the claim's verdict (the same under every base seed, or seed-sensitive) is the
  one recorded in claims.toml, and under each base seed every estimate lies inside its recorded
  CI: a claim can neither start nor stop reproducing, nor get worse, silently.
- ``reproduces``: the claim reproduces. A claim recorded with another verdict is a strict xfail
  that only an AssertionError satisfies, so a crash is a failure and a claim that starts to
  reproduce fails the suite until it is re-recorded.
"""

import os

import pytest

from bench.claims import engine as claims
from bench.claims.verdicts import REPRODUCES


def claim_params(paper: str) -> list:
    params = []
    tier = os.environ.get("REWARDLAB_CLAIMS_TIER", "quick").strip() or "quick"
    for claim in claims.load_claims(paper, tier=tier).claims:
        marks = [pytest.mark.claims]
        recorded = (claim.recorded or {}).get("verdict")
        params.append(pytest.param(claim.id, "as_recorded", marks=marks,
                                   id=f"{claim.id}-as_recorded"))
        if recorded != REPRODUCES:
            marks = marks + [pytest.mark.xfail(strict=True, raises=AssertionError,
                                               reason=f"recorded as {recorded}")]
        params.append(pytest.param(claim.id, "reproduces", marks=marks,
                                   id=f"{claim.id}-reproduces"))
    return params


def describe(result: claims.ClaimResult) -> str:
    lines = [f"{result.claim.id} ({result.claim.source}): verdict {result.verdict}"]
    for seed, v in result.by_seed.items():
        lines.append(f"  seed {seed}: {v.label}; ours {v.ours}, 95 % CI {v.ci}; band {v.band}; "
                     f"paper {v.paper}; n = {v.n}. {v.reasons}")
    return "\n".join(lines)


def check_claim(check: claims.Check, claim_id: str, what: str) -> None:
    result = next(r for r in check.results if r.claim.id == claim_id)
    if what == "as_recorded":
        assert result.as_recorded, "\n".join(result.problems) + "\n" + describe(result)
    else:
        assert result.verdict == REPRODUCES, describe(result)
