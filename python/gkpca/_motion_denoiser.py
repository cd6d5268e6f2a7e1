"""``MotionDenoiser``: the default de-noiser. It needs no noise level and is built never to
make motion worse.

At ``fit`` (clean motion, frames × values) it tunes once over a ladder of noise levels
(:data:`LEVELS` × the training poses' mean per-coordinate sd): per rung it picks, by
validation on held-out contiguous blocks of the training motion with synthetic noise (models
fitted on the rest), the Butterworth cutoff of the temporal stage alone, and the kernel
setting (window, sigma, k, the pre-image's ``preimage_lambda``, an optional Butterworth stage
after it); it calibrates per rung the feature-space distance above which a frame is "unlike the
training motion", and refits the chosen kernel models (greedy KPCA, at most ``n_basis`` basis
samples) on all the training motion.

At ``denoise`` it

1. estimates the input's per-coordinate noise std (:func:`gkpca.estimate_noise` with the
   noise floor of the training motion stored at ``fit``, :func:`gkpca.noise_floor_ratio`: the
   high frequencies that clean motion like the input's carries are motion, not noise) and
   takes the rung nearest to its RMS (log scale);
2. normalises bone lengths: every 3-block of the pose vector is a bone vector; the input's
   blocks are scaled to the training skeleton's median lengths, and the input's own lengths
   are restored on output (the scale undone, optionally every output bone projected back onto
   the input's length);
3. runs the candidates: the temporal stage alone (zero-lag Butterworth at every cutoff of
   :data:`CUTOFF_FRACTIONS`, Gaussian and Savitzky-Golay smoothers, the column mean, and a
   smoother chosen per coordinate, each column taking the linear smoother of least SURE, with
   the smoothers' traces by Hutchinson's estimator), the rung's kernel setting, and the kernel
   setting with a Butterworth stage after it (:data:`AFTER_FRACTIONS`), and the multichannel
   Wiener smoother with the training motion's lagged covariances
   (:class:`gkpca._core.WienerSmoother`, half windows :data:`WIENER_HALF_WINDOWS`: each frame
   estimated from the frames around it with how the joints move together); frames whose
   feature-space distance exceeds the rung's calibrated threshold fall back to the temporal
   stage (Butterworth at the rung's tuned cutoff);
4. guards every frame: the correction is shrunk to ``tau`` times the radius the estimated noise
   explains, ``sqrt(sum_j sigma_j^2)`` (a discrepancy-principle guard, ``tau`` in :data:`TAUS`);
5. blends toward the input: ``x + alpha (g(x) - x)``, or (``combine=True``) combines up to
   three of the best candidates' guarded corrections, ``x + sum_i a_i h_i`` with ``a_i >= 0``
   and ``sum a_i <= 1`` (so each frame stays inside its guard radius; SURE is quadratic in
   ``a`` and the optimum over the simplex is found exactly). ``alpha``, the weights and the
   choice among the candidates (and ``tau`` and the bone projection) minimise Stein's unbiased
   risk estimate of the error, ``SURE = |g - x|^2 - S + 2 sum sigma_j^2 dg_j/dx_j`` (``S`` =
   the noisy input's expected error), with the divergence by one Monte-Carlo probe (Ramani et
   al. 2008). The identity (``alpha = 0``) has SURE = S, so the chosen setting's estimated
   error is never above the noisy input's: the estimate is unbiased for Gaussian noise of the
   estimated std.

Examples
--------
>>> import numpy as np, gkpca
>>> t = np.arange(600) / 120.0
>>> X = np.c_[np.cos(2 * t), np.sin(2 * t), np.cos(4 * t), np.sin(3 * t), t * 0, np.cos(t)]
>>> est = gkpca.MotionDenoiser(fps=120).fit(X)
>>> noisy = X + np.random.default_rng(0).normal(0, 0.05, X.shape)
>>> Z = est.denoise(noisy)
>>> bool(gkpca.mean_squared_error(Z, X) < gkpca.mean_squared_error(noisy, X))
True
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from itertools import combinations
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import _core, _missing, temporal
from ._base import check_array, check_float, check_int, check_n_jobs
from ._estimators import _Persistent
from ._greedy import GreedyKernelPCADenoiser
from ._motion_grid import (
    AFTER_FRACTIONS,
    CUTOFF_FRACTIONS,
    LEVELS,
    _lowpass,
)
from ._noise import excess_noise, noise_floor_ratio
from ._registry import register_estimator
from ._windows import window_counts
from .exceptions import InputError, NumericalError

__all__ = ["MotionDenoiser", "MotionDenoiseInfo", "LEVELS"]

#: Gaussian smoother widths (frames at 120 fps) and Savitzky-Golay windows (frames at
#: 120 fps, cubic) the temporal stage alone may also use.
GAUSSIAN_SIGMAS: tuple[float, ...] = (1.0, 1.5, 2.0, 3.0, 4.0, 6.0)
SAVGOL_WINDOWS: tuple[int, ...] = (9, 13, 17, 25, 33, 45)
#: Candidates (best first) that are also tried with the bone-length projection.
PROJECTED_CANDIDATES = 3
#: The SURE combination (``combine=True``): of the best settings this many (distinct
#: candidates), at most this many terms.
MIX_CANDIDATES = 6
MIX_TERMS = 3
#: Rademacher probes of the smoothers' traces.
HUTCHINSON_PROBES = 32
#: Guard radii searched, in units of the radius the estimated noise explains.
TAUS: tuple[float, ...] = (1.0, 1.25, 1.5, 2.0)
#: Monte-Carlo SURE probe size, relative to the noise std.
SURE_EPS = 0.05
#: Half windows (frames) of the Wiener smoother candidates; the training motion's lagged
#: covariances are kept up to twice the largest.
WIENER_HALF_WINDOWS: tuple[int, ...] = (1, 2, 3)
#: A Wiener filter solves a system of (2 h + 1) x (values per pose) unknowns; half windows
#: beyond this many are left out (a pose of 343 values keeps h = 3; its cost grows with the
#: cube).
WIENER_MAX_UNKNOWNS = 2400
#: Frames a motion needs for ``denoise`` (noise estimation and the temporal stage).
MIN_FRAMES = 16


def _smoother(X: NDArray[np.float64], spec: tuple[str, float]) -> NDArray[np.float64]:
    """One of the temporal stage's linear smoothers: ("butterworth", cutoff Hz, given fps
    through ``spec``'s caller), ("gaussian", sigma frames) or ("savgol", window frames)."""
    kind, value = spec
    if kind == "gaussian":
        return temporal.gaussian(X, sigma=value)
    if kind == "savgol":
        return temporal.savgol(X, int(value), polyorder=3)
    raise InputError(f"unknown smoother {kind!r}")  # pragma: no cover - internal


