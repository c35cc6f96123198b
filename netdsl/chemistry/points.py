"""The per-point chemistry steps shared among threads.

The drivers' point steps (``be_step``, ``trbdf2_step`` of ``_drivers_src.py``) are compiled
without the GIL and take a range of points, so contiguous blocks of a mesh's vertices run in
as many Python threads as numba may use (``numba.get_num_threads()``: 1 in a sweep's or
study's single-threaded workers). No parallel numba region: that would add seconds of compile
time to every network's drivers for a step that costs milliseconds.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numba

#: points per block at least: below 2·MIN_BLOCK points a step runs in the calling thread
#: (a block handed to a thread costs ~50 µs, a point of a small network ~2 µs)
MIN_BLOCK = 256

_pool: tuple[int, ThreadPoolExecutor | None] = (0, None)   # (workers, pool), made on first use


def over_points(step, n: int, *args) -> int:
    """`step(*args, lo, hi)` over the points 0..n-1 in blocks, one per thread; the first
    failing point it reports (over the blocks in order), or -1."""
    k = max(1, min(numba.get_num_threads(), n // MIN_BLOCK))
    if k == 1:
        return step(*args, 0, n)
    global _pool
    if _pool[0] < k - 1:
        if _pool[1] is not None:
            _pool[1].shutdown(wait=False)
        _pool = (k - 1, ThreadPoolExecutor(max_workers=k - 1, thread_name_prefix="netdsl-points"))
    bounds = [b * n // k for b in range(k + 1)]
    others = [_pool[1].submit(step, *args, bounds[b], bounds[b + 1]) for b in range(1, k)]
    failed = [step(*args, bounds[0], bounds[1])] + [f.result() for f in others]
    return next((f for f in failed if f >= 0), -1)
