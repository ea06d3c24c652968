"""``python -m bench.perf``: see :mod:`bench.perf.measure`."""

from bench.perf.measure import main

raise SystemExit(main())
