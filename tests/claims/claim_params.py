"""One pytest parameter per claim of a paper; a ``deviates`` claim is a strict xfail."""

import pytest

from bench import claims


def claim_params(paper: str) -> list:
    params = []
    for claim in claims.load_claims(paper).claims:
        marks = [pytest.mark.claims]
        if claim.status == "deviates":
            marks.append(pytest.mark.xfail(strict=True, reason=claim.deviation))
        params.append(pytest.param(claim.id, marks=marks, id=claim.id))
    return params


def check_claim(verdicts: dict, claim_id: str) -> None:
    v = verdicts[claim_id]
    assert v.holds, (f"{claim_id} ({v.claim.source}): ours {v.ours}, 95 % CI {v.ci}; "
                     f"paper {v.paper}; tolerance {v.tolerance}. {v.detail}")
