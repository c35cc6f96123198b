"""netdsl.chemistry.points: a point step runs over contiguous blocks of the points, one per
thread, covering every point once, and reports the first failing point over the blocks; the
threaded TR-BDF2 step gives the single-threaded numbers exactly."""

import numba
import numpy as np
import pytest

from netdsl.chemistry import points
from netdsl.errors import SolverError


def test_blocks_cover_every_point_once_and_the_first_failure_wins(monkeypatch):
    monkeypatch.setattr(numba, "get_num_threads", lambda: 3)
    seen = []

    def step(out, fail_from, lo, hi):
        seen.append((lo, hi))
        out[lo:hi] += 1
        bad = [i for i in range(lo, hi) if i >= fail_from]
        return bad[0] if bad else -1

    n = 3 * points.MIN_BLOCK + 5
    out = np.zeros(n)
    assert points.over_points(step, n, out, n) == -1
    assert sorted(seen) == [(0, 257), (257, 515), (515, n)] and (out == 1).all()
    assert points.over_points(step, n, out, 300) == 300          # block 2's first, not block 3's
    assert points.over_points(step, 100, out, 50) == 50           # few points: one block
    assert seen[-1] == (0, 100)


def test_threaded_trbdf2_matches_one_thread(monkeypatch, compiled):
    from netdsl.chemistry.trbdf2 import trbdf2_points

    cs = compiled("aneurysm")
    rng = np.random.default_rng(2)
    c0 = rng.random((1000, cs.ns))
    fields = np.full((1000, cs.nf), 0.5)
    threaded = trbdf2_points(cs, c0, fields, fields, fields, None, 0.1)
    monkeypatch.setattr(numba, "get_num_threads", lambda: 1)
    single = trbdf2_points(cs, c0, fields, fields, fields, None, 0.1)
    for a, b in zip(threaded, single):
        assert np.array_equal(a, b)
    monkeypatch.undo()
    c0[700] = np.nan                                   # a point in the second block fails
    with pytest.raises(SolverError, match="at point 700"):
        trbdf2_points(cs, c0, fields, fields, fields, None, 0.1)
