"""Use a de-noiser from scikit-learn: a pipeline that scales, de-noises and unscales, scored
and grid-searched against clean poses.

    python examples/sklearn_pipeline.py        (needs scikit-learn)

``inverse_transform(transform(X))`` of a gkpca estimator equals ``denoise(X)``, so a
``Pipeline`` de-noises end to end. ``score`` needs the clean poses, which ``GridSearchCV``
does not have: ``gkpca.make_denoise_scorer(noise_std)`` adds noise to every held-out fold of
the clean training motion and scores the de-noised fold against it, in the original units.
"""

from __future__ import annotations

import numpy as np
from sklearn.model_selection import GridSearchCV, KFold
from sklearn.pipeline import make_pipeline
from sklearn.preprocessing import StandardScaler

import gkpca
from gkpca import mocap


def main() -> int:
    train = mocap.procedural.generate("walking", n_frames=360, seed=0).poses
    clean = mocap.procedural.generate("walking", n_frames=360, seed=1).poses
    noisy = clean + np.random.default_rng(0).normal(0.0, 0.5, clean.shape)

    # Centre only: StandardScaler() works too, but unit variance per value amplifies the noise
    # of the values that barely move (bone offsets fixed by the skeleton).
    pipe = make_pipeline(StandardScaler(with_std=False), gkpca.KernelPCADenoiser(n_components=16))
    pipe.fit(train)
    denoised = pipe.inverse_transform(pipe.transform(noisy))  # scale, de-noise, unscale
    print(f"noisy MSE {gkpca.mean_squared_error(noisy, clean):.4f}")
    print(f"pipeline MSE {gkpca.mean_squared_error(denoised, clean):.4f}")

    scorer = gkpca.make_denoise_scorer(noise_std=0.5)
    grid = {"kernelpcadenoiser__n_components": [4, 16, 32]}
    search = GridSearchCV(pipe, grid, scoring=scorer, cv=KFold(3)).fit(train)
    for params, score in zip(
        search.cv_results_["params"], search.cv_results_["mean_test_score"], strict=True
    ):
        print(f"{params}: held-out MSE {-score:.4f}")
    print(f"best: {search.best_params_}")
    best = search.best_estimator_
    print(f"best on the other take: MSE {-scorer(best, clean):.4f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
