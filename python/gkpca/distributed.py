"""Exact greedy selection on a Dask cluster, for training sets larger than one machine holds.

The N training frames are split into shards of consecutive rows, one Dask *actor* per shard
(``pip install gkpca[dask]``). Each actor keeps its rows, their residuals and their rows of the
pivoted Cholesky factor in the engine (``gkpca._core.SelectShard``; memory ``8 · n_shard · M``
bytes for the factor). At every step the client combines the shards' chunk statistics in global
row order, takes the pivot (the largest residual, lowest index on ties) and broadcasts its row
(pose, factor row, residual) to every shard, which computes its part of the new factor column
and updates its residuals. Each row goes through the engine's own arithmetic, the same
operations in the same order as :func:`gkpca.greedy_select`, so the picks (and the factor) are
bit-identical; the shards start at multiples of ``_core.SHARD_CHUNK`` rows, so the residual
curves are too. The kernel PCA of the M selected frames then runs on the client.

``GreedyKernelPCADenoiser.fit`` calls :func:`fit_greedy` when given a Dask array or a list of
motion files (read by the workers).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import _core
from ._base import MEDIAN_SAMPLE, check_choice, check_int, check_n_jobs, median_distance
from ._estimators import DEFAULT_COMPONENTS, EIGEN_SOLVERS, check_kernel
from ._selection import GreedySelection, _selection_kwargs
from .exceptions import InputError

__all__ = ["ShardActor", "greedy_select_distributed", "fit_greedy", "is_distributed_input"]


def _peak_rss_bytes() -> int:
    """This process's peak resident set (VmHWM), in bytes (0 where /proc is missing)."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def _stats_tuple(s: Any) -> tuple[NDArray[Any], ...]:
    return tuple(np.asarray(a) for a in s)


class ShardActor:
    """One shard of a distributed selection, living on a Dask worker (as an actor)."""

    def __init__(self, x: Any, start: int, capacity: int, kernel_kw: dict[str, Any]) -> None:
        A = np.ascontiguousarray(np.asarray(x, dtype=np.float64))
        self.shard = _core.SelectShard(A, int(start), int(capacity), **kernel_kw)
        self.start = int(start)
        self.n = int(A.shape[0])
        del A

    def diag_max(self) -> float:
        return float(self.shard.diag_max())

    def set_rank_tol(self, rank_tol: float) -> Any:
        self.shard.set_rank_tol(float(rank_tol))
        return self._report(self.shard.stats())

    def _report(self, stats: Any) -> Any:
        s = _stats_tuple(stats)
        # The row of this shard's largest residual: the next pivot if it is the global one.
        k = int(np.argmax(s[0])) if len(s[0]) else -1
        cand = None
        if k >= 0 and s[1][k] >= 0:
            cand = self.shard.row(int(s[1][k]))
        return s, cand

    def step(self, pivot: dict[str, Any]) -> Any:
        stats = self.shard.step(
            int(pivot["index"]),
            np.ascontiguousarray(pivot["x"], dtype=np.float64),
            float(pivot["sq"]),
            np.ascontiguousarray(pivot["factor"], dtype=np.float64),
            float(pivot["residual"]),
        )
        return self._report(stats)

    def residuals(self) -> NDArray[np.float64]:
        return np.asarray(self.shard.residuals())

    def factor(self) -> NDArray[np.float64]:
        return np.asarray(self.shard.factor())

    def rows(self, indices: Sequence[int]) -> NDArray[np.float64]:
        return np.array([self.shard.row(int(i))["x"] for i in indices])

    def memory(self) -> dict[str, int]:
        return {"peak_rss": _peak_rss_bytes(), "shard_bytes": int(self.shard.memory_bytes())}


# --------------------------------------------------------------------------- inputs
def is_distributed_input(X: Any) -> bool:
    """Whether ``X`` is a Dask array or a list of motion-file paths (not an in-memory array)."""
    mod = type(X).__module__ or ""
    if mod.startswith("dask."):
        return True
    if isinstance(X, (list, tuple)) and X and all(isinstance(v, (str, os.PathLike)) for v in X):
        return True
    return False


