"""The results store: cell folders, atomic writes, locks, provenance, verification and repair."""


_PUBLIC = ("load", "load_trajectories")


def __getattr__(name: str):
    # ``bench.store.load`` without importing pandas and pyarrow for the store's small modules
    # (atomic writes, locks), which most commands import and many never read a table with.
    if name in _PUBLIC:
        from bench.store import results
        return getattr(results, name)
    raise AttributeError(f"module 'bench.store' has no attribute {name!r}")
