"""The gap fill chosen per gap by cross-validation on the take (the engine's
``complete_chosen``): what was chosen is reported, the choice is never worse than the spline
on the hidden runs it was fitted on, it beats the model's fill alone where that is poor, and
observed values stay as they were. scipy's CubicSpline is the independent oracle."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import gkpca
from gap_helpers import spline_fill
from gkpca import _missing
from gkpca.mocap import procedural


@pytest.fixture(scope="module")
def setup() -> dict:
    train = procedural.walking(n_frames=400, seed=0).poses
    test = procedural.walking(n_frames=360, seed=1).poses
    sd = float(np.mean(np.std(train, axis=0)))
    noisy = test + np.random.default_rng(4).normal(0, 0.01 * sd, test.shape)
    est = gkpca.KernelPCADenoiser(n_components=24).fit(train)
    return {"test": test, "noisy": noisy, "est": est}


def _gaps(X: np.ndarray, gaps: list[tuple[int, int, int]]) -> np.ndarray:
    Y = X.copy()
    for joint, t0, n in gaps:
        Y[t0 : t0 + n, 3 * joint : 3 * joint + 3] = np.nan
    return Y


def _rms(a: np.ndarray, b: np.ndarray, mask: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a[mask] - b[mask]) ** 2)))


def _joint(X: np.ndarray, k: int) -> int:
    moving = np.flatnonzero(X.reshape(len(X), -1, 3).std(axis=0).sum(axis=1) > 1e-6)
    return int(moving[k % len(moving)])


@settings(derandomize=True, max_examples=6, deadline=None)
@given(
    k=st.integers(0, 40),
    t0=st.integers(20, 280),
    length=st.sampled_from([5, 12, 30]),
)
def test_the_chosen_fill_is_no_worse_than_the_spline_on_its_hidden_runs(setup, k, t0, length):
    est, X = setup["est"], setup["noisy"]
    Y = _gaps(X, [(_joint(X, k), t0, length)])
    _, info = _missing.complete(est._model, Y, lam=_missing._kernel_lambda(est))
    fills = info.fill_methods
    assert len(fills) == 1
    (f,) = fills
    assert f.frames == (t0, t0 + length) and f.n_hidden > 0
    assert abs(sum(f.weights) - 1.0) < 1e-9 and min(f.weights) >= 0.0
    # factor 1: the spline is one vertex of the simplex the choice minimises over
    assert f.hidden_rmse <= f.spline_hidden_rmse * (1 + 1e-6) + 1e-12
    assert f.hidden_rmse <= min(v for v in f.candidate_rmse if np.isfinite(v)) * (1 + 1e-6)


def test_the_choice_reports_its_methods_and_keeps_observed_values(setup):
    est, X = setup["est"], setup["noisy"]
    gaps = [(_joint(X, 3), 40, 30), (_joint(X, 9), 200, 30), (_joint(X, 15), 120, 5)]
    Y = _gaps(X, gaps)
    Z, info = _missing.complete(est._model, Y, lam=_missing._kernel_lambda(est))
    obs = ~np.isnan(Y)
    np.testing.assert_array_equal(Z[obs], Y[obs])
    assert len(info.fill_methods) == 3
    counts = _missing.fill_counts(info.fill_methods)
    assert sum(counts.values()) == 3
    assert "fill: " in info.summary()
    # the gap line of the CLI says the same
    est.denoise(Y)
    assert "fill: " in _missing.gap_line(est.denoise_info_)


def test_the_choice_beats_the_model_alone_and_tracks_thespline_fill(setup):
    # short gaps: the spline is near exact on this smooth motion, the model's fill is not;
    # with the choice disabled (the model alone) the first assertion fails
    est, X, clean = setup["est"], setup["noisy"], setup["test"]
    Y = _gaps(X, [(_joint(X, k), 30 + 37 * k, 5) for k in range(8)])
    mask = np.isnan(Y)
    lam = _missing._kernel_lambda(est)

    def fill(choose):
        Z, info = _missing.complete(est._model, Y, lam=lam, choose=choose)
        return _rms(Z, clean, mask), info

    e_spline = _rms(spline_fill(Y), clean, mask)
    e_model, _ = fill(False)
    e_chosen, _ = fill(True)
    assert e_chosen <= 1.25 * e_spline, (e_chosen, e_spline, e_model)
    assert e_chosen < e_model, (e_chosen, e_model)
    # a single candidate forced: the engine's spline alone is close to scipy's
    e_forced, info = fill(("spline",))
    assert {f.method for f in info.fill_methods} == {"spline"}
    assert e_forced <= 1.3 * e_spline


def test_unknown_candidate_names_the_problem(setup):
    est, X = setup["est"], setup["noisy"]
    Y = _gaps(X, [(_joint(X, 1), 50, 5)])
    with _missing.fill_choice(("cubic",)), pytest.raises(gkpca.InputError, match="cubic"):
        est.denoise(Y)


def test_each_candidate_forced_alone_carries_the_weight_at_its_index(setup):
    # the names come from the engine (`_core.fill_candidates`), in the order of the weights
    from gkpca import _core

    est, X = setup["est"], setup["noisy"]
    Y = _gaps(X, [(_joint(X, 4), 60, 30)])
    names = _core.fill_candidates()
    assert "spline" in names and len(set(names)) == len(names)
    lam = _missing._kernel_lambda(est)
    # the prior (MotionDenoiser's motion_prior_) is given here: the kernel estimators keep none
    prior = _core.MotionPrior.fit(setup["test"])
    for name in names:
        _, info = _missing.complete(est._model, Y, lam=lam, choose=(name,), prior=prior)
        (f,) = info.fill_methods
        assert f.method == name and len(f.weights) == len(names)
        assert f.weights[names.index(name)] == pytest.approx(1.0), (name, f.weights)
