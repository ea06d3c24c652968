"""Tables 2 and 3 of Engel et al. on the full engel2014 grid: one test per claim.

A claim whose status is ``deviates`` is a strict xfail: if it starts to hold again the suite
fails until claims.toml is updated.
"""

import pytest
from claim_params import check_claim, claim_params


@pytest.mark.parametrize("claim_id", claim_params("engel2014"))
def test_claim(paper_verdicts, claim_id):
    check_claim(paper_verdicts("engel2014"), claim_id)
