"""Tables 2 and 3 of Engel et al. on the full engel2014 grid: one test per claim.

A claim whose status is ``deviates`` is a strict xfail: if it starts to hold again the suite
fails until claims.toml is updated.
"""

import pytest

from bench import claims

PAPER = "engel2014"
CLAIMS = claims.load_claims(PAPER).claims


def _param(claim):
    marks = [pytest.mark.claims]
    if claim.status == "deviates":
        marks.append(pytest.mark.xfail(strict=True, reason=claim.deviation))
    return pytest.param(claim.id, marks=marks, id=claim.id)


@pytest.mark.parametrize("claim_id", [_param(c) for c in CLAIMS])
def test_claim(paper_verdicts, claim_id):
    v = paper_verdicts(PAPER)[claim_id]
    assert v.holds, (f"{claim_id} ({v.claim.source}): ours {v.ours}, 95 % CI {v.ci}; "
                     f"paper {v.paper}; tolerance {v.tolerance}. {v.detail}")
