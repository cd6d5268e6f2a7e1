"""The motion prior (``gkpca::robust::MotionPrior``, ``MotionDenoiser.motion_prior_``): the
training motion's principal axes and their scores' autocovariance, the gap fill's candidate
``prior`` for runs of whole missing frames (the Gaussian conditional given the frames next
to the run)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import gkpca
from gkpca import _core, _missing
from gkpca._missing import fill_choice
from gkpca.mocap import procedural
from model_helpers import written_before


@st.composite
def motions(draw):
    """Smooth motions: a few sinusoids per column plus a little noise, from a drawn seed."""
    n = draw(st.integers(20, 220))
    d = draw(st.integers(2, 7))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    t = np.arange(n)[:, None]
    freq = rng.uniform(0.01, 0.2, size=(3, d))
    amp = rng.uniform(0.1, 2.0, size=(3, d))
    X = sum(amp[i] * np.sin(freq[i] * t + rng.uniform(0, 6, d)) for i in range(3))
    return X + rng.normal(0, 0.01, (n, d))


@settings(max_examples=30)
@given(motions(), st.sampled_from([0.9, 0.99, 1.0]))
def test_fit_matches_a_numpy_oracle(X, variance):
    """Mean, the fewest axes keeping ``variance`` of the pose variance (orthonormal, spanning
    the top of NumPy's covariance spectrum) and the biased lagged products of their scores."""
    n, d = X.shape
    p = _core.MotionPrior.fit(X, variance=variance)
    mean, axes, R = p.mean, p.axes, p.autocov
    assert np.allclose(mean, X.mean(axis=0), atol=1e-12)
    k = axes.shape[0]
    assert np.allclose(axes @ axes.T, np.eye(k), atol=1e-9)
    vals, vecs = np.linalg.eigh(np.cov(X.T))
    vals, vecs = vals[::-1].clip(min=0), vecs[:, ::-1]
    share = np.cumsum(vals) / vals.sum()
    assert share[k - 1] >= variance - 1e-9
    assert k == 1 or share[k - 2] < variance + 1e-9
    # the same subspace as NumPy's top k eigenvectors (where the spectrum has a gap there)
    if k < d and vals[k - 1] > 1.01 * vals[k]:
        top = vecs[:, :k]
        assert np.allclose(axes.T @ (axes @ top), top, atol=1e-6)
    S = (X - mean) @ axes.T
    assert R.shape == (min(128, n - 1) + 1, k, k) and p.frames == n
    for tau in {0, 1, R.shape[0] - 1}:
        assert np.allclose(R[tau], S[: n - tau].T @ S[tau:] / n, atol=1e-10)


def test_bad_options_and_parts_are_input_errors():
    X = procedural.walking(n_frames=60, seed=0).poses
    with pytest.raises(gkpca.InputError, match="variance"):
        _core.MotionPrior.fit(X, variance=0.0)
    with pytest.raises(gkpca.InputError, match="max_lag"):
        _core.MotionPrior.fit(X, max_lag=0)
    with pytest.raises(gkpca.InputError, match="poses"):
        _core.MotionPrior.fit(X[:1])
    p = _core.MotionPrior.fit(X)
    with pytest.raises(gkpca.InputError, match="autocovariance"):
        _core.MotionPrior.from_parts(p.mean, p.axes, p.autocov[:, :1, :1], p.frames)
    with pytest.raises(gkpca.InputError, match="axes"):
        _core.MotionPrior.from_parts(p.mean[:-1], p.axes, p.autocov, p.frames)
    bad = p.autocov.copy()
    bad[0, 0, 0] = np.nan
    with pytest.raises(gkpca.InputError, match="finite"):
        _core.MotionPrior.from_parts(p.mean, p.axes, bad, p.frames)


@pytest.fixture(scope="module")
def fitted():
    train = procedural.walking(n_frames=480, seed=2).poses
    take = procedural.walking(n_frames=400, seed=3).poses
    return gkpca.MotionDenoiser(fps=120.0).fit(train), take


def _whole_gap(take):
    Y = take.copy()
    Y[150:180] = np.nan
    return Y


def _rms(Z, take):
    return float(np.sqrt(np.mean((Z[150:180] - take[150:180]) ** 2)))


def test_the_prior_fills_a_run_of_whole_frames_closer_than_a_line(fitted):
    est, take = fitted
    assert est.motion_prior_.frames == 480
    Y = _whole_gap(take)
    with fill_choice(("prior",)):
        Z = est.denoise(Y)
    assert [f.method for f in est.denoise_info_.fill_methods] == ["prior"]
    with fill_choice(("linear",)):
        L = est.denoise(Y)
    assert _rms(Z, take) < 0.5 * _rms(L, take)
    # the default choice has the prior among its candidates and its error on the hidden runs
    est.denoise(Y)
    (fill,) = est.denoise_info_.fill_methods
    assert np.isfinite(fill.candidate_rmse[_core.fill_candidates().index("prior")])


def test_a_gap_of_one_joint_never_weighs_the_prior(fitted):
    """Outside runs of whole frames the prior's fill is the linear one: it is not offered."""
    est, take = fitted
    Y = take.copy()
    Y[100:160, 6:9] = np.nan
    est.denoise(Y)
    (fill,) = est.denoise_info_.fill_methods
    i = _core.fill_candidates().index("prior")
    assert fill.weights[i] == 0.0 and np.isnan(fill.candidate_rmse[i])


def test_a_saved_model_keeps_its_prior_and_an_older_file_fills_without_it(fitted, tmp_path):
    est, take = fitted
    path = tmp_path / "m.gkpca"
    gkpca.save(est, path)
    back = gkpca.load(path)
    p, q = est.motion_prior_, back.motion_prior_
    assert q.frames == p.frames
    for a in ("mean", "axes", "autocov"):
        assert np.array_equal(getattr(q, a), getattr(p, a))
    Y = _whole_gap(take)
    assert np.array_equal(back.denoise(Y), est.denoise(Y))
    # a model file written before the prior: the same file without its arrays
    old = written_before(est, "prior")
    assert old.motion_prior_ is None
    old.denoise(Y)
    (fill,) = old.denoise_info_.fill_methods
    assert fill.method != "prior" and np.isnan(fill.candidate_rmse[-1])
    with fill_choice(("prior",)), pytest.raises(gkpca.InputError, match="MotionPrior"):
        old.denoise(Y)


def test_a_tampered_prior_in_a_model_file_is_refused(fitted):
    est, _ = fitted
    arrays = dict(est._state_arrays())
    arrays["prior.autocov"] = arrays["prior.autocov"][:, :1]
    with pytest.raises(gkpca.InputError, match="autocovariance"):
        gkpca.MotionDenoiser(fps=120.0)._restore(est._state_scalars(), arrays)


def test_a_prior_of_another_pose_width_is_refused(fitted):
    est, take = fitted
    m = est.models_[0]
    other = _core.MotionPrior.fit(take[:, :6])
    msg = f"prior`: has 6 values per pose, the take {take.shape[1]}"
    with pytest.raises(gkpca.InputError, match=msg):
        _missing.complete(m._model, _whole_gap(take), window=int(m.window_), prior=other)


def test_a_forced_fill_that_cannot_run_is_an_input_error(fitted):
    """PCA keeps no training poses, so ``train_pca`` cannot run for it: a clear error (the
    choice indexed an empty list of candidates before)."""
    _, take = fitted
    est = gkpca.PCADenoiser(n_components=10).fit(take)
    Y = take.copy()
    Y[100:130, 6:9] = np.nan
    with fill_choice(("train_pca",)), pytest.raises(gkpca.InputError, match="train_pca a model"):
        est.denoise(Y)
