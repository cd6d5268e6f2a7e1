"""Threads and processes: the GIL is released during compute, ``n_jobs`` is a pool for the
call only, pickled estimators work in ``multiprocessing`` workers, and the package is safe to
use after ``fork``."""

from __future__ import annotations

import multiprocessing as mp
import os
import pickle
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from gkpca import GreedyKernelPCADenoiser, KernelPCADenoiser, PCADenoiser

RNG = np.random.default_rng(0)
X_TRAIN = RNG.normal(size=(300, 30))
# tol=0 keeps every pose iterating (to max_iter or an exact fixed point): a call that lasts.
SLOW = {"n_components": 10, "tol": 0.0, "max_iter": 100}


def slow(make):
    """``SLOW`` for ``make``: the greedy estimator's pre-image tolerance is ``preimage_tol``."""
    if make is GreedyKernelPCADenoiser:
        return {**{k: v for k, v in SLOW.items() if k != "tol"}, "preimage_tol": 0.0}
    return SLOW


def big_input(n: int = 2000) -> np.ndarray:
    rng = np.random.default_rng(1)
    return X_TRAIN[rng.integers(0, len(X_TRAIN), n)] + rng.normal(scale=0.3, size=(n, 30))


def test_another_thread_runs_while_one_denoises():
    est = KernelPCADenoiser(n_jobs=1, **SLOW).fit(X_TRAIN)
    Y = big_input()
    entering = threading.Event()
    span: list[float] = []

    def work():
        entering.set()
        t0 = time.perf_counter()
        est.denoise(Y)
        span.extend([t0, time.perf_counter()])

    t = threading.Thread(target=work)
    t.start()
    entering.wait()
    ticks = []
    while t.is_alive():  # needs the GIL: advances only while the worker does not hold it
        ticks.append(time.perf_counter())
    t.join()
    t0, t1 = span
    assert t1 - t0 > 0.05, f"the call was too short to tell ({t1 - t0:.3f} s)"
    inside = [t0] + [x for x in ticks if t0 < x < t1] + [t1]
    gap = max(b - a for a, b in zip(inside[:-1], inside[1:], strict=True))
    # Holding the GIL, the worker would stop this loop for the whole call (one long gap);
    # released, the loop keeps running beside it.
    assert gap < 0.5 * (t1 - t0), f"this thread stood still {gap:.3f} s of {t1 - t0:.3f} s"


