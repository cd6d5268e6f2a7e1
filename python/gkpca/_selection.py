"""The greedy selection's parameters and its result type, below both the estimator
(``_greedy``) and the distributed selection (``distributed``) that use them.

``_greedy`` dispatches a Dask array or a list of files to :mod:`gkpca.distributed`, which
checks the same selection parameters and returns the same :class:`GreedySelection`: both take
them from here, so ``distributed`` does not import the estimator's module back.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ._base import Integer, Options, Real, Seed, check_params

SELECTIONS = ("greedy", "lookahead", "rpcholesky", "uniform")
BASES = ("subset", "nystrom")

#: The selection's parameters (``tol``: the largest residual that stops it).
SELECTION_CONSTRAINTS: dict[str, list[Any]] = {
    "selection": [Options(SELECTIONS)],
    "lookahead": [Integer(2)],
    "n_basis": [None, Integer(1, "n_samples")],
    "fraction": [None, Real(positive=True, high=1.0)],
    "tol": [None, Real()],
    "tol_mean": [None, Real()],
    "random_state": [Seed()],
}


@dataclass(frozen=True)
class GreedySelection:
    """The result of :func:`greedy_select`.

    Attributes
    ----------
    indices : ndarray of int64, shape (M,)
        Selected frames, in selection order.
    residual_mean : ndarray of shape (M,)
        Mean feature-space residual ``eps_MS`` (the seed's eqs. 7 and 9) after each step.
    residual_max : ndarray of shape (M,)
        Largest residual after each step.
    residuals : ndarray of shape (N,)
        Final residual ``|Phi(x_i) - P Phi(x_i)|^2`` of every frame (0 for selected frames).
    stop : str
        What stopped the selection: "count" (``n_basis``/``fraction``), "tol", "tol_mean" or
        "exhausted" (every frame lies in the span of the selected ones).
    sigma : float
        The Gaussian width used.
    factor : ndarray of shape (N, M) or None
        The pivoted Cholesky factor ``G`` (``G G^T`` approximates the kernel matrix), if asked.

    Examples
    --------
    >>> import numpy as np
    >>> from gkpca import greedy_select
    >>> X = np.random.default_rng(0).normal(size=(50, 3))
    >>> s = greedy_select(X, sigma=1.0, n_basis=5)
    >>> s.indices.shape, s.stop
    ((5,), 'count')
    """

    indices: NDArray[np.int64]
    residual_mean: NDArray[np.float64]
    residual_max: NDArray[np.float64]
    residuals: NDArray[np.float64]
    stop: str
    sigma: float
    factor: NDArray[np.float64] | None = None


def _selection_kwargs(
    n: int,
    *,
    n_basis: Any,
    fraction: Any,
    tol: Any,
    tol_mean: Any,
    selection: Any,
    lookahead: Any,
    random_state: Any,
) -> dict[str, Any]:
    """Check the selection parameters (InputError naming the bad one) and draw the seed."""
    values = {
        "selection": selection,
        "lookahead": lookahead,
        "n_basis": n_basis,
        "fraction": fraction,
        "tol": tol,
        "tol_mean": tol_mean,
        "random_state": random_state,
    }
    return _selection_args(check_params(SELECTION_CONSTRAINTS, values, n_samples=n))


def _selection_args(checked: dict[str, Any]) -> dict[str, Any]:
    """The engine's selection arguments from checked values (``SELECTION_CONSTRAINTS``)."""
    nb = checked["n_basis"]
    return {
        "selection": checked["selection"],
        "lookahead": checked["lookahead"],
        "n_basis": nb,
        "fraction": None if nb is not None else checked["fraction"],
        "tol": checked["tol"],
        "tol_mean": checked["tol_mean"],
        "seed": _seed(checked["random_state"]),
    }


def _seed(random_state: Any) -> int:
    """A 64-bit seed: an int as given; ``None`` draws one from NumPy's global generator (so
    ``np.random.seed`` makes it reproducible); a ``np.random.Generator`` draws from it."""
    if random_state is None:
        return int(np.random.randint(0, 2**63 - 1, dtype=np.int64))  # noqa: NPY002 (global, as sklearn)
    if isinstance(random_state, np.random.Generator):
        return int(random_state.integers(0, 2**63 - 1))
    if isinstance(random_state, np.random.RandomState):
        return int(random_state.randint(0, 2**63 - 1, dtype=np.int64))
    return int(Seed().check(random_state, "random_state", {}))
