"""Planning: grid files to cells, the seed tree, code fingerprints, plugin and paper lookup."""