def _client(client: Any) -> Any:
    try:
        from distributed import get_client
    except ImportError:
        raise ImportError(
            "distributed training needs Dask: pip install 'gkpca[dask]' (dask[distributed])"
        ) from None
    return client if client is not None else get_client()


def _load_poses(path: str, asf: str | None, drop: Any) -> NDArray[np.float64]:
    from . import mocap

    return np.ascontiguousarray(
        mocap.load(path, skeleton=asf, drop_reference_frame=drop).poses, dtype=np.float64
    )


def _block_rows(block: NDArray[np.float64], indices: NDArray[np.int64]) -> NDArray[np.float64]:
    return np.asarray(block)[indices]


def _concat_slice(parts: Sequence[NDArray[np.float64]], lo: int, hi: int) -> NDArray[np.float64]:
    """Rows ``lo..hi`` of the parts joined end to end (a shard built from whole files)."""
    out, start = [], 0
    for p in parts:
        n = p.shape[0]
        a, b = max(lo - start, 0), min(hi - start, n)
        if a < b:
            out.append(p[a:b])
        start += n
    return np.ascontiguousarray(np.concatenate(out))


def _blocks(
    client: Any, X: Any, n_shards: int | None, asf: str | None, drop: Any
) -> tuple[list[Any], list[int], int, int]:
    """Futures of the shards' row blocks on the workers, their first rows, N and d."""
    from ._core import SHARD_CHUNK

    workers = sorted(client.scheduler_info()["workers"])
    k = n_shards or max(len(workers), 1)
    if isinstance(X, (list, tuple)):
        # Files: each read by a worker; shards are then cut from the joined frames there.
        files = [os.fspath(f) for f in X]
        parts = [
            client.submit(_load_poses, f, asf, drop, pure=False, workers=workers[i % len(workers)])
            for i, f in enumerate(files)
        ]
        shapes = client.gather([client.submit(np.shape, p) for p in parts])
        widths = {s[1] for s in shapes}
        if len(widths) != 1:
            raise InputError(f"the training files give poses of different sizes {sorted(widths)}")
        n, d = sum(s[0] for s in shapes), widths.pop()
        bounds = _bounds(n, k, SHARD_CHUNK)
        offs = np.concatenate([[0], np.cumsum([s[0] for s in shapes])]).astype(int)
        blocks = []
        for lo, hi in zip(bounds[:-1], bounds[1:], strict=True):
            # Only the files overlapping rows lo..hi travel to the shard's worker.
            ks = [k for k in range(len(parts)) if offs[k] < hi and offs[k + 1] > lo]
            base = int(offs[ks[0]])
            blocks.append(
                client.submit(
                    _concat_slice, [parts[k] for k in ks], lo - base, hi - base, pure=False
                )
            )
        return blocks, bounds[:-1], n, d
    if X.ndim != 2:
        raise InputError(f"X must be 2-D (frames x values), got shape {X.shape}")
    n, d = int(X.shape[0]), int(X.shape[1])
    bounds = _bounds(n, k, SHARD_CHUNK)
    Xr = X.astype(np.float64).rechunk((tuple(np.diff(bounds).tolist()), (d,)))
    blocks = client.compute(list(Xr.to_delayed()[:, 0]))
    return blocks, bounds[:-1], n, d


