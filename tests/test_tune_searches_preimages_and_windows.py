"""gkpca.tune: the default grid searches pre-images and windows; windowed models
never see fake windows across a held-out block; explicit grids search only what they name."""

from __future__ import annotations

import numpy as np
import pytest

from gkpca import GreedyKernelPCADenoiser, KernelPCADenoiser, PCADenoiser, tuning
from gkpca.tuning import KT_NEIGHBORS, WINDOWS, _expand_grid, default_param_grid, tune


def motion(n: int = 150, d: int = 6, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 6 * np.pi, n)
    latent = np.stack([np.sin(t), np.cos(2 * t), 0.5 * np.sin(3 * t + 1)], axis=1)
    return latent @ rng.normal(size=(3, d))


def test_default_grid_covers_every_preimage_and_window():
    X = motion(150)
    grid = default_param_grid(KernelPCADenoiser(), X)
    cands = _expand_grid(grid, list(KernelPCADenoiser().get_params()))
    assert {c["preimage"] for c in cands} == {"fixed-point", "learned", "kwok-tsang"}
    # every default window up to a quarter of a held-out block (150 / 3 frames)
    assert {c["window"] for c in cands} == {w for w in WINDOWS if 4 * w <= 50}
    assert {c["window"] for c in cands} >= {1, 3, 5, 7, 9}
    kt = [c for c in cands if c["preimage"] == "kwok-tsang"]
    assert {c["n_neighbors"] for c in kt} == set(KT_NEIGHBORS)
    assert all("n_neighbors" not in c for c in cands if c["preimage"] == "learned")
    learned = [c for c in cands if c["preimage"] == "learned"]
    assert len({c["preimage_alpha"] for c in learned}) >= 2
    assert len({c["preimage_sigma"] for c in learned}) >= 2
    assert {c.get("preimage_lambda", 0.0) for c in cands} >= {0.0, 0.05}
    # conditional: pre-image parameters only on their own method
    assert all("preimage_sigma" not in c for c in cands if c["preimage"] != "learned")
    # the window's sigma follows the median distance between windows
    from gkpca import median_distance
    from gkpca._windows import stack_windows

    w5 = {c["sigma"] for c in cands if c["window"] == 5}
    assert min(w5) == pytest.approx(0.5 * median_distance(stack_windows(X, 5)))
    # bounded: far below the product of every value of every parameter
    assert len(cands) < 1200
    g = default_param_grid(GreedyKernelPCADenoiser(), X)
    gk = _expand_grid(g, list(GreedyKernelPCADenoiser().get_params()))
    assert {c["window"] for c in gk} == {w for w in WINDOWS if 4 * w <= 50}
    p = _expand_grid(default_param_grid(PCADenoiser(), X), ["n_components", "window"])
    assert {c["window"] for c in p} == {w for w in WINDOWS if 4 * w <= 50}
    assert "preimage" not in p[0]


def test_short_motions_drop_long_windows():
    X = motion(30)  # blocks of 10 frames: only window 1
    grid = default_param_grid(PCADenoiser(), X)
    assert grid == default_param_grid(PCADenoiser(), X, extended=False)


def test_explicit_grid_searches_only_what_it_names():
    X = motion(90)
    best = tune(
        KernelPCADenoiser(sigma=2.0, preimage="learned", window=3),
        X,
        0.2,
        {"n_components": [2, 4]},
        random_state=0,
    )
    assert [sorted(p) for p in best.cv_results_["params"]] == [["n_components"]] * 2
    assert best.preimage == "learned" and best.window == 3 and best.sigma == 2.0


