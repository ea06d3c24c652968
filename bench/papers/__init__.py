"""Papers as plugins: one folder per paper (grid.toml, claims.toml, its module)."""
