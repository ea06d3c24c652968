"""Tables 2 and 3 of Engel et al. on the full engel2014 grid under both base seeds of its claims
file: each claim as recorded, and whether it reproduces (see claim_params)."""

import pytest
from claim_params import check_claim, claim_params


@pytest.mark.parametrize("claim_id, what", claim_params("engel2014"))
def test_claim(paper_check, claim_id, what):
    check_claim(paper_check("engel2014"), claim_id, what)