def _mse(A: NDArray[np.float64], B: NDArray[np.float64]) -> float:
    return float(np.mean(np.sum((A - B) ** 2, axis=1)))


# ---------------------------------------------------------------------------- bones
def bone_lengths(
    X: NDArray[np.float64], noise_std: NDArray[np.float64] | None = None
) -> NDArray[np.float64]:
    """Length of every bone (3-block of the pose vector): the median over frames; with
    ``noise_std`` (per coordinate) the noise's share ``sum sigma^2`` is taken out of the
    squared length first.

    Examples
    --------
    >>> import numpy as np
    >>> bone_lengths(np.array([[3.0, 4.0, 0.0, 0.0, 0.0, 1.0]]))
    array([5., 1.])
    """
    n, d = X.shape
    sq = np.sum(X.reshape(n, d // 3, 3) ** 2, axis=2)
    if noise_std is None:
        return np.asarray(np.sqrt(np.median(sq, axis=0)))
    share = np.sum(np.asarray(noise_std).reshape(d // 3, 3) ** 2, axis=1)
    return np.asarray(np.sqrt(np.maximum(np.median(sq, axis=0) - share, 0.0)))


def _project_lengths(Z: NDArray[np.float64], lengths: NDArray[np.float64]) -> NDArray[np.float64]:
    """Every bone vector of ``Z`` rescaled to ``lengths`` (bones of length 0 left as they are)."""
    n, d = Z.shape
    B = Z.reshape(n, d // 3, 3)
    norm = np.sqrt(np.sum(B * B, axis=2))
    ok = (norm > 0) & (lengths[None, :] > 0)
    f = np.where(ok, lengths[None, :] / np.maximum(norm, 1e-300), 1.0)
    return np.asarray((B * f[:, :, None]).reshape(n, d))


# ---------------------------------------------------------------------------- info
@dataclass(frozen=True, repr=False)
class MotionDenoiseInfo:
    """What the last :meth:`MotionDenoiser.denoise` call estimated and did.

    Attributes
    ----------
    noise_std : ndarray of shape (n_values,)
        The estimated per-coordinate noise std of the input: its high frequencies beyond
        those the clean training motion carries for motion like the input's
        (:func:`gkpca.estimate_noise` with ``clean=``).
    noise_level : float
        Its RMS over coordinates (what picks the rung).
    setting : dict
        The setting applied: ``stage`` (``"temporal"``, ``"kernel"``, ``"kernel+temporal"``,
        ``"wiener"`` or ``"input"`` when the blend keeps the input), ``rung`` (the ladder's
        noise std), the kernel's ``window``, ``sigma``, ``n_components``,
        ``preimage_lambda``; for the temporal stage alone its ``smoother``
        (``"butterworth"``, ``"gaussian"``, ``"savgol"``, ``"mean"`` or ``"per-coordinate"``,
        then ``per_coordinate`` maps each column to its smoother), ``smoother_param`` and
        ``cutoff_hz``; ``after_cutoff_hz`` after the kernel; ``wiener_half_window`` of the
        Wiener smoother; ``fallback_cutoff_hz``; the guard's ``tau``; ``bone_projection``; the
        blend ``alpha`` toward the de-noised motion (0: the input); ``mix``: None, or when a
        combination of candidates won (``combine=True``) one dict per term (``stage``,
        ``spec``, ``bone_projection``, ``tau``, ``weight``; the fields above describe the term
        of largest weight and ``alpha`` is its weight).
    fallback : ndarray of bool, shape (n_frames,)
        Frames unlike the training motion (feature-space distance above the calibrated
        threshold): de-noised by the temporal stage instead of the kernel.
    n_fallback : int
    bone_scale : ndarray of shape (n_values // 3,) or None
        The factors the input's bones were scaled by (training length / input length).
    risk : float
        Estimated mean squared error per frame of the output (SURE).
    risk_noisy : float
        The noisy input's expected error per frame, ``sum_j noise_std_j^2``.
    high_frequency_std : ndarray of shape (n_values,) or None
        The input's high-frequency content read as noise with nothing taken out
        (:func:`gkpca.estimate_noise` without ``clean``): motion and noise together.

    Examples
    --------
    >>> import numpy as np
    >>> info = MotionDenoiseInfo(np.full(3, 0.1), 0.1, {"stage": "temporal", "alpha": 1.0},
    ...                          np.zeros(5, bool), 0, None, 0.01, 0.03)
    >>> info
    MotionDenoiseInfo(noise_level=0.1, stage='temporal', alpha=1, n_fallback=0/5)
    """

    noise_std: NDArray[np.float64]
    noise_level: float
    setting: dict[str, Any]
    fallback: NDArray[np.bool_]
    n_fallback: int
    bone_scale: NDArray[np.float64] | None = None
    risk: float = float("nan")
    risk_noisy: float = float("nan")
    high_frequency_std: NDArray[np.float64] | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    def __repr__(self) -> str:
        s = self.setting
        return (
            f"MotionDenoiseInfo(noise_level={self.noise_level:.4g}, stage={s.get('stage')!r}, "
            f"alpha={s.get('alpha', float('nan')):.3g}, "
            f"n_fallback={self.n_fallback}/{self.fallback.size})"
        )

    def summary(self) -> str:
        """One line for people: noise, setting, fallback (what ``gkpca denoise`` prints)."""
        s = self.setting
        parts = [f"stage {s.get('stage')}"]
        if s.get("stage") == "wiener":
            parts.append(
                f"Wiener smoother with the training motion's covariances over "
                f"{2 * int(s.get('wiener_half_window') or 0) + 1} frames"
            )
        elif s.get("stage") != "temporal":
            parts.append(
                f"window {s.get('window')}, sigma {s.get('sigma', 0):.4g}, "
                f"k {s.get('n_components')}, lambda {s.get('preimage_lambda')}"
            )
            if s.get("after_cutoff_hz") and s.get("stage") == "kernel+temporal":
                parts.append(f"then Butterworth {s['after_cutoff_hz']:.3g} Hz")
        elif s.get("smoother") == "butterworth":
            parts.append(f"Butterworth {s.get('cutoff_hz', 0):.3g} Hz")
        elif s.get("smoother") == "gaussian":
            parts.append(f"Gaussian sigma {s.get('smoother_param', 0):.3g} frames")
        elif s.get("smoother") == "per-coordinate":
            kinds = sorted({v[0] for v in (s.get("per_coordinate") or {}).values()})
            parts.append(f"a smoother per coordinate ({', '.join(kinds)})")
        elif s.get("smoother") == "savgol":
            parts.append(f"Savitzky-Golay {s.get('smoother_param', 0):.0f} frames")
        parts.append(f"guard tau {s.get('tau')}")
        parts.append(f"blend alpha {s.get('alpha', 0):.3f}")
        if s.get("mix"):
            terms = ", ".join(
                f"{t['weight']:.2f} {t['stage']}"
                + (f" {t['spec'][0]}" if t.get("spec") and t["stage"] == "temporal" else "")
                for t in s["mix"]
            )
            parts.append(f"combined with SURE weights: {terms}")
        if s.get("bone_projection"):
            parts.append("bone lengths projected")
        return (
            f"estimated noise std {self.noise_level:.4g} (rung {s.get('rung', 0):.4g}); "
            f"{'; '.join(parts)}; {self.n_fallback} of {self.fallback.size} frames fell back "
            f"to the temporal stage; estimated error {self.risk:.4g} (noisy {self.risk_noisy:.4g})"
        )


# ---------------------------------------------------------------------------- estimator
@register_estimator
class MotionDenoiser(_Persistent):
    """The default de-noiser: tuned once over a ladder of noise levels, it estimates the
    input's noise, normalises bone lengths, guards every frame and falls back to a temporal
    low-pass where the motion is unlike the training motion (see the module docs).

    Parameters
    ----------
    fps : float or None, default=None
        Frame rate of the motions (for the temporal stage's cutoffs in Hz); ``None``: 120
        (the CMU capture rate). Stored in ``fps_``.
    n_basis : int, default=300
        Basis samples of each greedy KPCA model (fewer when the training motion is shorter).
    n_splits : int, default=3
        Held-out contiguous blocks of the tuning.
    max_eval_frames : int, default=160
        Frames of each block de-noised during tuning (a centred contiguous run).
    normalize_bones : bool, default=True
        Scale the input's bones to the training skeleton's lengths (pose vectors whose width is
        a multiple of 3 only).
    guard : bool, default=True
        Shrink each frame's correction to what the estimated noise explains.
    fallback : bool, default=True
        Frames far from the training motion in feature space take the temporal stage.
    combine : bool, default=True
        Also consider weighted combinations of up to three of the best candidates' guarded
        corrections (weights >= 0 summing to at most 1, chosen by SURE); ``False``: the
        single best candidate, blended toward the input.
    random_state : int, default=0
        Seed of the synthetic tuning noise, of the selections and of the SURE probe.
    n_jobs : int or None, default=None
        Threads of the engine (results do not depend on it).

    Attributes
    ----------
    fps_ : float
    n_features_in_ : int
    train_sd_ : float
        Mean per-coordinate sd of the training poses (the ladder's unit).
    rungs_ : list of dict
        Per noise level of the ladder: ``noise_std``, the temporal stage's ``cutoff_hz`` and
        validation ``mse_temporal``, the kernel setting (``model``, ``window``, ``sigma``,
        ``n_components``, ``preimage_lambda``, ``after_cutoff_hz``) and ``mse_kernel``,
        ``mse_noisy``, and the fallback ``threshold``.
    models_ : list of GreedyKernelPCADenoiser
        The kernel models the rungs use, fitted on all of the training motion.
    bone_lengths_ : ndarray or None
        The training skeleton's median bone lengths.
    wiener_ : _core.WienerSmoother or None
        The training motion's mean and lagged covariances (up to twice the largest of
        :data:`WIENER_HALF_WINDOWS`), the Wiener smoother candidates; ``None`` for a model file
        written before it.
    motion_prior_ : _core.MotionPrior or None
        The training motion's dynamics (its principal axes and their scores'
        autocovariance over up to 128 frames), the gap fill's candidate ``prior`` for runs of
        whole missing frames; ``None`` for a model file written before it.
    fit_time_ : float
        Seconds ``fit`` took, tuning included.
    denoise_info_ : MotionDenoiseInfo
        Set by :meth:`denoise`.
    """

    def __init__(
        self,
        fps: float | None = None,
        n_basis: int = 300,
        n_splits: int = 3,
        max_eval_frames: int = 160,
        normalize_bones: bool = True,
        guard: bool = True,
        fallback: bool = True,
        combine: bool = True,
        random_state: int = 0,
        n_jobs: int | None = None,
    ) -> None:
        self.fps = fps
        self.n_basis = n_basis
        self.n_splits = n_splits
        self.max_eval_frames = max_eval_frames
        self.normalize_bones = normalize_bones
        self.guard = guard
        self.fallback = fallback
        self.combine = combine
        self.random_state = random_state
        self.n_jobs = n_jobs

    # -- parameters ------------------------------------------------------------------------
    def _check_params(self) -> dict[str, Any]:
        fps = 120.0 if self.fps is None else check_float(self.fps, "fps", positive=True)
        for name in ("normalize_bones", "guard", "fallback", "combine"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise InputError(f"{name} must be True or False, got {getattr(self, name)!r}")
        return {
            "fps": fps,
            "n_basis": check_int(self.n_basis, "n_basis", 2),
            "n_splits": check_int(self.n_splits, "n_splits", 2),
            "max_eval_frames": check_int(self.max_eval_frames, "max_eval_frames", 16),
            "seed": check_int(self.random_state, "random_state", 0),
            "n_jobs": check_n_jobs(self.n_jobs),
        }

    # -- fit -------------------------------------------------------------------------------
    def fit(self, X: ArrayLike, y: object = None) -> MotionDenoiser:
        """Tune over the noise ladder on the clean training motion ``X`` (frames × values, in
        time order) and fit the kernel models."""
        t0 = time.perf_counter()
        p = self._check_params()
        A = check_array(X)
        n, d = A.shape
        if n < 4 * p["n_splits"] or n < 2 * MIN_FRAMES:
            raise InputError(
                f"X has {n} frames (shape {A.shape}); MotionDenoiser needs at least "
                f"{max(4 * p['n_splits'], 2 * MIN_FRAMES)} training frames to tune"
            )
        self.fps_ = p["fps"]
        self.bone_lengths_ = bone_lengths(A) if (self.normalize_bones and d % 3 == 0) else None
        # the clean motion's own high frequencies are motion, not noise (gkpca::noise)
        self.noise_floor_ = noise_floor_ratio(A, self.fps_, n_jobs=p["n_jobs"])
        sd = float(np.mean(np.std(A, axis=0)))
        self.train_sd_ = sd if sd > 0 else 1.0
        from ._tune_motion import tune_rungs

        rungs, models = tune_rungs(A, self.train_sd_, p)
        self.rungs_ = rungs
        self.models_ = models
        # the training motion's dynamics, for runs of whole missing frames (gkpca::robust)
        self.motion_prior_ = _core.MotionPrior.fit(A)
        # how the joints move together, for the Wiener smoother candidates (gkpca::temporal)
        self.wiener_ = _core.WienerSmoother.fit(A, max_lag=2 * max(WIENER_HALF_WINDOWS))
        self.n_features_in_ = d
        self.fit_time_ = time.perf_counter() - t0
        return self

    # -- denoise ---------------------------------------------------------------------------
    def _rung(self, level: float) -> dict[str, Any]:
        stds = np.array([r["noise_std"] for r in self.rungs_])
        i = int(np.argmin(np.abs(np.log(stds) - np.log(max(level, 1e-300)))))
        return dict(self.rungs_[i])

    def denoise(
        self, X: ArrayLike, return_info: bool = False, robust: bool = False, parents: Any = None
    ) -> Any:
        """De-noise the motion ``X`` (frames × values, in time order); same shape.

        The noise level is estimated from ``X``; ``denoise_info_`` reports it, the setting
        used and the frames that fell back to the temporal stage. ``NaN`` marks missing
        values and ``robust=True`` flags spikes: both are filled from the learned motion
        first, filled bones keep the input's lengths, and ``denoise_info_.filled`` /
        ``.outliers`` are their masks (``docs/gaps.md``). ``parents``: the rig's parent of
        every joint (-1 for none, e.g. ``Motion.pose_parents``), which lets the spike
        detector tell a lone spike from a turn of the body.
        """
        X, gaps = _missing.motion_fill(self, X, robust, parents=parents)
        A = self._check_input(X)
        n, d = A.shape
        if n < MIN_FRAMES:
            raise InputError(
                f"X has {n} frames (shape {A.shape}); MotionDenoiser needs at least "
                f"{MIN_FRAMES} consecutive frames (the noise is estimated from the motion)"
            )
        p = self._check_params()
        fps = self.fps_
        # a model file from before the noise floor: the plain estimate (a zero floor)
        floor = np.zeros(d) if self.noise_floor_ is None else self.noise_floor_
        sig_raw, sig = excess_noise(A, fps, floor, p["n_jobs"])
        sig = np.maximum(sig, 0.0)
        level = float(np.sqrt(np.mean(sig**2)))
        rung = self._rung(level)
        radius = float(np.sqrt(np.sum(sig**2)))
        S = n * radius**2
        # bones: the input's own lengths, the scale to the training skeleton's
        scale_cols = np.ones(d)
        bone_scale = None
        lin = None
        if self.bone_lengths_ is not None:
            lin = bone_lengths(A, sig)
            lt = self.bone_lengths_
            ok = (lt > 1e-12 * max(1.0, float(lt.max()))) & (lin > 0)
            bone_scale = np.where(ok, lt / np.where(ok, lin, 1.0), 1.0)
            scale_cols = np.repeat(bone_scale, 3)
        model = self.models_[rung["model"]] if rung.get("model") is not None else None
        k = rung.get("n_components")
        # fallback mask, from the input itself (fixed for the SURE probe)
        mask = np.zeros(n, dtype=bool)
        if model is not None and self.fallback and n >= model.window_:
            fse = model.feature_space_error(A * scale_cols, n_components=k)
            w = int(model.window_)
            per = np.zeros(n)
            for j in range(w):
                per[j : j + fse.size] += fse
            per /= window_counts(n, w)
            mask = per > rung["threshold"]
        use_kernel = model is not None and n >= int(model.window_) and not mask.all()

        nyq = 0.45 * fps
        cutoffs = [f * fps for f in CUTOFF_FRACTIONS if f * fps < nyq]
        afters = [f * fps for f in AFTER_FRACTIONS if f * fps < nyq]
        gaussians = [g * fps / 120.0 for g in GAUSSIAN_SIGMAS]
        # Savitzky–Golay of order 3 needs a window of 5 frames or more (at 30 fps the
        # shortest windows of the 120 fps grid round down to 3).
        savgols = sorted(
            w for w in {2 * int(round(wl * fps / 240.0)) + 1 for wl in SAVGOL_WINDOWS} if w >= 5
        )

        def cores(x: NDArray[np.float64]) -> dict[tuple[str, Any], Any]:
            """Every candidate's output (input units): the temporal stage alone at every
            cutoff, the kernel, the kernel then the temporal stage at every after-cutoff."""
            xn = x * scale_cols
            out: dict[tuple[str, Any], Any] = {}
            for c in cutoffs:
                out[("temporal", ("butterworth", c))] = _lowpass(xn, fps, c)
            for g in gaussians:
                out[("temporal", ("gaussian", g))] = _smoother(xn, ("gaussian", g))
            for wl in savgols:
                if wl <= n:
                    out[("temporal", ("savgol", wl))] = _smoother(xn, ("savgol", wl))
            out[("temporal", ("mean", 0.0))] = np.broadcast_to(xn.mean(axis=0), xn.shape)
            for h, f in wieners.items():
                out[("wiener", ("half_window", h))] = f.apply(xn)
            if use_kernel:
                t = _lowpass(xn, fps, rung["cutoff_hz"])
                model.set_params(preimage_lambda=rung["preimage_lambda"])
                z = model._denoise_prefix(xn, k)
                z[mask] = t[mask]
                out[("kernel", None)] = z
                for c in afters:
                    za = _lowpass(z, fps, c)
                    za[mask] = t[mask]
                    out[("kernel+temporal", ("butterworth", c))] = za
            return {key: v / scale_cols for key, v in out.items()}

        # the Wiener filters, one per half window, for the scaled input's noise (a model file
        # from before the Wiener smoother has none)
        wieners = _wiener_filters(getattr(self, "wiener_", None), sig * scale_cols)
        rng = np.random.default_rng(p["seed"])
        probe = rng.standard_normal((n, d)) * sig[None, :]
        eps = SURE_EPS
        base = cores(A)
        pert = cores(A + eps * probe)
        taus = TAUS if self.guard else (np.inf,)
        # the temporal stage per coordinate: each column takes the smoother (or none) of
        # least SURE; the smoothers are linear and shift-invariant, so their divergence is
        # one trace per smoother (Hutchinson's estimate over Rademacher probes)
        specs = [c for c in base if c[0] == "temporal"]
        per_coord: dict[str, Any] | None = None
        if specs:
            R = rng.choice([-1.0, 1.0], size=(n, HUTCHINSON_PROBES))
            tr = np.array([_trace(R, c[1], fps) for c in specs] + [float(n)])
            E = np.array([np.sum((base[c] - A) ** 2, axis=0) for c in specs] + [np.zeros(d)])
            sure_col = E - n * sig**2 + 2.0 * sig**2 * tr[:, None]
            pick = np.argmin(sure_col, axis=0)
            pc0, pc1 = A.copy(), A + eps * probe
            for i, c in enumerate(specs):
                cols = np.flatnonzero(pick == i)
                if cols.size:
                    pc0[:, cols] = base[c][:, cols]
                    pc1[:, cols] = pert[c][:, cols]
            key = ("temporal", ("per-coordinate", 0.0))
            base[key], pert[key] = pc0, pc1
            per_coord = {
                str(j): (specs[i][1] if i < len(specs) else ("none", 0.0))
                for j, i in enumerate(pick.tolist())
            }

        def scored(cand: Any, proj: bool) -> list[tuple[float, Any]]:
            """(SURE, setting) of a candidate, every guard radius, the best blend each."""
            g0, g1 = base[cand], pert[cand]
            if proj:
                g0, g1 = _project_lengths(g0, lin), _project_lengths(g1, lin)
            c0, c1 = g0 - A, g1 - (A + eps * probe)
            r0, r1 = np.sum(c0 * c0, axis=1), np.sum(c1 * c1, axis=1)
            p0, p1 = np.sum(probe * c0, axis=1), np.sum(probe * c1, axis=1)
            out = []
            for tau in taus:
                f0 = _shrink_factor(r0, tau * radius)
                f1 = _shrink_factor(r1, tau * radius)
                D = float(np.sum(f0 * f0 * r0))
                # divergence of g = x + h: S + div h (weighted by sigma^2)
                W = S + float(np.sum(f1 * p1 - f0 * p0)) / eps
                alpha = 0.0 if D <= 0 else min(1.0, max(0.0, (S - W) / D))
                risk = alpha * alpha * D + S - 2.0 * alpha * (S - W)
                out.append((risk, (cand, proj, tau, alpha, (f0, c0), W - S)))
            return out

        results = [r for cand in base for r in scored(cand, False)]
        if lin is not None:  # the bone-length projection, for the few best candidates only
            top: list[Any] = []
            for _, st in sorted(results, key=lambda r: r[0]):
                if st[0] not in top:
                    top.append(st[0])
            results += [r for cand in top[:PROJECTED_CANDIDATES] for r in scored(cand, True)]
        best = min(results, key=lambda r: r[0])
        risk, ((stage, spec), proj, tau, alpha, (f0, c0), _) = best
        Z = A + alpha * (f0[:, None] * c0)
        mix = _sure_mix(results, S) if self.combine else None
        if mix is not None and mix[0] < risk:
            risk, weights, picked, correction = mix
            Z = A + correction
            first = int(np.argmax(weights))
            (stage, spec), proj, tau = picked[first][0], picked[first][1], picked[first][2]
            alpha = float(weights[first])
            mixed = [
                {
                    "stage": st[0][0],
                    "spec": list(st[0][1]) if st[0][1] is not None else None,
                    "bone_projection": bool(st[1]),
                    "tau": float(st[2]),
                    "weight": float(w),
                }
                for w, st in zip(weights, picked, strict=True)
            ]
        else:
            mixed = None
        if alpha == 0.0:
            stage = "input"
        setting = {
            "stage": stage,
            "rung": float(rung["noise_std"]),
            "window": rung.get("window"),
            "sigma": rung.get("sigma"),
            "n_components": k,
            "preimage_lambda": rung.get("preimage_lambda"),
            "smoother": spec[0] if stage == "temporal" else None,
            "per_coordinate": per_coord
            if stage == "temporal" and spec[0] == "per-coordinate"
            else None,
            "cutoff_hz": float(spec[1])
            if stage == "temporal" and spec[0] == "butterworth"
            else None,
            "smoother_param": float(spec[1]) if stage == "temporal" else None,
            "after_cutoff_hz": float(spec[1]) if stage == "kernel+temporal" else None,
            "wiener_half_window": int(spec[1]) if stage == "wiener" else None,
            "fallback_cutoff_hz": float(rung["cutoff_hz"]),
            "tau": float(tau),
            "bone_projection": bool(proj),
            "alpha": float(alpha),
            "mix": mixed,
        }
        fell = mask
        info = MotionDenoiseInfo(
            noise_std=sig,
            noise_level=level,
            setting=setting,
            fallback=np.asarray(fell, dtype=bool),
            n_fallback=int(np.count_nonzero(fell)),
            bone_scale=bone_scale,
            risk=float(risk) / n,
            risk_noisy=float(S) / n,
            high_frequency_std=sig_raw,
        )
        Z, info = _missing.motion_finish(self, Z, info, gaps)
        return (Z, info) if return_info else Z

    # -- persistence -----------------------------------------------------------------------
    def _state_arrays(self) -> dict[str, NDArray[Any]]:
        out: dict[str, NDArray[Any]] = {}
        if self.bone_lengths_ is not None:
            out["bone_lengths"] = self.bone_lengths_
        if self.noise_floor_ is not None:
            out["noise_floor"] = self.noise_floor_
        for attr, (prefix, names, _) in _STORED.items():
            part = getattr(self, attr, None)
            if part is not None:
                out.update({f"{prefix}.{k}": getattr(part, k) for k in names})
        for i, m in enumerate(self.models_):
            for key, a in m._state_arrays().items():
                out[f"m{i}.{key}"] = a
        return out

    def _state_scalars(self) -> dict[str, Any]:
        from ._io import _json_params

        frames = {}
        for attr, (prefix, _, _) in _STORED.items():
            part = getattr(self, attr, None)
            frames[f"{prefix}_frames"] = part.frames if part is not None else None
        return {
            "fps": self.fps_,
            "train_sd": self.train_sd_,
            "n_features": self.n_features_in_,
            "fit_time": self.fit_time_,
            **frames,
            "rungs": [_jsonable(r) for r in self.rungs_],
            "models": [
                {"params": _json_params(m), "scalars": m._state_scalars()} for m in self.models_
            ],
        }

    def _restore(self, scalars: dict[str, Any], arrays: dict[str, NDArray[Any]]) -> None:
        self.fps_ = float(scalars["fps"])
        self.train_sd_ = float(scalars["train_sd"])
        self.fit_time_ = float(scalars.get("fit_time", float("nan")))
        self.bone_lengths_ = arrays.get("bone_lengths")
        self.noise_floor_ = arrays.get("noise_floor")
        # a model file written before the prior (or the Wiener smoother) has none: whole-frame
        # gaps go without it (the Wiener candidates are left out)
        for attr in _STORED:
            setattr(self, attr, _stored(attr, scalars, arrays))
        models = []
        for i, m in enumerate(scalars["models"]):
            est = GreedyKernelPCADenoiser(**m["params"])
            prefix = f"m{i}."
            est._restore(
                m["scalars"],
                {k[len(prefix) :]: v for k, v in arrays.items() if k.startswith(prefix)},
            )
            models.append(est)
        rungs = [dict(r) for r in scalars["rungs"]]
        for r in rungs:
            if r.get("model") is not None and not 0 <= int(r["model"]) < len(models):
                raise InputError(f"rung refers to model {r['model']}, only {len(models)} stored")
        self.models_ = models
        self.rungs_ = rungs
        self.n_features_in_ = int(scalars["n_features"])
        if self.bone_lengths_ is not None and self.bone_lengths_.shape != (
            self.n_features_in_ // 3,
        ):
            raise InputError("bone_lengths has the wrong shape for the model's pose size")
        if self.wiener_ is not None and self.wiener_.mean.shape != (self.n_features_in_,):
            raise InputError(
                f"the Wiener smoother has {self.wiener_.mean.size} values per pose, the model "
                f"{self.n_features_in_}"
            )
        if self.noise_floor_ is not None and (
            self.noise_floor_.shape != (self.n_features_in_,)
            or not np.all((self.noise_floor_ >= 0) & (self.noise_floor_ <= 1))
        ):
            raise InputError(
                "noise_floor must hold one value in [0, 1] per coordinate of the model's poses"
            )


def _wiener_filters(wiener: Any, noise_std: NDArray[np.float64]) -> dict[int, Any]:
    """The Wiener filter of every half window of :data:`WIENER_HALF_WINDOWS` within
    :data:`WIENER_MAX_UNKNOWNS`, for ``noise_std``; a filter the engine cannot build (a window
    covariance that is not positive definite) is left out, as the candidate is optional."""
    if wiener is None:
        return {}
    out = {}
    for h in WIENER_HALF_WINDOWS:
        if (2 * h + 1) * noise_std.size <= WIENER_MAX_UNKNOWNS:
            try:
                out[h] = wiener.filter(noise_std, h)
            except NumericalError:
                continue
    return out


#: The parts of the model file beside the kernel models: attribute -> (prefix of their arrays
#: ``prefix.name`` and scalar ``prefix_frames``, array names in ``from_parts``' order, the
#: ``from_parts`` that rebuilds them). Files written before a part go without it.
_STORED: dict[str, tuple[str, tuple[str, ...], Any]] = {
    "motion_prior_": ("prior", ("mean", "axes", "autocov"), _core.MotionPrior.from_parts),
    "wiener_": ("wiener", ("mean", "autocov"), _core.WienerSmoother.from_parts),
}


def _stored(attr: str, scalars: dict[str, Any], arrays: dict[str, Any]) -> Any:
    """The part ``attr`` of :data:`_STORED` rebuilt from a model file's arrays and scalars, or
    None when the file has none."""
    prefix, names, build = _STORED[attr]
    parts = [arrays.get(f"{prefix}.{k}") for k in names]
    frames = scalars.get(f"{prefix}_frames")
    if frames is None or any(p is None for p in parts):
        return None
    return build(*parts, int(frames))


def _sure_mix(
    results: list[tuple[float, Any]], S: float
) -> tuple[float, NDArray[np.float64], list[Any], NDArray[np.float64]] | None:
    """The SURE-best combination ``x + sum_i a_i h_i`` of the guarded corrections ``h_i`` of
    the :data:`MIX_CANDIDATES` best settings (distinct candidates), at most
    :data:`MIX_TERMS` of them, with ``a_i >= 0`` and ``sum a_i <= 1`` (so every frame's
    correction stays inside the guard radius of its terms): ``(SURE, weights, settings,
    combined correction)``.

    ``SURE(a) = a' G a + 2 a' V + S`` with ``G`` the corrections' inner products and ``V_i``
    each correction's noise-weighted divergence (the probe's estimate), minimised exactly by
    :func:`_simplex_min`.
    """
    seen: set[Any] = set()
    top: list[tuple[float, Any]] = []
    for r in sorted(results, key=lambda r: r[0]):
        key = (r[1][0], r[1][1])
        if key not in seen and r[1][3] > 0:
            seen.add(key)
            top.append(r)
        if len(top) == MIX_CANDIDATES:
            break
    if len(top) < 2:
        return None
    H = [st[4][0][:, None] * st[4][1] for _, st in top]
    G = np.array([[float(np.sum(a * b)) for b in H] for a in H])
    V = np.array([float(st[5]) for _, st in top])
    found = _simplex_min(G, V, 2, MIX_TERMS)
    if found is None:
        return None
    val, a = found
    ix = np.flatnonzero(a > 0)
    correction = sum(a[i] * H[i] for i in ix)
    return val + S, a[ix], [top[i][1] for i in ix], np.asarray(correction)


def _simplex_min(
    G: NDArray[np.float64], V: NDArray[np.float64], min_terms: int, max_terms: int
) -> tuple[float, NDArray[np.float64]] | None:
    """The minimum of ``a' G a + 2 a' V`` over ``{a >= 0, sum a <= 1}`` among points with
    ``min_terms`` to ``max_terms`` positive entries: ``(value, a)``, or None when no face
    of those sizes has a feasible stationary point. Exact: the optimum lies in the relative
    interior of one face (a subset of coordinates, with or without ``sum a = 1``), and each
    face is solved in closed form (:func:`_simplex_faces`)."""
    best: tuple[float, NDArray[np.float64]] | None = None
    for m in range(min_terms, min(max_terms, len(V)) + 1):
        for idx in combinations(range(len(V)), m):
            ix = list(idx)
            g, v = G[np.ix_(ix, ix)], V[ix]
            for a in _simplex_faces(g, v):
                val = float(a @ g @ a + 2.0 * a @ v)
                if best is None or val < best[0]:
                    full = np.zeros(len(V))
                    full[ix] = a
                    best = (val, full)
    return best


def _simplex_faces(g: NDArray[np.float64], v: NDArray[np.float64]) -> list[NDArray[np.float64]]:
    """Stationary points of ``a' g a + 2 a' v`` with every ``a_i > 0``: free, and on
    ``sum a = 1``; those with ``sum a <= 1``."""
    out = []
    m = len(v)
    try:
        a = np.linalg.solve(g, -v)
        if np.all(a > 0) and a.sum() <= 1.0:
            out.append(a)
        # on sum a = 1: [g 1; 1' 0] [a; mu] = [-v; 1]
        K = np.zeros((m + 1, m + 1))
        K[:m, :m], K[:m, m], K[m, :m] = g, 1.0, 1.0
        b = np.linalg.solve(K, np.r_[-v, 1.0])[:m]
        if np.all(b > 0):
            out.append(b)
    except np.linalg.LinAlgError:
        pass
    return out


def _shrink_factor(sq_norm: NDArray[np.float64], radius: float) -> NDArray[np.float64]:
    """Per row, the factor that shrinks a correction of squared norm ``sq_norm`` to norm at
    most ``radius``."""
    if not np.isfinite(radius):
        return np.ones_like(sq_norm)
    return np.minimum(1.0, radius / np.maximum(np.sqrt(sq_norm), 1e-300))


def _trace(R: NDArray[np.float64], spec: tuple[str, float], fps: float) -> float:
    """Hutchinson's estimate of the trace of a linear smoother over the frames."""
    kind, value = spec
    if kind == "mean":
        return 1.0
    TR = _lowpass(R, fps, value) if kind == "butterworth" else _smoother(R, spec)
    return float(np.sum(R * TR) / R.shape[1])


def _shrink(C: NDArray[np.float64], radius: float) -> NDArray[np.float64]:
    """Each row of ``C`` shrunk to norm at most ``radius``."""
    if not np.isfinite(radius):
        return C
    norm = np.sqrt(np.sum(C * C, axis=1))
    f = np.minimum(1.0, radius / np.maximum(norm, 1e-300))
    return np.asarray(C * f[:, None])


def _jsonable(r: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in r.items():
        if isinstance(v, np.generic):
            v = v.item()
        out[k] = v
    return out


def cli_estimator(args: Any, fps: float, error: type[Exception]) -> MotionDenoiser:
    """The ``gkpca fit --method auto`` estimator; options of the other methods are refused
    (raised as ``error``, the command's error type)."""
    given = [
        opt
        for opt, value, default in (
            ("--n-components", args.n_components, None),
            ("--sigma", args.sigma, None),
            ("--window", args.window, 1),
            ("--preimage", args.preimage, None),
            ("--preimage-lambda", args.preimage_lambda, None),
        )
        if value != default
    ]
    if given:
        raise error(
            f"{', '.join(given)} apply to --method pca, kpca or gkpca; --method auto (the "
            "default) tunes its own setting"
        )
    return MotionDenoiser(fps=fps)
