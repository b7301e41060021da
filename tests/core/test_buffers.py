"""The pool of large arrays: handed out again only when nothing holds them, spares ahead."""
import gc
import time

import numpy as np

from drivefail_core import buffers
from drivefail_core.baselines import PreviousErrors, _segments
from drivefail_core.metrics import Ranking

N = buffers.MIN_BYTES // 4  # the smallest float32 array the pool serves


def test_small_arrays_come_from_malloc():
    pool = buffers.Pool()
    a = pool.empty(N - 1)
    assert a.shape == (N - 1,) and a.dtype == np.float32
    assert pool.fresh == 0 and pool.free_count(N - 1) == 0


def test_an_array_is_handed_out_again_only_once_nothing_holds_it():
    pool = buffers.Pool()
    a = pool.empty(N)
    a[:] = 1.0
    assert pool.fresh == 1 and pool.free_count(N) == 0
    b = pool.empty(N)  # `a` is held: a second array
    assert b is not a and pool.fresh == 2
    view = a[10:20]
    del a, b
    gc.collect()
    assert pool.free_count(N) == 1  # b is free; a is held through its view
    c = pool.empty(N)
    assert pool.fresh == 2 and not np.shares_memory(c, view)  # b's array again, never a's
    assert np.all(view == 1.0)


def test_a_view_keeps_its_array_out_of_the_pool():
    pool = buffers.Pool()
    a = pool.empty(N)
    a[:] = 7.0
    view = a[5:9]
    del a
    gc.collect()
    c = pool.empty(N)  # a fresh one: the only array is still held through its view
    assert not np.shares_memory(c, view)
    assert pool.fresh == 2
    del view, c
    gc.collect()
    assert pool.free_count(N) == 2
    d = pool.empty(N)
    assert pool.fresh == 2 and d.shape == (N,)


def test_an_array_made_read_only_comes_back_writable():
    pool = buffers.Pool()
    a = pool.empty(buffers.MIN_BYTES, bool)
    a.flags.writeable = False
    del a
    b = pool.empty(buffers.MIN_BYTES, bool)
    assert pool.fresh == 1 and b.flags.writeable
    b[:] = True


def test_without_spares_free_arrays_stay_within_the_byte_budget():
    pool = buffers.Pool(max_free_bytes=3 * N * 4)
    for k in range(8):  # eight sizes, each freed at once: a process without the refill thread
        pool.empty(N + k)
    pool.empty(N)
    kept = sum(pool.free_count(N + k) for k in range(8))
    assert kept <= 3


def test_other_sizes_and_dtypes_are_not_mixed():
    pool = buffers.Pool()
    a = pool.empty(N, np.float32)
    del a
    b = pool.empty(N, np.float64)
    c = pool.empty(N + 1, np.float32)
    assert b.dtype == np.float64 and len(c) == N + 1 and pool.fresh == 3


def test_spares_are_touched_ahead_and_free_ones_beyond_the_budget_handed_back():
    pool = buffers.Pool(spares=2, max_free_bytes=0, refill_after_s=0.0)
    pool.stock(N)
    assert pool.wait_stocked(30)
    assert pool.free_count(N) == 2 and pool.fresh == 0
    held = [pool.empty(N), pool.empty(N)]
    assert pool.fresh == 0  # both from the spares
    assert pool.wait_stocked(30) and pool.free_count(N) == 2  # refilled
    del held
    gc.collect()
    pool.stock(N)  # wakes the refill thread, which trims what lies free beyond the spares
    for _ in range(300):
        if pool.free_count(N) == 2:
            break
        time.sleep(0.01)
    assert pool.free_count(N) == 2


def test_ranking_sorts_and_persistence_come_from_the_pool_with_the_same_numbers():
    rng = np.random.default_rng(0)
    n = N + 5
    s = rng.random(n).astype(np.float32)
    r = Ranking(s)
    assert np.array_equal(r.sorted, np.sort(s))
    r2 = Ranking(s).prepare()
    assert np.array_equal(r2.sorted, np.sort(s))
    errs = PreviousErrors(rng.normal(0, 5, n), rng.normal(0, 5, n), rng.normal(30, 2, n),
                          rng.normal(30, 2, n), _segments(np.zeros(n, dtype=np.int64), n))
    first = errs.persistence(5.0, 2.0).copy()
    assert np.array_equal(errs.persistence(5.0, 2.0), first)