def test_preimage_candidates_share_a_fit_and_match_plain_refits():
    X = motion(120)
    grid = [
        {"preimage": ["fixed-point", "kwok-tsang"], "sigma": [3.0], "n_components": [2, 6]},
        {
            "preimage": ["learned"],
            "preimage_alpha": [1e-4, 1e-2],
            "sigma": [3.0],
            "n_components": [2, 6],
        },
    ]
    fits = []
    orig = KernelPCADenoiser.fit

    def counting(self, A, y=None):
        fits.append(1)
        return orig(self, A, y)

    KernelPCADenoiser.fit = counting
    try:
        best = tuning.tune_levels(KernelPCADenoiser(), X, [0.3], grid, random_state=3, refit=False)
    finally:
        KernelPCADenoiser.fit = orig
    assert len(fits) == 3  # one fit per split for all 8 candidates
    _, res = best[0]
    # each score equals a plain per-candidate evaluation (same folds, same noise)
    folds = tuning._blocks(X.shape[0], 3, 0)
    rng = np.random.default_rng(3)
    unit = [rng.standard_normal((b.size, X.shape[1])) for _, b in folds]
    for i, p in enumerate(res["params"]):
        errs = []
        for (train, block), z in zip(folds, unit, strict=True):
            m = KernelPCADenoiser(**p).fit(X[train])
            Z = m.denoise(X[block] + 0.3 * z)
            errs.append(np.mean(np.sum((X[block] - Z) ** 2, axis=1)))
        assert -res["mean_test_score"][i] == pytest.approx(np.mean(errs), rel=1e-9), p


def _windows_seen(est_cls):
    """Training samples of every windowed fit during a tune."""
    seen = []
    orig = est_cls._fit_rows

    def spy(self, A):
        rows, w = orig(self, A)
        if w > 1:
            seen.append(rows.copy())
        return rows, w

    est_cls._fit_rows = spy
    return seen, orig


@pytest.mark.parametrize("cls", [PCADenoiser, KernelPCADenoiser, GreedyKernelPCADenoiser])
def test_windowed_folds_have_no_fake_windows_across_the_cut(cls):
    """Every training window of a split is w consecutive frames of the motion."""
    n, d, w = 90, 4, 3
    X = np.random.default_rng(0).normal(size=(n, d))  # frames all distinct
    seen, orig = _windows_seen(cls)
    try:
        kw = {"sigma": 2.0} if cls is not PCADenoiser else {}
        if cls is GreedyKernelPCADenoiser:
            kw["fraction"] = 0.5
        tune(cls(window=w, **kw), X, 0.1, {"n_components": [2]}, random_state=0)
    finally:
        cls._fit_rows = orig
    assert len(seen) == 4  # 3 splits + the refit
    index = {X[t].tobytes(): t for t in range(n)}
    for rows in seen:
        for r in rows:
            frames = [index[r[j * d : (j + 1) * d].tobytes()] for j in range(w)]
            assert np.all(np.diff(frames) == 1), frames  # consecutive: no window spans a cut
    # the middle split: the frames on each side of its block are both used, separately
    middle = seen[1]
    assert middle.shape[0] == (n - 30) - 2 * (w - 1)


def test_windowed_candidates_denoise_each_level_separately():
    """Several noise levels share fits but never form windows across levels."""
    X = motion(120)
    grid = {"window": [3], "n_components": [3]}
    both = tuning.tune_levels(PCADenoiser(), X, [0.1, 0.4], grid, random_state=0, refit=False)
    one = tuning.tune_levels(PCADenoiser(), X, [0.4], grid, random_state=0, refit=False)
    assert both[1][1]["mean_test_score"][0] == pytest.approx(one[0][1]["mean_test_score"][0])


def test_default_tune_picks_a_window_on_smooth_motion():
    X = motion(150)
    best = tune(PCADenoiser(), X, 0.5, random_state=0)
    assert best.best_params_["window"] > 1  # averaging overlaps helps on a smooth motion
    assert best.window == best.best_params_["window"]


def test_kernel_default_tune_runs_and_refits_the_pick():
    X = motion(120, d=4)
    best = tune(KernelPCADenoiser(), X, 0.3, random_state=0, max_eval_frames=20)
    p = best.best_params_
    assert p in best.cv_results_["params"]
    for k, v in p.items():
        if k != "n_components":
            assert best.get_params()[k] == v
