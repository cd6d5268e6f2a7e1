"""The evaluation protocol: which motions train, which are de-noised, the noise, the seeds.

Cases (with ``data_dir``, a folder holding ``cmu/`` and ``bandai/`` as in ``../shared/data``):

- **CMU walking, other trial**: train on 35_01.bvh (subject 35), de-noise 35_02.bvh (the same
  subject's other walk trial);
- **CMU walking, other subject**: the same model, de-noise 07_01.bvh (subject 7: other bone
  lengths, other arm carriage);
- **CMU boxing, other part**: 13_17.amc is the only boxing trial in the data, so (as
  ``gkpca reproduce`` does) its first half trains and its second half, a disjoint part of the
  same trial and subject, is de-noised; both are subsampled evenly in time so that at most
  ``Config.max_train_frames`` training frames remain (every 2nd frame, 60 fps, by default).
  There is no other-subject boxing case;
- **Bandai-Namco walk, other clips**: train on the other Bandai-Namco clips (walk to the left,
  slash, kick; concatenated), de-noise walk_happy_001 (30 fps, centimetres).

Without ``data_dir``: procedural walking and boxing (:mod:`gkpca.mocap.procedural`), trained
on one seed and tested on the next (an "other trial").

Noise: i.i.d. Gaussian in pose space, standard deviation ``level × sd`` with ``sd`` the mean
per-coordinate standard deviation of the training poses; one seed per (case, level), derived
from ``Config.seed`` and recorded in every row. With ``"skeleton"`` in ``Config.noise_models``
every case is run a second time with that noise projected onto the rigid skeleton
(``Motion.with_poses``: joint rotations fitted to the noisy poses, bone lengths kept), which is
what a take written as BVH by ``gkpca noise`` holds, so what a user de-noising a file sees:
the noise along each bone is gone and the rest reaches the joints through the rotations.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..exceptions import InputError
from ..experiments import _derive, _stride

__all__ = [
    "Config",
    "QUICK",
    "NOISE_MODELS",
    "TrainSet",
    "Case",
    "cases_from_data",
    "procedural_cases",
    "noisy",
    "with_noise_models",
]

#: How the noise reaches the poses (module docs): added in pose space, or then projected onto
#: the rigid skeleton as a BVH file holds it.
NOISE_MODELS: tuple[str, ...] = ("pose", "skeleton")

#: The noise levels of issue 17 (multiples of the training poses' mean coordinate sd).
LEVELS: tuple[float, ...] = (0.02, 0.05, 0.1, 0.25, 0.5, 1.0)


@dataclass(frozen=True)
class Config:
    """Settings of :func:`gkpca.evaluation.run`.

    Attributes
    ----------
    levels : tuple of float
        Noise levels (multiples of ``sd``).
    seed : int
        Base seed; the noise of every (case, level) and every tuner's noise derive from it.
    max_train_frames : int
        Boxing (one long trial) is subsampled evenly so that at most this many training frames
        remain; its test part gets the same stride.
    procedural_frames : int
        Frames per procedural trial (without data).
    n_splits, max_eval_frames, sigma_factors, k_values :
        The seed-style tuning of PCA, KPCA and GKPCA on the training motion (see
        :func:`gkpca.tune_levels`; sigma as multiples of the median pairwise distance).
    gkpca_fraction : float
        The seed's GKPCA fraction (30%).
    sklearn_sigma_factors, sklearn_alphas, sklearn_k_values :
        scikit-learn's KernelPCA grid (gamma = 1 / (2 sigma^2)), tuned the same way.
    butterworth_cutoffs : tuple of float
        Cutoffs (Hz) the test-tuned Butterworth tries (those at or above 0.45 × fps are
        dropped; Winter's cutoff is always tried too).
    savgol_windows : tuple of int
        Savitzky–Golay window lengths (frames, odd; longer than the clip: dropped).
    savgol_polyorder : int
    gaussian_sigmas : tuple of float
        Gaussian smoother widths (frames).
    default_params : tuple of (str, value) pairs
        Parameters given to :class:`gkpca.MotionDenoiser` besides ``fps`` (none: its
        defaults, what users get).
    """

    levels: tuple[float, ...] = LEVELS
    seed: int = 0
    max_train_frames: int = 1250
    procedural_frames: int = 600
    n_splits: int = 3
    max_eval_frames: int | None = 100
    sigma_factors: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0)
    k_values: tuple[int, ...] = (8, 16, 32, 64, 128, 256, 512)
    gkpca_fraction: float = 0.3
    sklearn_sigma_factors: tuple[float, ...] = (1.0, 2.0)
    sklearn_alphas: tuple[float, ...] = (1e-5, 1e-4, 1e-3)
    sklearn_k_values: tuple[int, ...] = (128, 256)
    butterworth_cutoffs: tuple[float, ...] = (
        0.5, 0.75, 1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 10.0, 12.0, 15.0, 20.0,
        25.0, 30.0, 40.0, 50.0,
    )  # fmt: skip
    savgol_windows: tuple[int, ...] = (5, 7, 9, 11, 15, 21, 31, 41, 61, 81, 121)
    savgol_polyorder: int = 3
    gaussian_sigmas: tuple[float, ...] = (
        0.35,
        0.5,
        0.75,
        1.0,
        1.5,
        2.0,
        3.0,
        4.0,
        6.0,
        8.0,
        12.0,
        16.0,
        24.0,
    )
    default_params: tuple[tuple[str, Any], ...] = ()
    noise_models: tuple[str, ...] = ("pose", "skeleton")

    def __post_init__(self) -> None:
        bad = [m for m in self.noise_models if m not in NOISE_MODELS]
        if bad or not self.noise_models:
            raise InputError(
                f"noise_models must be a non-empty subset of {NOISE_MODELS}, got "
                f"{self.noise_models!r}"
            )


#: A small configuration for tests and smoke runs (seconds).
QUICK = Config(
    levels=(0.05, 0.5),
    max_train_frames=300,
    procedural_frames=240,
    n_splits=2,
    max_eval_frames=40,
    sigma_factors=(1.0, 2.0),
    k_values=(8, 32),
    sklearn_sigma_factors=(1.0,),
    sklearn_alphas=(1e-2,),
    sklearn_k_values=(16,),
    butterworth_cutoffs=(2.0, 4.0, 8.0, 16.0),
    savgol_windows=(7, 15, 31),
    gaussian_sigmas=(1.0, 3.0, 9.0),
    default_params=(("n_splits", 2), ("max_eval_frames", 16)),
    noise_models=("pose",),
)


@dataclass
class TrainSet:
    """Clean training motion shared by one or more cases.

    Attributes
    ----------
    key : str
        Short name (``"cmu-walking"``).
    poses : ndarray of shape (n_frames, n_values)
    fps : float
    label : str
        Where the frames come from.
    skeleton : gkpca.mocap.Skeleton
    """

    key: str
    poses: NDArray[np.float64]
    fps: float
    label: str
    skeleton: Any

    @property
    def sd(self) -> float:
        """The mean per-coordinate standard deviation of the training poses."""
        return float(self.poses.std(axis=0).mean())


@dataclass
class Case:
    """One de-noising case: a clean test motion and the training set its models come from.

    Attributes
    ----------
    name : str
        ``"<motion>, <protocol>"``.
    motion, protocol : str
    train : TrainSet
    test : ndarray of shape (n_frames, n_values)
        Clean test poses (noise is added per level).
    test_label : str
    fps : float
        Frame rate of the test poses.
    layout : gkpca.mocap.Motion
        The test motion (its pose layout turns pose vectors into joint positions; one frame
        per test pose).
    noise : str
        ``"pose"`` or ``"skeleton"`` (:data:`NOISE_MODELS`).
    """

    name: str
    motion: str
    protocol: str
    train: TrainSet
    test: NDArray[np.float64]
    test_label: str
    fps: float
    layout: Any
    noise: str = "pose"

    @property
    def mm_per_unit(self) -> float | None:
        """Millimetres per file length unit, when known (``Motion.unit_mm``)."""
        u = getattr(self.layout, "unit_mm", None)
        return None if u is None else float(u)


def noisy(case: Case, ci: int, li: int, config: Config) -> tuple[NDArray[np.float64], float, int]:
    """The noisy test poses of case ``ci`` at level ``li``: ``(poses, noise std, seed)``.

    The noise is ``numpy.random.default_rng(seed).normal(0, std, test.shape)`` added to the
    clean test poses (so a row's ``seed`` and ``noise_std`` reproduce it exactly).

    Examples
    --------
    >>> c = procedural_cases(QUICK)[0]
    >>> X, std, seed = noisy(c, 0, 0, QUICK)
    >>> X.shape == c.test.shape, round(std / c.train.sd, 6)
    (True, 0.05)
    """
    std = float(config.levels[li]) * case.train.sd
    seed = _derive(config.seed, 17, ci, li)
    X = case.test + np.random.default_rng(seed).normal(0.0, std, case.test.shape)
    if case.noise == "skeleton":
        X = np.ascontiguousarray(case.layout.with_poses(X).poses)
    return X, std, seed


def with_noise_models(cases: list[Case], config: Config) -> list[Case]:
    """Every case once per noise model of ``config`` (module docs), pose-space noise first;
    the copies' names end in ``", noise on the skeleton"``.

    Examples
    --------
    >>> from dataclasses import replace
    >>> both = replace(QUICK, noise_models=("pose", "skeleton"))
    >>> cs = with_noise_models(procedural_cases(QUICK), both)
    >>> [c.name for c in cs][1:3]
    ['procedural boxing, other trial', 'procedural walking, other trial, noise on the skeleton']
    """
    out = list(cases) if "pose" in config.noise_models else []
    if "skeleton" in config.noise_models:
        out += [
            replace(
                c,
                name=f"{c.name}, noise on the skeleton",
                protocol=f"{c.protocol}, noise on the skeleton",
                noise="skeleton",
            )
            for c in cases
        ]
    return out


# ------------------------------------------------------------------------------ data
def _load(path: Path, skeleton: Path | None = None) -> Any:
    from .. import mocap

    if not path.is_file():
        raise InputError(f"evaluation data: {path} is missing")
    return mocap.load(path, skeleton=skeleton)


def _check_layout(a: Any, b: Any, what: str) -> None:
    if a.skeleton.names != b.skeleton.names:
        raise InputError(
            f"evaluation data: {what}: {b.name} does not have the joints of {a.name} "
            f"({b.skeleton.n_nodes} nodes against {a.skeleton.n_nodes})"
        )


def cases_from_data(
    data_dir: str | os.PathLike[str], config: Config = Config()
) -> tuple[list[Case], list[str]]:
    """The real-data cases from ``data_dir`` (holding ``cmu/`` and/or ``bandai/``).

    Returns the cases and notes (a folder that is missing skips its cases, with a note).

    Raises
    ------
    InputError
        When neither folder exists, or a file the cases need is missing or unreadable.
    """
    d = Path(data_dir)
    cmu, bandai = d / "cmu", d / "bandai"
    if not cmu.is_dir() and not bandai.is_dir():
        raise InputError(f"--data {d} has neither a cmu/ nor a bandai/ folder")
    cases: list[Case] = []
    notes: list[str] = []
    if cmu.is_dir():
        cases += _cmu_cases(cmu, config)
        notes.append(
            "CMU 13_17 is the only boxing trial in the data: the boxing case de-noises its "
            "disjoint second half (same subject, as `gkpca reproduce`); there is no "
            "other-subject boxing case. Both walking cases use the model trained on 35_01."
        )
    else:
        notes.append(f"{cmu} is missing: the CMU cases are skipped.")
    if bandai.is_dir():
        cases += _bandai_cases(bandai)
        notes.append(
            "Bandai-Namco: the three training clips are concatenated, so a tuning block may "
            "straddle a cut between clips (for every method alike)."
        )
    else:
        notes.append(f"{bandai} is missing: the Bandai-Namco case is skipped.")
    return cases, notes


def _cmu_cases(d: Path, config: Config) -> list[Case]:
    w_train = _load(d / "35_01.bvh")
    w_trial = _load(d / "35_02.bvh")
    w_subject = _load(d / "07_01.bvh")
    _check_layout(w_train, w_trial, "walking")
    _check_layout(w_train, w_subject, "walking")
    walk = TrainSet(
        "cmu-walking",
        np.ascontiguousarray(w_train.poses),
        w_train.fps,
        f"CMU 35_01.bvh (subject 35, {w_train.n_frames} frames, {w_train.fps:g} fps)",
        w_train.skeleton,
    )
    box = _load(d / "13_17.amc", d / "13.asf")
    half = box.n_frames // 2
    s = _stride(half, config.max_train_frames)
    fps = box.fps / s
    bp = box.poses
    boxing = TrainSet(
        "cmu-boxing",
        np.ascontiguousarray(bp[:half:s]),
        fps,
        f"CMU 13_17.amc frames 1-{half} (subject 13; every {s}: {len(bp[:half:s])} frames, "
        f"{fps:g} fps)",
        box.skeleton,
    )
    test_box = np.ascontiguousarray(bp[half::s])
    return [
        Case(
            "walking, other trial",
            "walking",
            "other trial",
            walk,
            np.ascontiguousarray(w_trial.poses),
            f"CMU 35_02.bvh (subject 35, {w_trial.n_frames} frames)",
            w_trial.fps,
            w_trial,
        ),
        Case(
            "walking, other subject",
            "walking",
            "other subject",
            walk,
            np.ascontiguousarray(w_subject.poses),
            f"CMU 07_01.bvh (subject 7, {w_subject.n_frames} frames)",
            w_subject.fps,
            w_subject,
        ),
        Case(
            "boxing, other part",
            "boxing",
            "other part (13_17 is the only boxing trial)",
            boxing,
            test_box,
            f"CMU 13_17.amc frames {half + 1}-{box.n_frames} (every {s}: {len(test_box)} "
            "frames), the disjoint second half of the only boxing trial",
            fps,
            box[half::s],
        ),
    ]


#: Bandai-Namco: the walk de-noised and the clips it is trained on.
BANDAI_TEST = "dataset-1_walk_happy_001.bvh"
BANDAI_TRAIN = (
    "dataset-1_walk-left_normal_001.bvh",
    "dataset-1_slash_normal_001.bvh",
    "dataset-1_kick_normal_001.bvh",
)


def _bandai_cases(d: Path) -> list[Case]:
    test = _load(d / BANDAI_TEST)
    parts = [_load(d / f) for f in BANDAI_TRAIN]
    for p in parts:
        _check_layout(test, p, "Bandai-Namco")
    X = np.ascontiguousarray(np.concatenate([p.poses for p in parts]))
    label = ", ".join(f"{Path(p.name).name} ({p.n_frames})" for p in parts)
    train = TrainSet(
        "bandai",
        X,
        test.fps,
        f"Bandai-Namco {label}: {X.shape[0]} frames, {test.fps:g} fps, concatenated",
        test.skeleton,
    )
    return [
        Case(
            "Bandai walk, other clips",
            "Bandai walk",
            "other clips (same performer)",
            train,
            np.ascontiguousarray(test.poses),
            f"Bandai-Namco {BANDAI_TEST} ({test.n_frames} frames)",
            test.fps,
            test,
        )
    ]


def procedural_cases(config: Config = Config()) -> list[Case]:
    """Procedural walking and boxing: train on seed ``config.seed``, test on the next seed.

    Examples
    --------
    >>> [c.name for c in procedural_cases(QUICK)]
    ['procedural walking, other trial', 'procedural boxing, other trial']
    """
    from ..mocap import procedural

    n, s = config.procedural_frames, config.seed
    out = []
    for kind in ("walking", "boxing"):
        tr = procedural.generate(kind, n_frames=n, seed=s)
        te = procedural.generate(kind, n_frames=n, seed=s + 1)
        train = TrainSet(
            f"procedural-{kind}",
            np.ascontiguousarray(tr.poses),
            tr.fps,
            f"procedural {kind}, seed {s} ({n} frames, {tr.fps:g} fps)",
            tr.skeleton,
        )
        out.append(
            Case(
                f"procedural {kind}, other trial",
                f"procedural {kind}",
                "other trial",
                train,
                np.ascontiguousarray(te.poses),
                f"procedural {kind}, seed {s + 1} ({n} frames)",
                te.fps,
                te,
            )
        )
    return out
