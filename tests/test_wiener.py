"""The multichannel Wiener smoother (``gkpca::temporal::wiener``, ``_core.WienerSmoother``)
and its candidates in ``MotionDenoiser``: every frame the linear least-squares estimate of the
clean pose from the noisy frames around it, with a clean motion's lagged covariances."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import gkpca
from gkpca import _core
from model_helpers import written_before


def _correlated(n: int, d: int, seed: int) -> np.ndarray:
    """A motion whose coordinates move together: 3 smooth latent signals (low-passed noise)
    mixed into ``d`` columns by a matrix fixed by ``seed`` and offset; the latent signals
    come from ``seed`` too."""
    rng = np.random.default_rng(seed)
    mix = np.random.default_rng(1234).normal(size=(3, d))
    z = rng.normal(size=(n + 40, 3))
    k = np.exp(-0.5 * (np.arange(-20, 21) / 6.0) ** 2)
    z = np.stack([np.convolve(z[:, i], k / k.sum() * 6.0, mode="valid") for i in range(3)], 1)
    return z[:n] @ mix + np.linspace(-1.0, 1.0, d)


def _oracle(X: np.ndarray, Y: np.ndarray, sd: np.ndarray, half: int) -> np.ndarray:
    """The smoother written out in NumPy: biased lagged covariances of ``X``, the window's
    block-Toeplitz covariance, ``np.linalg.solve`` and mirrored edges (``d c b a | a b c d``)."""
    n, d = X.shape
    mu = X.mean(axis=0)
    C = X - mu
    w = 2 * half + 1
    R = [C[: n - k].T @ C[k:] / n for k in range(w)]
    S = np.block([[R[j - i] if j >= i else R[i - j].T for j in range(w)] for i in range(w)])
    ridge = 1e-9 * np.trace(R[0]) / d
    G = np.linalg.solve(
        S + np.diag(np.tile(sd**2, w)) + ridge * np.eye(w * d), S[:, half * d :][:, :d]
    )
    P = np.pad(Y - mu, ((half, half), (0, 0)), mode="symmetric")
    windows = np.stack([P[t : t + w].reshape(-1) for t in range(Y.shape[0])])
    return mu + windows @ G


@settings(max_examples=25)
@given(
    st.integers(30, 200),
    st.integers(1, 6),
    st.integers(0, 3),
    st.integers(0, 2**32 - 1),
    st.floats(0.05, 1.0),
)
def test_smooth_matches_a_numpy_oracle(n, d, half, seed, level):
    X = _correlated(n, d, seed)
    Y = _correlated(n, d, seed + 1) + np.random.default_rng(seed).normal(0, level, (n, d))
    sd = np.full(d, level) * np.linspace(0.5, 1.5, d)
    w = _core.WienerSmoother.fit(X, max_lag=6)
    assert w.frames == n
    assert np.allclose(w.mean, X.mean(axis=0), atol=1e-12)
    C = X - X.mean(axis=0)
    for k in (0, 1, 6):
        assert np.allclose(w.autocov[k], C[: n - k].T @ C[k:] / n, atol=1e-10)
    Z = w.smooth(Y, sd, half)
    f = w.filter(sd, half)  # built once, applied to several motions: the same result
    assert f.coef.shape == ((2 * half + 1) * d, d) and f.half_window == half
    assert np.array_equal(f.apply(Y), Z)
    want = _oracle(X, Y, sd, half)
    assert np.allclose(Z, want, rtol=1e-7, atol=1e-7 * np.abs(want).max())


def test_bad_input_says_what_and_where():
    X = _correlated(100, 4, 0)
    w = _core.WienerSmoother.fit(X)
    sd = np.full(4, 0.1)
    with pytest.raises(gkpca.InputError, match="x"):
        w.smooth(X[:, :3], sd, 1)
    with pytest.raises(gkpca.InputError, match="noise_std"):
        w.smooth(X, sd[:3], 1)
    with pytest.raises(gkpca.InputError, match="noise_std.*-0.1 at 2"):
        w.smooth(X, np.array([0.1, 0.1, -0.1, 0.1]), 1)
    with pytest.raises(gkpca.InputError, match="half_window"):
        w.smooth(X, sd, 4)
    Y = X.copy()
    Y[7, 2] = np.nan
    with pytest.raises(gkpca.InputError, match="row 7, column 2"):
        w.smooth(Y, sd, 1)
    with pytest.raises(gkpca.InputError, match="2 frames"):
        _core.WienerSmoother.fit(X[:1])
    with pytest.raises(gkpca.InputError, match="lagged covariances"):
        _core.WienerSmoother.from_parts(w.mean[:3], w.autocov, w.frames)


def test_a_filter_larger_than_the_memory_limit_is_refused(monkeypatch):
    w = _core.WienerSmoother.fit(_correlated(100, 60, 0))
    monkeypatch.setenv("GKPCA_MEMORY_LIMIT", "1000000")  # 1 MB: 420 x 480 values are 1.6 MB
    with pytest.raises(gkpca.InputError, match="half_window.*420 x 420"):
        w.filter(np.full(60, 0.1), 3)
    w.filter(np.full(60, 0.1), 1)  # 180 x 240 values: 0.35 MB
    monkeypatch.delenv("GKPCA_MEMORY_LIMIT")
    w.filter(np.full(60, 0.1), 3)


@pytest.fixture(scope="module")
def fitted():
    # 13 values: not 3-blocks, so no bone normalisation bends the linear structure
    train = _correlated(900, 13, 5)
    est = gkpca.MotionDenoiser(fps=60.0).fit(train)
    clean = _correlated(500, 13, 6)
    noisy = clean + np.random.default_rng(0).normal(0, 0.02, clean.shape)
    return est, clean, noisy


def _mse(A, B):
    return float(np.mean(np.sum((A - B) ** 2, axis=1)))


def test_the_denoiser_uses_it_where_the_coordinates_move_together(fitted):
    est, clean, noisy = fitted
    Z = est.denoise(noisy)
    stages = {t["stage"] for t in est.denoise_info_.setting["mix"] or []}
    stages.add(est.denoise_info_.setting["stage"])
    assert "wiener" in stages
    w, est.wiener_ = est.wiener_, None
    try:
        without = est.denoise(noisy)
    finally:
        est.wiener_ = w
    assert _mse(Z, clean) < 0.99 * _mse(without, clean) < _mse(noisy, clean)


def test_a_saved_model_keeps_it_and_an_older_file_goes_without(fitted, tmp_path):
    est, _, noisy = fitted
    path = tmp_path / "m.gkpca"
    gkpca.save(est, path)
    back = gkpca.load(path)
    assert back.wiener_.frames == est.wiener_.frames == 900
    assert np.array_equal(back.wiener_.autocov, est.wiener_.autocov)
    assert np.array_equal(back.denoise(noisy), est.denoise(noisy))
    old = written_before(est, "wiener")
    assert old.wiener_ is None
    old.denoise(noisy)
    assert "wiener" not in {t["stage"] for t in old.denoise_info_.setting["mix"] or []}


def test_a_tampered_smoother_in_a_model_file_is_refused(fitted):
    est, _, _ = fitted
    arrays = dict(est._state_arrays())
    bad = arrays["wiener.autocov"].copy()
    bad[1, 2, 3] = np.inf
    with pytest.raises(gkpca.InputError, match="finite"):
        gkpca.MotionDenoiser(fps=60.0)._restore(
            est._state_scalars(), {**arrays, "wiener.autocov": bad}
        )
    other = _core.WienerSmoother.fit(_correlated(50, 6, 0))
    arrays["wiener.mean"], arrays["wiener.autocov"] = other.mean, other.autocov
    with pytest.raises(
        gkpca.InputError, match="Wiener smoother has 6 values per pose, the model 13"
    ):
        gkpca.MotionDenoiser(fps=60.0)._restore(est._state_scalars(), arrays)


def test_half_windows_beyond_the_size_cap_are_left_out(fitted, monkeypatch):
    """A wide pose keeps the filters whose systems stay small; with none left the result is
    that of a model without the smoother."""
    from gkpca import _motion_denoiser as md

    est, _, noisy = fitted
    d = noisy.shape[1]
    for cap, longest in ((7 * d, 3), (5 * d, 2)):  # h = 3 wins here when it is allowed
        monkeypatch.setattr(md, "WIENER_MAX_UNKNOWNS", cap)
        est.denoise(noisy)
        terms = est.denoise_info_.setting["mix"] or [est.denoise_info_.setting]
        halves = [t["spec"][1] for t in terms if t.get("stage") == "wiener"]
        assert halves == [longest]
    monkeypatch.setattr(md, "WIENER_MAX_UNKNOWNS", 3 * d - 1)
    capped = est.denoise(noisy)
    w, est.wiener_ = est.wiener_, None
    try:
        assert np.array_equal(capped, est.denoise(noisy))
    finally:
        est.wiener_ = w


def test_a_filter_that_cannot_be_built_leaves_its_candidate_out(fitted):
    est, _, noisy = fitted
    w = est.wiener_
    bad = w.autocov.copy()
    bad[0] = -np.eye(bad.shape[1])  # no covariance: the window's matrix is not positive
    est.wiener_ = _core.WienerSmoother.from_parts(w.mean, bad, w.frames)
    try:
        with pytest.raises(gkpca.NumericalError, match="not positive definite"):
            est.wiener_.filter(np.full(noisy.shape[1], 0.02), 1)
        got = est.denoise(noisy)
        est.wiener_ = None
        want = est.denoise(noisy)
    finally:
        est.wiener_ = w
    assert np.array_equal(got, want)