@pytest.mark.parametrize("make", [KernelPCADenoiser, GreedyKernelPCADenoiser])
def test_two_threads_denoise_at_once(make):
    est = make(n_jobs=1, **slow(make)).fit(X_TRAIN)
    n = 2000
    while True:  # grow the input until one call is long enough to tell a lag from noise
        Y = big_input(n)
        t = time.perf_counter()
        want = est.denoise(Y)
        single = time.perf_counter() - t
        if single > 0.2 or n >= 64000:
            break
        n *= 2
    barrier = threading.Barrier(2)
    starts: dict[int, float] = {}
    out: dict[int, np.ndarray] = {}

    def work(i):
        barrier.wait()
        starts[i] = time.perf_counter()
        out[i] = est.denoise(Y)

    threads = [threading.Thread(target=work, args=(i,)) for i in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    # With the GIL held through a call, the second thread could start its call only once the
    # first one's had returned, a whole call later; released, both start together.
    lag = abs(starts[0] - starts[1])
    assert single > 0.05, f"the call was too short to tell ({single:.3f} s)"
    assert lag < 0.5 * single, f"the second call started {lag:.3f} s after the first ({single:.3f})"
    for i in range(2):  # and concurrency did not change the results
        np.testing.assert_array_equal(out[i], want)


def _tasks() -> int:
    return len(os.listdir("/proc/self/task"))


def _settled_tasks(timeout: float = 10.0) -> int:
    """The thread count once the pools of earlier calls have finished exiting."""
    deadline = time.monotonic() + timeout
    last, same = _tasks(), 0
    while same < 5 and time.monotonic() < deadline:
        time.sleep(0.05)
        n = _tasks()
        same = same + 1 if n == last else 0
        last = n
    return last


def _peak_threads(est):
    """Threads of this process before and at most during one large ``denoise`` call."""
    Y = big_input()
    go = threading.Event()

    def work():
        go.wait()
        est.denoise(Y)

    t = threading.Thread(target=work)
    t.start()
    base = _settled_tasks()
    go.set()
    peak = base
    while t.is_alive():
        peak = max(peak, _tasks())
    t.join()
    return base, peak


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")
def test_n_jobs_is_bounded_by_the_cores():
    est = KernelPCADenoiser(n_jobs=10**6, **SLOW).fit(X_TRAIN)
    base, peak = _peak_threads(est)
    cores = os.cpu_count() or 1
    assert peak <= base + cores + 1, f"{peak - base} threads for n_jobs=10**6 on {cores} cores"


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux /proc")
def test_n_jobs_is_a_pool_for_the_call_only():
    # the engine bounds a pool by the cores (test_n_jobs_is_bounded_by_the_cores)
    want = min(3, len(os.sched_getaffinity(0)))
    est = KernelPCADenoiser(n_jobs=want, **SLOW).fit(X_TRAIN)
    base, peak = _peak_threads(est)
    assert peak >= base + want, f"{peak} threads at most, {base} before: no pool of {want}"
    deadline = time.monotonic() + 10
    while _tasks() > base and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _tasks() <= base, "the call's pool outlived it"
    # The results do not depend on the thread count.
    Y = big_input()[:300]
    ref = est.denoise(Y)
    for n_jobs in (1, 2, None):
        est.set_params(n_jobs=n_jobs)
        np.testing.assert_array_equal(est.denoise(Y), ref)


def _denoise_pickled(args):
    blob, chunk = args
    return pickle.loads(blob).denoise(chunk)


def _denoise_in_child(args):
    est, Y, n_jobs = args
    est.set_params(n_jobs=n_jobs)
    return est.denoise(Y)


FORK = pytest.mark.skipif(
    "fork" not in mp.get_all_start_methods() or sys.platform == "darwin",
    reason="needs the fork start method",
)


@FORK
@pytest.mark.parametrize(
    "make",
    [
        lambda: PCADenoiser(n_components=5),
        lambda: KernelPCADenoiser(n_components=8),
        lambda: GreedyKernelPCADenoiser(n_components=8, random_state=0),
    ],
)
def test_pickled_estimators_in_a_fork_pool(make):
    est = make().fit(X_TRAIN)
    Y = big_input(400)
    chunks = np.array_split(Y, 4)
    # The parent uses its global pool before forking. (Compared chunk by chunk: the rows
    # de-noised together share GEMM blocks, which may change the last bit.)
    want = [est.denoise(c) for c in chunks]
    blob = pickle.dumps(est)
    ctx = mp.get_context("fork")
    with ctx.Pool(2) as pool:
        parts = pool.map_async(_denoise_pickled, [(blob, c) for c in chunks]).get(timeout=120)
    for got, ref in zip(parts, want, strict=True):
        np.testing.assert_array_equal(got, ref)


@FORK
@pytest.mark.parametrize("n_jobs", [2, None])
def test_denoise_after_fork(n_jobs):
    est = KernelPCADenoiser(n_components=8, n_jobs=None).fit(X_TRAIN)
    Y = big_input(600)
    want = est.denoise(Y)  # starts the parent's global thread pool
    ctx = mp.get_context("fork")
    with ctx.Pool(1) as pool:
        # The estimator is inherited through fork and pickled as an argument as well.
        got = pool.apply_async(_denoise_in_child, ((est, Y, n_jobs),)).get(timeout=120)
    np.testing.assert_array_equal(got, want)
