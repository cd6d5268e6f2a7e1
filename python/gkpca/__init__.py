"""gkpca: human motion de-noising with (greedy) kernel PCA.

A Rust engine (kernels, greedy reduced-set selection, kernel PCA, fixed-point pre-images,
PCA) behind scikit-learn style estimators, after Tangkuampien & Suter, "Human motion
de-noising via greedy kernel PCA filtering" (ICPR 2006).

Examples
--------
>>> import numpy as np, gkpca
>>> t = np.linspace(0, 2 * np.pi, 100)
>>> X = np.c_[np.cos(t), np.sin(t), np.cos(2 * t)]
>>> Z = gkpca.KernelPCADenoiser(n_components=6).fit(X).denoise(X + 0.05)
>>> Z.shape
(100, 3)
"""

from __future__ import annotations

from typing import Any

from ._base import DenoiseInfo, check_array, mean_squared_error, median_distance
from ._estimators import KernelPCADenoiser, PCADenoiser
from ._greedy import GreedyKernelPCADenoiser, GreedySelection, greedy_select
from ._io import load, save
from ._missing import GapInfo
from ._motion_denoiser import MotionDenoiseInfo, MotionDenoiser
from ._noise import estimate_noise, noise_floor_ratio
from ._sklearn import make_denoise_scorer
from .batch import denoise_files
from .exceptions import InputError, NotFittedError, NumericalError
from .tuning import tune, tune_levels

__version__ = "0.1.0"

__all__ = [
    "DenoiseInfo",
    "GapInfo",
    "GreedyKernelPCADenoiser",
    "GreedySelection",
    "InputError",
    "KernelPCADenoiser",
    "MotionDenoiseInfo",
    "MotionDenoiser",
    "NotFittedError",
    "NumericalError",
    "PCADenoiser",
    "check_array",
    "denoise_files",
    "estimate_noise",
    "noise_floor_ratio",
    "greedy_select",
    "load",
    "make_denoise_scorer",
    "mean_squared_error",
    "median_distance",
    "save",
    "tune",
    "tune_levels",
]


def __getattr__(name: str) -> Any:
    # Submodules with heavier imports load on first use.
    if name in (
        "mocap",
        "viz",
        "cli",
        "experiments",
        "metrics",
        "temporal",
        "distributed",
        "evaluation",
        "noise",
    ):
        import importlib

        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'gkpca' has no attribute {name!r}")
