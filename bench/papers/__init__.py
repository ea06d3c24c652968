"""The project's own papers, one package each (registered in ``pyproject.toml``'s
``rewardlab.papers`` group; :mod:`bench.plan.catalog` says what a paper's folder holds)."""