def _bounds(n: int, k: int, chunk: int) -> list[int]:
    """Shard boundaries: ``k`` shards (fewer for small N), each a multiple of ``chunk`` rows
    but the last."""
    per = max(1, -(-n // max(k, 1)))
    per = -(-per // chunk) * chunk
    b = list(range(0, n, per)) + [n]
    return b


# --------------------------------------------------------------------------- selection
def greedy_select_distributed(
    X: Any,
    sigma: float | None = None,
    *,
    n_basis: int | None = None,
    fraction: float | None = 0.3,
    tol: float | None = None,
    tol_mean: float | None = None,
    kernel: str = "gaussian",
    degree: int = 3,
    gamma: float = 1.0,
    coef0: float = 1.0,
    client: Any = None,
    n_shards: int | None = None,
    asf: str | None = None,
    drop_reference_frame: Any = "auto",
    return_memory: bool = False,
) -> Any:
    """:func:`gkpca.greedy_select` (``selection="greedy"``) with the frames spread over a Dask
    cluster: the same picks, in the same order, bit for bit.

    Parameters
    ----------
    X : dask array (N × d), or a list of motion files (read by the workers, joined in order)
    sigma, n_basis, fraction, tol, tol_mean, kernel, degree, gamma, coef0 :
        As in :func:`gkpca.greedy_select` (``sigma=None``: the median distance of the same
        evenly spaced rows the single-machine default uses).
    client : dask.distributed.Client or None
        ``None``: the current client.
    n_shards : int or None
        Shards (actors); default one per worker.
    return_memory : bool
        Also return each worker's peak resident memory (``memory`` attribute of the result).

    Returns
    -------
    GreedySelection
        With ``factor=None``; ``x_basis`` (the selected frames) and, with ``return_memory``,
        ``memory`` (one dict per shard: ``peak_rss``, ``shard_bytes``) set as attributes.
    """
    cl = _client(client)
    blocks, starts, n, d = _blocks(cl, X, n_shards, asf, drop_reference_frame)
    skw = _selection_kwargs(
        n,
        n_basis=n_basis,
        fraction=fraction,
        tol=tol,
        tol_mean=tol_mean,
        selection="greedy",
        lookahead=10,
        random_state=0,
    )
    m_cap = _core.select_count_limit(n, skw["n_basis"], skw["fraction"])
    if sigma is None:
        idx = np.arange(n)
        if n > MEDIAN_SAMPLE:
            idx = np.linspace(0, n - 1, MEDIAN_SAMPLE).astype(np.int64)
        sigma = median_distance(_gather_rows(cl, blocks, starts, idx))
    kw = _kernel_kwargs(sigma, kernel, degree, gamma, coef0)
    workers = sorted(cl.scheduler_info()["workers"])
    actors = []
    for i, (b, s) in enumerate(zip(blocks, starts, strict=True)):
        w = workers[i % len(workers)]
        actors.append(cl.submit(ShardActor, b, s, m_cap, kw, actor=True, workers=[w], pure=False))
    actors = [a.result() for a in actors]
    del blocks
    dmax = max(a.diag_max().result() for a in actors)
    rank_tol = _core.RANK_RTOL * dmax
    reports = [f.result() for f in [a.set_rank_tol(rank_tol) for a in actors]]
    indices: list[int] = []
    means: list[float] = []
    maxes: list[float] = []
    xs: list[NDArray[np.float64]] = []
    stop = "exhausted"
    rules = {k: skw[k] for k in ("n_basis", "fraction", "tol", "tol_mean")}
    while True:
        mx, am, _, _ = _combine(reports)
        if not mx > rank_tol:
            stop = "exhausted"
            break
        pivot = next(c for _, c in reports if c is not None and int(c["index"]) == am)
        reports = [f.result() for f in [a.step(pivot) for a in actors]]
        mx, _, total, _ = _combine(reports)
        mean = total / n
        indices.append(am)
        xs.append(np.asarray(pivot["x"]))
        means.append(mean)
        maxes.append(mx)
        rule = _core.select_stop(n, len(indices), mx, mean, **rules)
        if rule is not None:
            stop = rule
            break
    residuals = np.concatenate([f.result() for f in [a.residuals() for a in actors]])
    memory = [f.result() for f in [a.memory() for a in actors]] if return_memory else None
    sel = GreedySelection(
        indices=np.asarray(indices, dtype=np.int64),
        residual_mean=np.asarray(means, dtype=np.float64),
        residual_max=np.asarray(maxes, dtype=np.float64),
        residuals=residuals,
        stop=stop,
        sigma=float(kw["sigma"]),
        factor=None,
    )
    object.__setattr__(sel, "x_basis", np.array(xs).reshape(len(xs), d))
    object.__setattr__(sel, "memory", memory)
    return sel


def _kernel_kwargs(sigma: Any, kernel: Any, degree: Any, gamma: Any, coef0: Any) -> dict[str, Any]:
    """The validated kernel parameters, as the estimators pass them to the engine."""
    return check_kernel(None, sigma=sigma, kernel=kernel, degree=degree, gamma=gamma, coef0=coef0)


def _combine(reports: Sequence[Any]) -> tuple[float, int, float, float]:
    cat = [np.concatenate([r[0][j] for r in reports]) for j in range(4)]
    mx, am, s, ws = _core.combine_stats(
        cat[0].astype(np.float64),
        cat[1].astype(np.int64),
        cat[2].astype(np.float64),
        cat[3].astype(np.float64),
    )
    return float(mx), int(am), float(s), float(ws)


def _gather_rows(
    client: Any, blocks: Sequence[Any], starts: Sequence[int], idx: NDArray[np.int64]
) -> NDArray[np.float64]:
    bounds = list(starts)
    out = []
    for k, b in enumerate(blocks):
        lo = bounds[k]
        hi = bounds[k + 1] if k + 1 < len(bounds) else None
        sel = idx[(idx >= lo) & ((idx < hi) if hi is not None else True)] - lo
        if sel.size:
            out.append(client.submit(_block_rows, b, sel, pure=False))
    return np.concatenate(client.gather(out))


# --------------------------------------------------------------------------- fit
def fit_greedy(est: Any, X: Any, client: Any = None) -> Any:
    """``GreedyKernelPCADenoiser.fit`` on a Dask array or a list of motion files: distributed
    selection, then the kernel PCA of the selected frames on the client."""
    if int(getattr(est, "window", 1)) != 1:
        raise InputError("distributed fit supports window=1 only")
    if est.basis != "subset":
        raise InputError(f"distributed fit supports basis='subset' only, got {est.basis!r}")
    if est.selection != "greedy":
        raise InputError(f"distributed fit supports selection='greedy' only, got {est.selection!r}")
    solver = check_choice(est.eigen_solver, "eigen_solver", EIGEN_SOLVERS)
    est._preimage_kwargs()
    est._method_kwargs()
    est._learned_key()
    sel = greedy_select_distributed(
        X,
        est.sigma,
        n_basis=est.n_basis,
        fraction=est.fraction,
        tol=est._selection_tol(),
        tol_mean=est.tol_mean,
        kernel=est.kernel,
        degree=est.degree,
        gamma=est.gamma,
        coef0=est.coef0,
        client=client,
    )
    m = len(sel.indices)
    if m == 0:
        raise InputError("no frame was selected: every k(x, x) is 0")
    k = None if est.n_components is None else check_int(est.n_components, "n_components", 1, m)
    kw = _kernel_kwargs(sel.sigma, est.kernel, est.degree, est.gamma, est.coef0)
    model = _core.GreedyKpcaModel.fit_subset(
        np.ascontiguousarray(sel.x_basis),
        sel.indices,
        sel.residual_mean,
        sel.residual_max,
        sel.stop,
        k,
        DEFAULT_COMPONENTS,
        eigen_solver=solver,
        n_jobs=check_n_jobs(est.n_jobs),
        **kw,
    )
    skw = _selection_kwargs(
        int(sel.residuals.shape[0]),
        n_basis=est.n_basis,
        fraction=est.fraction,
        tol=est._selection_tol(),
        tol_mean=est.tol_mean,
        selection="greedy",
        lookahead=est.lookahead,
        random_state=est.random_state,
    )
    est.seed_ = int(skw["seed"])
    est._set_window(1, int(sel.x_basis.shape[1]))
    est._set_model(model, kw)
    est._prepare_preimage()
    return est
