"""bench.plan.catalog: the built-in grids by name and the papers of the rewardlab.papers group."""

from pathlib import Path

import pytest

from bench.plan import catalog
from bench.plan.grid import Grid, find_grid

BENCH = Path(__file__).parents[2] / "bench"


def test_every_built_in_grid_is_found_by_its_own_name():
    grids = catalog.grids()
    assert {"engel2014", "engel2014-ablations", "engel2014-sensitivity", "engel2014-oracle",
            "shaping", "smoke"} <= set(grids)
    # a study's name is <paper>-<folder>, and the file says the same name (its results folder)
    for name, path in grids.items():
        assert find_grid(name) == path
        assert Grid.load(name).name == name, path
    assert grids["smoke"] == BENCH / "grids" / "smoke" / "grid.toml"
    assert grids["engel2014-oracle"] == BENCH / "papers" / "engel2014" / "oracle" / "grid.toml"


def test_the_project_registers_its_papers_and_each_owns_its_grids():
    papers = catalog.papers()
    assert {"engel2014", "shaping"} <= set(papers)
    assert papers["engel2014"].folder == BENCH / "papers" / "engel2014"
    assert catalog.grid_owner("engel2014-sensitivity").name == "engel2014"
    assert catalog.grid_owner("smoke") is None


def test_an_unknown_paper_is_a_one_line_error_with_a_suggestion():
    with pytest.raises(catalog.CatalogError) as err:
        catalog.paper("engel2041")
    assert "engel2014" in str(err.value) and "\n" not in str(err.value)


def test_an_entry_point_naming_a_missing_package_names_the_paper_and_the_fix():
    with pytest.raises(catalog.CatalogError) as err:
        catalog._folder("lost", "no_such_package_for_rewardlab")
    text = str(err.value)
    assert "paper 'lost'" in text and "no_such_package_for_rewardlab" in text
    assert catalog.GROUP in text
