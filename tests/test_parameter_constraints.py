"""Parameters are checked once, against one table per estimator (``_parameter_constraints``):
at fit, and again only after ``set_params`` changed one; one meaning per parameter name."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

import gkpca
from gkpca import _base
from gkpca.exceptions import InputError

X = np.random.default_rng(0).normal(size=(60, 3))
ESTIMATORS = [gkpca.PCADenoiser, gkpca.KernelPCADenoiser, gkpca.GreedyKernelPCADenoiser]


@pytest.mark.parametrize("cls", ESTIMATORS)
def test_table_names_every_parameter_of_the_signature(cls):
    assert set(cls._parameter_constraints) == set(cls().get_params())


def _count_checks(monkeypatch):
    calls = []
    real = _base.check_params

    def counting(table, values, names=None, **bounds):
        calls.append(list(table) if names is None else list(names))
        return real(table, values, names, **bounds)

    monkeypatch.setattr(_base, "check_params", counting)
    return calls


@pytest.mark.parametrize("cls", [gkpca.KernelPCADenoiser, gkpca.GreedyKernelPCADenoiser])
@pytest.mark.parametrize("window", [1, 3])
def test_denoise_does_not_check_parameters_again(monkeypatch, cls, window):
    est = (
        cls(n_components=4, window=window, random_state=0)
        if cls is not gkpca.KernelPCADenoiser
        else cls(n_components=4, window=window)
    )
    calls = _count_checks(monkeypatch)
    est.fit(X)
    assert len(calls) == 1  # the whole table, once
    calls.clear()
    for _ in range(3):
        est.denoise(X[:20])
        est.transform(X[:20])
    assert calls == []


def test_set_params_after_fit_is_checked_once_and_used(monkeypatch):
    est = gkpca.KernelPCADenoiser(n_components=4, sigma=1.0).fit(X)
    calls = _count_checks(monkeypatch)
    est.set_params(preimage_lambda=1e9)  # a huge penalty returns the noisy pose
    for _ in range(2):
        Z = est.denoise(X[:10])
    np.testing.assert_allclose(Z, X[:10], atol=1e-6)
    assert len(calls) == 1
    est.set_params(max_iter=0)
    with pytest.raises(InputError, match=r"max_iter must be >= 1, got 0"):
        est.denoise(X[:10])


def test_greedy_select_checks_kernel_arguments_without_an_estimator(monkeypatch):
    def refuse(*a, **k):
        raise AssertionError("greedy_select built a KernelPCADenoiser")

    monkeypatch.setattr(gkpca.KernelPCADenoiser, "__init__", refuse)
    assert gkpca.greedy_select(X, sigma=1.0, n_basis=5).indices.size == 5
    with pytest.raises(InputError, match="gamma must be finite and > 0"):
        gkpca.greedy_select(X, sigma=1.0, gamma=-1.0)
    with pytest.raises(InputError, match="kernel must be one of"):
        gkpca.greedy_select(X, kernel="cosine")


def test_selection_tol_stops_the_selection_and_tol_is_its_deprecated_name():
    new = gkpca.GreedyKernelPCADenoiser(fraction=1.0, selection_tol=0.5, random_state=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        new.fit(X)
    assert new.stop_ == "tol" and new.residual_max_[-1] <= 0.5
    old = gkpca.GreedyKernelPCADenoiser(fraction=1.0, tol=0.5, random_state=0)
    with pytest.warns(FutureWarning, match="selection_tol"):
        old.fit(X)
    np.testing.assert_array_equal(old.basis_indices_, new.basis_indices_)
    np.testing.assert_array_equal(old.denoise(X), new.denoise(X))
    both = gkpca.GreedyKernelPCADenoiser(tol=0.5, selection_tol=0.1)
    with pytest.raises(InputError, match="selection_tol=0.1 and its old name tol=0.5"):
        both.fit(X)


def test_preimage_tol_is_the_step_tolerance_of_the_greedy_estimator():
    loose = gkpca.GreedyKernelPCADenoiser(n_components=4, preimage_tol=1e-1, random_state=0)
    tight = gkpca.GreedyKernelPCADenoiser(
        n_components=4, preimage_tol=0.0, max_iter=50, random_state=0
    )
    loose.fit(X).denoise(X + 0.3)
    tight.fit(X).denoise(X + 0.3)
    assert loose.denoise_info_.n_iter.max() < tight.denoise_info_.n_iter.max() == 50
    assert loose.denoise_info_.n_iter.sum() < tight.denoise_info_.n_iter.sum()


@pytest.mark.parametrize(
    ("table", "values", "message"),
    [
        ({"k": [None, _base.Integer(1, "n_samples")]}, {"k": 9}, r"k must be in \[1, 5\], got 9"),
        ({"k": [_base.Integer(1)]}, {"k": None}, r"k must be an integer, got None"),
        (
            {"f": [_base.Real(positive=True, high=1.0)]},
            {"f": 1.5},
            r"f must be in \(0, 1\], got 1.5",
        ),
        ({"f": [_base.Real()]}, {"f": float("nan")}, r"f must be finite and >= 0, got nan"),
        ({"s": [_base.Options(("a", "b"))]}, {"s": "c"}, r"s must be one of \('a', 'b'\), got 'c'"),
        ({"r": [_base.Seed()]}, {"r": 2**64}, r"r must be below 2\*\*64"),
        ({"j": [_base.Threads()]}, {"j": 0}, r"n_jobs must be >= 1, got 0"),
    ],
)
def test_table_checker_names_the_bad_parameter(table, values, message):
    with pytest.raises(InputError, match=message):
        _base.check_params(table, values, n_samples=5)


def test_table_checker_converts_and_allows_none():
    table = {"k": [None, _base.Integer(1)], "x": [_base.Real()], "j": [_base.Threads()]}
    out = _base.check_params(table, {"k": np.int64(3), "x": 2, "j": -1})
    assert out == {"k": 3, "x": 2.0, "j": None}
    assert type(out["k"]) is int and type(out["x"]) is float
    assert _base.check_params(table, {"k": None, "x": 0, "j": 2}) == {"k": None, "x": 0.0, "j": 2}
