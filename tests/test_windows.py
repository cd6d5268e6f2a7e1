"""Temporal windows: ``window=w`` on PCA, KPCA and GKPCA — samples of w consecutive
frames, de-noised windows averaged where they overlap, exactly the input's frames out.

The averaging is checked against an independent NumPy implementation wrapped around a plain
(unwindowed) estimator fitted on explicitly stacked windows.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

import gkpca
from gkpca import (
    GreedyKernelPCADenoiser,
    InputError,
    KernelPCADenoiser,
    PCADenoiser,
    _windows,
)

ALL = [PCADenoiser, KernelPCADenoiser, GreedyKernelPCADenoiser]


def _motion(n=150, d=4, seed=0, noise=0.0):
    t = np.arange(n) / 9.0
    X = np.stack([np.sin(t * (1 + 0.3 * j) + j) for j in range(d)], axis=1)
    if noise:
        X = X + np.random.default_rng(seed).normal(scale=noise, size=X.shape)
    return X


def _stack(A, w):
    """Independent window stacking: row s = frames s..s+w-1 concatenated."""
    return np.array([A[s : s + w].reshape(-1) for s in range(len(A) - w + 1)])


def _unstack_mean(Zw, n, w, d):
    """Independent overlap averaging: every frame the mean of its copies."""
    acc = [[] for _ in range(n)]
    for s, row in enumerate(Zw):
        for j in range(w):
            acc[s + j].append(row[j * d : (j + 1) * d])
    return np.array([np.mean(a, axis=0) for a in acc])


def _small(cls, **kw):
    if cls is PCADenoiser:
        return cls(n_components=3, **kw)
    return cls(**{"n_components": 6, "sigma": 1.5, **kw})


@pytest.mark.parametrize("cls", ALL)
def test_window_one_is_the_plain_estimator(cls):
    X, noisy = _motion(), _motion(seed=1, noise=0.2)
    a = _small(cls).fit(X)
    b = _small(cls, window=1).fit(X)
    np.testing.assert_array_equal(a.denoise(noisy), b.denoise(noisy))


@pytest.mark.parametrize("cls", ALL)
@pytest.mark.parametrize("w", [2, 5])
def test_windowed_equals_numpy_stacking_around_a_plain_estimator(cls, w):
    X, noisy = _motion(), _motion(seed=2, noise=0.2)
    n, d = noisy.shape
    est = _small(cls, window=w).fit(X)
    plain = _small(cls).fit(_stack(X, w))
    want = _unstack_mean(plain.denoise(_stack(noisy, w)), n, w, d)
    Z = est.denoise(noisy)
    assert Z.shape == noisy.shape
    assert est.n_features_in_ == d and est.window_ == w
    np.testing.assert_allclose(Z, want, rtol=0, atol=1e-12)


def test_undisturbed_motion_round_trips():
    """Full-rank PCA over windows reproduces every window, so averaging returns the motion."""
    X = _motion(60, 3)
    est = PCADenoiser(n_components=15, window=5).fit(X)
    np.testing.assert_allclose(est.denoise(X), X, atol=1e-12)


@pytest.mark.parametrize("cls", ALL)
def test_chunking_does_not_change_the_result(cls, monkeypatch):
    X, noisy = _motion(300), _motion(300, seed=3, noise=0.2)
    est = _small(cls, window=4).fit(X)
    whole = est.denoise(noisy)
    # chunks that are multiples of the engine's 128-row pre-image batches: bit for bit
    monkeypatch.setattr(_windows, "WINDOW_CHUNK", 128)
    np.testing.assert_array_equal(est.denoise(noisy), whole)
    # any chunk size: the same up to rounding
    monkeypatch.setattr(_windows, "WINDOW_CHUNK", 7)
    np.testing.assert_allclose(est.denoise(noisy), whole, rtol=0, atol=1e-9)


@pytest.mark.parametrize("preimage", ["fixed-point", "learned", "kwok-tsang"])
@pytest.mark.parametrize("cls", [KernelPCADenoiser, GreedyKernelPCADenoiser])
def test_windows_with_every_preimage_and_model_files(cls, preimage, tmp_path):
    X, noisy = _motion(120), _motion(120, seed=4, noise=0.2)
    # Kwok–Tsang wants a wider kernel on this motion
    extra = {"sigma": 3.0, "n_neighbors": 5} if preimage == "kwok-tsang" else {}
    est = _small(cls, window=3, preimage=preimage, **extra).fit(X)
    Z, info = est.denoise(noisy, return_info=True)
    assert Z.shape == noisy.shape and np.isfinite(Z).all()
    assert len(info.n_iter) == len(noisy) - 2  # per window
    assert gkpca.mean_squared_error(X, Z) < gkpca.mean_squared_error(X, noisy)
    p = tmp_path / "w.gkpca"
    est.save(p)
    back = gkpca.load(p)
    assert back.window == 3 and back.window_ == 3 and back.n_features_in_ == X.shape[1]
    np.testing.assert_array_equal(back.denoise(noisy), Z)


def test_windows_with_pca_model_files_and_clone(tmp_path):
    from sklearn.base import clone

    X = _motion(80)
    est = PCADenoiser(n_components=4, window=6).fit(X)
    est.save(tmp_path / "p.gkpca")
    back = gkpca.load(tmp_path / "p.gkpca")
    np.testing.assert_array_equal(back.denoise(X), est.denoise(X))
    assert clone(est).get_params() == {"n_components": 4, "window": 6}
    assert back.transform(X).shape == (80 - 5, 4)


@pytest.mark.parametrize("cls", ALL)
def test_bad_windows_are_input_errors_naming_them(cls):
    X = _motion(40)
    for bad in (0, -1, 2.5, "3"):
        with pytest.raises(InputError, match="window"):
            _small(cls, window=bad).fit(X)
    with pytest.raises(InputError, match="fewer than window=50"):
        _small(cls, window=50).fit(X)
    est = _small(cls, window=5).fit(X)
    with pytest.raises(InputError, match="X has 3 frames, fewer than window=5"):
        est.denoise(X[:3])
    with pytest.raises(InputError, match="values per pose"):
        est.denoise(_stack(X, 5))  # windows are not what users pass
    # exactly w frames: one window
    assert est.denoise(X[:5]).shape == (5, 4)


def test_window_counts_and_stacking_helpers():
    np.testing.assert_array_equal(_windows.window_counts(4, 4), [1, 1, 1, 1])
    np.testing.assert_array_equal(_windows.window_counts(6, 2), [1, 2, 2, 2, 2, 1])
    A = np.random.default_rng(0).normal(size=(9, 3))
    np.testing.assert_array_equal(_windows.stack_windows(A, 4), _stack(A, 4))


# ------------------------------------------------------------------------------ real data
def test_windows_beat_frames_on_cmu_walking(cmu_dir):
    """Walk 35_01 -> 35_02 at noise 0.5 × sd: windows of 5 frames beat single frames for PCA
    and KPCA, every setting chosen on a hold-out of the training trial only."""
    from gkpca import mocap

    train = mocap.load(cmu_dir / "35_01.bvh").poses
    test = mocap.load(cmu_dir / "35_02.bvh").poses
    noise = 0.5 * float(train.std(axis=0).mean())
    n_fit = int(0.75 * len(train))
    fit_part, held = train[:n_fit], train[n_fit:]
    held_noisy = held + np.random.default_rng(1).normal(scale=noise, size=held.shape)
    noisy = test + np.random.default_rng(2).normal(scale=noise, size=test.shape)
    mse = gkpca.mean_squared_error
    err: dict[str, float] = {"noisy": mse(test, noisy)}
    for w in (1, 5):
        pca = {
            k: mse(held, PCADenoiser(n_components=k, window=w).fit(fit_part).denoise(held_noisy))
            for k in (4, 8, 16, 24, 32, 48)
        }
        k = min(pca, key=pca.get)
        err[f"pca w={w}"] = mse(
            test, PCADenoiser(n_components=k, window=w).fit(train).denoise(noisy)
        )
        med = gkpca.median_distance(_windows.stack_windows(fit_part, w))
        kp = {}
        for k, f in itertools.product((16, 32, 64), (1.0, 2.0)):
            est = KernelPCADenoiser(n_components=k, sigma=f * med, window=w).fit(fit_part)
            kp[k, f] = mse(held, est.denoise(held_noisy))
        k, f = min(kp, key=kp.get)
        sigma = f * gkpca.median_distance(_windows.stack_windows(train, w))
        est = KernelPCADenoiser(n_components=k, sigma=sigma, window=w).fit(train)
        err[f"kpca w={w}"] = mse(test, est.denoise(noisy))
    print(f"\nCMU walk 35_01 -> 35_02, noise 0.5 sd: {err}")
    assert err["pca w=5"] < 0.6 * err["pca w=1"]
    assert err["kpca w=5"] < 0.7 * err["kpca w=1"]
    assert err["kpca w=5"] < err["pca w=5"]
