"""``python -m bench.perf.logs``: transforms/s of the Foxglove SDK's encoder and of the
column-wise one that the MCAP writer uses (:mod:`bench.logs.protobuf`), on one job's shape of
rows (25 experiments per time point, 20 000 rows)."""

from __future__ import annotations

import time

import numpy as np

from bench.logs.foxglove import link_frame
from bench.logs.protobuf import check, sdk_transforms_about_y, transforms_about_y


def main() -> None:
    check()
    n, per = 20_000, 25
    t_ns = np.arange(n, dtype=np.uint64) * np.uint64(20_000_000)
    phi = np.linspace(-np.pi, np.pi, n * per)
    children = [link_frame(i) for i in range(per)]
    m = 400  # the SDK path is slow: time fewer messages
    start = time.perf_counter()
    for i in range(m):
        sdk_transforms_about_y(int(t_ns[i]), "arm", children, phi[i * per:(i + 1) * per])
    sdk = m * per / (time.perf_counter() - start)
    start = time.perf_counter()
    transforms_about_y(t_ns, np.full(n, per), "arm", children, np.tile(np.arange(per), n), phi)
    ours = n * per / (time.perf_counter() - start)
    print(f"foxglove.FrameTransforms of {per} transforms: SDK objects + encode() "
          f"{sdk:,.0f} transforms/s, column-wise {ours:,.0f} transforms/s ({ours / sdk:.0f} x)")


if __name__ == "__main__":
    main()
