"""``gkpca evaluate --section gaps``: gap filling and spike removal on a held-out trial
(issue 14, item 5). Writes ``gaps.md`` and ``gaps.csv`` into the output folder (the main
section's ``results.*`` are not touched).

Cases: the main evaluation's (:func:`.protocol.cases_from_data`: CMU walking 35_01 -> 35_02
and -> 07_01, boxing first half -> second half, Bandai-Namco other clips; procedural motions
without data). Every model is fitted on the case's clean training motion only.

**Gaps** (:func:`gkpca.noise.add_gaps`): per cell, ``n_gaps`` gaps of one length (frames) on
random joints (pose 3-blocks with a non-zero bone), or whole frames; the take also gets i.i.d.
noise at ``gap_noise_level × sd`` (capture is never exact). Rows: linear and cubic-spline
interpolation, PCA gap filling (:func:`.fill.fill_pca`, Gløersen & Federolf 2016 style), the
temporal filters on the spline-filled take (test-tuned as in the main section), per-frame KPCA
and the default :class:`gkpca.MotionDenoiser` given the spline-filled take, and gkpca's own
gap filling (``denoise`` of the take with NaN; needs the masked pre-image) with KPCA and the
default. Errors against the clean take: over the filled coordinates only (RMSE, and mean
3-vector error in mm) and over the whole take (the seed's MSE, MPJPE).

**Spikes** (:func:`gkpca.noise.add_spikes`): noise at ``spike_level × sd``, then
``spike_rate`` of the frames get one joint displaced by ``spike_magnitude ×`` the noise std
per coordinate (a cell with half the spikes swaps). Rows: the noisy take, the temporal filters,
per-frame KPCA, the default, and gkpca's robust path where it exists, with the rate of
spiked joints it flags and of clean joints it flags.

Targets (issue 14): gaps of 30 frames or more: filled-coordinate error of gkpca's fill <= 0.5 ×
cubic spline; 5 frames: <= 1.0 ×; spikes: whole-take MSE <= 0.5 × the test-tuned Butterworth,
>= 95% of spiked joints flagged, <= 1% of clean joints flagged.
"""

from __future__ import annotations

import os
import platform
import sys
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import _core
from .. import noise as gnoise
from .._fsutil import write_atomic
from .._missing import fill_choice, fill_counts
from ..exceptions import InputError
from ..experiments import _derive, _Log
from .fill import fill_linear, fill_pca, fill_spline
from .methods import FILTERS, filter_runs
from .protocol import QUICK, Case, Config, cases_from_data, procedural_cases
from .report import csv_bytes, measure

__all__ = ["GapConfig", "GAP_QUICK", "run_gaps", "GAP_METHODS", "SPIKE_METHODS"]

SPLINE = "cubic spline"
GK_FILL = "MotionDenoiser gap fill (gkpca)"
KPCA_FILL = "KPCA gap fill (gkpca)"
ROBUST = "MotionDenoiser robust (gkpca)"
KPCA_ROBUST = "KPCA robust (gkpca)"
#: The engine's fill candidates (``gkpca::robust::Candidate``); each alone is a row, and the
#: best of them per cell (chosen with the clean take: an oracle) bounds the choice.
FILL_CANDIDATES = tuple(_core.fill_candidates())
CANDIDATE_ROWS = tuple(f"MotionDenoiser fill: {c} only" for c in FILL_CANDIDATES)
GAP_METHODS = (
    "linear interpolation",
    SPLINE,
    "PCA fill (Gløersen 2016 style)",
    *(f"spline + {f}" for f in FILTERS),
    "spline + KPCA (per frame)",
    "spline + MotionDenoiser",
    KPCA_FILL,
    GK_FILL,
    *CANDIDATE_ROWS,
)
SPIKE_METHODS = ("noisy", *FILTERS, "KPCA (per frame)", "MotionDenoiser", KPCA_ROBUST, ROBUST)


@dataclass(frozen=True)
class GapConfig:
    """Settings of :func:`run_gaps`.

    Attributes
    ----------
    gap_cells : tuple of (length, whole_frames, n_gaps)
        One gap cell each: gap length in frames, whether gaps remove whole frames, how many.
    gap_noise_level : float
        I.i.d. noise added with the gaps (multiple of the training sd).
    spike_level, spike_rate, spike_magnitude : float
        Spike cells: noise level (× sd), fraction of frames, size per coordinate (× noise std).
    spike_swaps : tuple of float
        One spike cell per swap fraction.
    sigma_factors, k_values, n_splits, max_eval_frames :
        KPCA's tuning grid (held-out blocks of the training motion, told the noise level).
    base : Config
        The main section's settings (filter grids, procedural frames, seed).
    """

    gap_cells: tuple[tuple[int, bool, int], ...] = (
        (5, False, 8),
        (30, False, 8),
        (120, False, 4),
        (30, True, 3),
    )
    gap_noise_level: float = 0.02
    spike_level: float = 0.05
    spike_rate: float = 0.02
    spike_magnitude: float = 10.0
    spike_swaps: tuple[float, ...] = (0.0, 0.5)
    sigma_factors: tuple[float, ...] = (0.5, 1.0, 2.0, 4.0)
    k_values: tuple[int, ...] = (8, 16, 32, 64, 128, 256)
    n_splits: int = 3
    max_eval_frames: int | None = 100
    base: Config = field(default_factory=Config)
    seed: int = 0


#: Seconds: procedural motions, small grids (tests and smoke runs).
GAP_QUICK = GapConfig(
    gap_cells=((5, False, 3), (30, False, 3), (30, True, 1)),
    spike_swaps=(0.0,),
    sigma_factors=(1.0, 2.0),
    k_values=(8, 32),
    n_splits=2,
    max_eval_frames=40,
    base=QUICK,
)


# --------------------------------------------------------------------------- models
class _Models:
    """KPCA tuned at a noise level and the default, fitted on one training set."""

    def __init__(self, case: Case, config: GapConfig, log: Any, index: int) -> None:
        import gkpca

        from ..tuning import default_param_grid

        X = case.train.poses
        self.kpca: dict[float, Any] = {}
        self.notes: list[str] = []
        est = gkpca.KernelPCADenoiser()
        grid = default_param_grid(est, X, config.n_splits, extended=False)
        med = gkpca.median_distance(X)
        grid["sigma"] = [f * med for f in config.sigma_factors]
        ks = [k for k in config.k_values if k in grid["n_components"]] or grid["n_components"][:1]
        grid["n_components"] = ks
        for li, level in enumerate(sorted({config.gap_noise_level, config.spike_level})):
            std = level * case.train.sd
            log(f"{case.train.key}: tuning KPCA at {level:g} × sd")
            self.kpca[level] = gkpca.tune(
                est,
                X,
                std,
                grid,
                config.n_splits,
                _derive(config.seed, 14, index, li),
                max_eval_frames=config.max_eval_frames,
            )
        log(f"{case.train.key}: fitting MotionDenoiser")
        self.default = gkpca.MotionDenoiser(
            fps=case.train.fps, **dict(config.base.default_params)
        ).fit(X)


def _error_text(exc: Exception) -> str:
    """A row's error: the exception's type and the first line of its message (160 chars)."""
    return f"{type(exc).__name__}: {str(exc).splitlines()[0][:160]}"


def _try(f: Any, *args: Any) -> tuple[NDArray[np.float64] | None, Any, str, float]:
    t0 = time.perf_counter()
    try:
        out = f(*args)
    except Exception as exc:  # reported in the row
        return None, None, _error_text(exc), 0.0
    info = None
    if isinstance(out, tuple):
        out, info = out
    return np.asarray(out, dtype=float), info, "", time.perf_counter() - t0


def _filters(X: NDArray[np.float64], case: Case, config: GapConfig) -> dict[str, Any]:
    """The main section's temporal filters on ``X`` (:func:`.methods.filter_runs`): a filter
    that raises has its error in its own row only, the others keep their output."""
    out: dict[str, Any] = {}
    for f, run in filter_runs(X, case.test, case.fps, config.base):
        Z = None if run.output is None else run.output.poses
        out[f] = (Z, None, "" if run.exception is None else _error_text(run.exception), 0.0)
    return out


def _with_info(est: Any, X: NDArray[np.float64], **kw: Any) -> Any:
    Z = est.denoise(X, **kw)
    return Z, getattr(est, "denoise_info_", None)


def _robust(est: Any, X: NDArray[np.float64], parents: Any = None) -> Any:
    """gkpca's robust path: ``denoise(X, robust=True, parents=parents)`` (``parents``: the
    take's rig, ``Motion.pose_parents``), or the estimator's ``robust`` parameter set for
    the call."""
    try:
        return _with_info(est, X, robust=True, parents=parents)
    except TypeError:
        params = est.get_params()
        if "robust" not in params:
            raise
    old = params["robust"]
    est.set_params(robust=True)
    try:
        return _with_info(est, X)
    finally:
        est.set_params(robust=old)


# --------------------------------------------------------------------------- metrics
def _filled(clean: NDArray[np.float64], Z: NDArray[np.float64], mask: NDArray[np.bool_], mm: Any):
    d = (Z - clean)[mask]
    rmse = float(np.sqrt(np.mean(d**2))) if d.size else float("nan")
    blocks = mask.reshape(mask.shape[0], -1, 3).any(axis=2)
    e = np.linalg.norm((Z - clean).reshape(mask.shape[0], -1, 3), axis=2)[blocks]
    err = float(e.mean()) if e.size else float("nan")
    return rmse, err * float(mm) if mm else ""


def _flag_rates(flags: Any, mask: NDArray[np.bool_]) -> tuple[Any, Any]:
    if flags is None or np.shape(flags) != mask.shape:
        return "", ""
    f = np.asarray(flags, dtype=bool).reshape(mask.shape[0], -1, 3).any(axis=2)
    s = mask.reshape(mask.shape[0], -1, 3).any(axis=2)
    hit = float(f[s].mean()) if s.any() else float("nan")
    false = float(f[~s].mean()) if (~s).any() else float("nan")
    return hit, false


def _bone_joints(case: Case) -> list[int]:
    """Pose blocks with a non-zero bone (zero-offset blocks are constant zeros)."""
    n = np.linalg.norm(case.test.reshape(case.test.shape[0], -1, 3), axis=2).mean(axis=0)
    return [int(j) for j in np.flatnonzero(n > 1e-9)]


# --------------------------------------------------------------------------- run
def run_gaps(
    out_dir: str | os.PathLike[str],
    data_dir: str | os.PathLike[str] | None = None,
    config: GapConfig | None = None,
    *,
    progress: bool = True,
    stream: Any = None,
    command: str = "",
) -> dict[str, Any]:
    """Run the gaps and spikes section; write ``gaps.md`` and ``gaps.csv`` into ``out_dir``.

    Returns a dict with ``rows`` (one per case, cell and method), ``cells`` (the targets per
    cell), ``files`` and ``notes``.
    """
    from .methods import _one_blas_thread

    config = config or GapConfig()
    with _one_blas_thread():  # small dense products: threads only contend on a shared machine
        return _run_gaps(out_dir, data_dir, config, progress, stream, command)


def gap_take(
    case: Case, index: int, cell: int, config: GapConfig, joints: list[int], draw: int = 0
) -> tuple[int, NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """The test take of gap cell ``config.gap_cells[cell]`` of the case at ``index``: its seed,
    the take with noise, the same with the gaps (``NaN``) and their mask. ``joints``: the
    joints gaps of one joint may hit; ``draw`` k > 0 draws again from seed + 1000 k (the
    evaluation uses draw 0; ``bench/gap_seeds.py`` the others).

    Raises
    ------
    InputError
        When the gaps do not fit in the take.
    """
    length, whole, n_gaps = config.gap_cells[cell]
    seed = _derive(config.seed, 14, 1, index, cell) + 1000 * draw
    noisy = gnoise.add_gaussian(case.test, config.gap_noise_level * case.train.sd, seed=seed)
    Xg, mask = gnoise.add_gaps(
        noisy,
        n_gaps,
        length=(length, length),
        joints=None if whole else joints,
        seed=seed + 1,
        whole_frames=1.0 if whole else 0.0,
    )
    return seed, noisy, Xg, mask


def spike_take(
    case: Case, index: int, cell: int, config: GapConfig, joints: list[int], draw: int = 0
) -> tuple[int, NDArray[np.float64], NDArray[np.bool_]]:
    """The spiked test take of spike cell ``cell`` (``config.spike_swaps[cell]``) of the case at
    ``index``: its seed, the take (noise and spikes) and the mask of the spiked values.
    ``joints``: the joints spikes may hit; ``draw`` k > 0 draws again from seed + 1000 k (the
    evaluation uses draw 0; ``bench/spike_seeds.py`` the others)."""
    seed = _derive(config.seed, 14, 2, index, cell) + 1000 * draw
    sstd = config.spike_level * case.train.sd
    noisy = gnoise.add_gaussian(case.test, sstd, seed=seed)
    Xs, smask = gnoise.add_spikes(
        noisy,
        config.spike_rate,
        config.spike_magnitude,
        swaps=config.spike_swaps[cell],
        seed=seed + 1,
        scale=sstd,
        joints=joints,
    )
    return seed, Xs, smask


def _run_gaps(
    out_dir: Any, data_dir: Any, config: GapConfig, progress: bool, stream: Any, command: str
) -> dict[str, Any]:
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise InputError(f"out_dir {out} exists and is not a folder")
    log = _Log(progress, stream if stream is not None else sys.stderr)
    t0, c0 = time.perf_counter(), time.process_time()
    load0 = _load()
    notes: list[str] = []
    if data_dir is None:
        cases = procedural_cases(config.base)
        source = "procedural motions (gkpca.mocap.procedural), no real data"
    else:
        cases, notes = cases_from_data(data_dir, config.base)
        source = f"{Path(data_dir)} (CMU and Bandai-Namco clips)"
    models: dict[str, _Models] = {}
    rows: list[dict[str, Any]] = []
    for ci, case in enumerate(cases):
        key = case.train.key
        if key not in models:
            models[key] = _Models(case, config, log, len(models))
        m = models[key]
        joints = _bone_joints(case)
        mm = case.mm_per_unit
        sd = case.train.sd
        base = {"case": case.name, "fps": case.fps, "n_test": case.test.shape[0]}
        # ---------------------------------------------------------------- gaps
        gstd = config.gap_noise_level * sd
        for gi, (length, whole, n_gaps) in enumerate(config.gap_cells):
            cell = f"gaps {length} fr" + (", whole frames" if whole else "")
            try:
                seed, noisy, Xg, mask = gap_take(case, ci, gi, config, joints)
            except InputError as exc:
                notes.append(f"{case.name}, {cell}: skipped ({exc})")
                continue
            log(f"{case.name}: {cell}")
            spline = fill_spline(Xg)
            kp = m.kpca[config.gap_noise_level]
            outs: dict[str, Any] = {
                "linear interpolation": _try(fill_linear, Xg),
                SPLINE: (spline, None, "", 0.0),
                "PCA fill (Gløersen 2016 style)": _try(fill_pca, Xg),
            }
            for f, o in _filters(spline, case, config).items():
                outs[f"spline + {f}"] = o
            outs["spline + KPCA (per frame)"] = _try(kp.denoise, spline)
            outs["spline + MotionDenoiser"] = _try(m.default.denoise, spline)
            outs[KPCA_FILL] = _try(_with_info, kp, Xg)
            outs[GK_FILL] = _try(_with_info, m.default, Xg)
            for cand, meth in zip(FILL_CANDIDATES, CANDIDATE_ROWS, strict=True):
                with fill_choice((cand,)):
                    outs[meth] = _try(_with_info, m.default, Xg)
            for meth, (Z, info, err, secs) in outs.items():
                row = {
                    **base,
                    "section": "gaps",
                    "cell": cell,
                    "gap_length": length,
                    "whole_frames": whole,
                    "n_gaps": n_gaps,
                    "noise_std": gstd,
                    "seed": seed,
                    "method": meth,
                    "n_filled": int(mask.sum()),
                    "seconds": secs,
                    "error": err,
                }
                if Z is not None and np.isnan(Z).any():
                    row["error"] = "left NaN in the output"
                    Z = None
                if Z is not None:
                    row["filled_rmse"], row["filled_mm"] = _filled(case.test, Z, mask, mm)
                    row.update(_whole(case, Z))
                    obs = ~mask
                    row["observed_change_rms"] = float(np.sqrt(np.mean((Z - noisy)[obs] ** 2)))
                    fl = getattr(info, "filled", None)
                    row["filled_mask_ok"] = (
                        "" if fl is None else bool(np.array_equal(np.asarray(fl, bool), mask))
                    )
                    counts = fill_counts(getattr(info, "fill_methods", ()))
                    row["fill_methods"] = " ".join(f"{k}:{v}" for k, v in counts.items())
                rows.append(row)
        # ---------------------------------------------------------------- spikes
        sstd = config.spike_level * sd
        for si, swaps in enumerate(config.spike_swaps):
            cell = f"spikes {config.spike_rate:g}, {config.spike_magnitude:g}× std" + (
                f", {swaps:g} swaps" if swaps else ""
            )
            log(f"{case.name}: {cell}")
            seed, Xs, smask = spike_take(case, ci, si, config, joints)
            kp = m.kpca[config.spike_level]
            outs = {"noisy": (Xs, None, "", 0.0)}
            outs.update(_filters(Xs, case, config))
            outs["KPCA (per frame)"] = _try(kp.denoise, Xs)
            outs["MotionDenoiser"] = _try(_with_info, m.default, Xs)
            rig = case.layout.pose_parents
            outs[KPCA_ROBUST] = _try(_robust, kp, Xs, rig)
            outs[ROBUST] = _try(_robust, m.default, Xs, rig)
            for meth, (Z, info, err, secs) in outs.items():
                row = {
                    **base,
                    "section": "spikes",
                    "cell": cell,
                    "spike_rate": config.spike_rate,
                    "spike_magnitude": config.spike_magnitude,
                    "swaps": swaps,
                    "noise_std": sstd,
                    "seed": seed,
                    "method": meth,
                    "n_spiked_joints": int(smask.reshape(len(Xs), -1, 3).any(axis=2).sum()),
                    "seconds": secs,
                    "error": err,
                }
                if Z is not None:
                    row.update(_whole(case, Z))
                    row["spiked_rmse"] = float(np.sqrt(np.mean((Z - case.test)[smask] ** 2)))
                    row["flagged_spiked"], row["flagged_clean"] = _flag_rates(
                        getattr(info, "outliers", None), smask
                    )
                rows.append(row)
    cells = gap_targets(rows)
    out.mkdir(parents=True, exist_ok=True)
    files = {"md": out / "gaps.md", "csv": out / "gaps.csv"}
    write_atomic(files["csv"], csv_bytes(rows, CSV_COLUMNS))
    meta = {
        "command": command,
        "source": source,
        "elapsed": time.perf_counter() - t0,
        "cpu": time.process_time() - c0,
        "load": f"{load0} at the start, {_load()} at the end",
        "notes": notes,
    }
    write_atomic(files["md"], _markdown(rows, cells, cases, config, meta))
    log(f"wrote {files['md']}")
    return {"rows": rows, "cells": cells, "files": files, "notes": notes}


def _whole(case: Case, Z: NDArray[np.float64]) -> dict[str, Any]:
    r = measure(case.test, Z, case.layout, case.fps)
    return {"mse": r["mse"], "mpjpe_mm": r["mpjpe_mm"], "mpjpe": r["mpjpe"]}


# --------------------------------------------------------------------------- targets
def _status(ok: bool | None) -> str:
    return "n/a" if ok is None else ("met" if ok else "MISSED")


def gap_targets(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The issue's targets per (case, cell): status, ratio and bound."""
    by: dict[tuple[str, str], dict[str, dict[str, Any]]] = {}
    for r in rows:
        by.setdefault((r["case"], r["cell"]), {})[r["method"]] = r
    out = []
    for (case, cell), c in by.items():
        r0 = next(iter(c.values()))
        t: dict[str, Any] = {"case": case, "cell": cell, "section": r0["section"]}
        if r0["section"] == "gaps":
            bound = 0.5 if r0["gap_length"] >= 30 else 1.0
            ref = c[SPLINE].get("filled_rmse", float("nan"))
            for name, meth in (("gkpca", GK_FILL), ("kpca", KPCA_FILL)):
                v = c.get(meth, {}).get("filled_rmse")
                t[f"{name}_ratio"] = v / ref if v is not None and ref > 0 else float("nan")
            t["bound"] = bound
            t["reference"] = ref
            cand = {
                name: c.get(meth, {}).get("filled_rmse")
                for name, meth in zip(FILL_CANDIDATES, CANDIDATE_ROWS, strict=True)
            }
            cand = {k: v for k, v in cand.items() if v is not None and np.isfinite(v)}
            best = min(cand, key=lambda k: cand[k]) if cand else ""
            t["oracle"] = best
            t["oracle_ratio"] = cand[best] / ref if best and ref > 0 else float("nan")
            t["fill_methods"] = c.get(GK_FILL, {}).get("fill_methods", "")
            g = c.get(GK_FILL, {})
            oc = g.get("observed_change_rms")
            t["observed_ratio"] = oc / g["noise_std"] if oc is not None else float("nan")
            ok = t["gkpca_ratio"]
            t["status"] = _status(None if not np.isfinite(ok) else bool(ok <= bound))
        else:
            ref = c["Butterworth (test-tuned)"].get("mse", float("nan"))
            rob = c.get(ROBUST, {})
            v = rob.get("mse")
            t["reference"] = ref
            t["gkpca_ratio"] = v / ref if v is not None and ref > 0 else float("nan")
            md = c.get("MotionDenoiser", {}).get("mse")
            t["default_ratio"] = md / ref if md is not None and ref > 0 else float("nan")
            t["bound"] = 0.5
            t["flagged_spiked"] = rob.get("flagged_spiked", "")
            t["flagged_clean"] = rob.get("flagged_clean", "")
            r = t["gkpca_ratio"]
            t["status"] = _status(None if not np.isfinite(r) else bool(r <= 0.5))
            fs, fc = t["flagged_spiked"], t["flagged_clean"]
            t["flag_status"] = _status(
                None if fs == "" or fc == "" else bool(fs >= 0.95 and fc <= 0.01)
            )
        out.append(t)
    return out


# --------------------------------------------------------------------------- files
CSV_COLUMNS = (
    "section",
    "case",
    "cell",
    "method",
    "gap_length",
    "whole_frames",
    "n_gaps",
    "n_filled",
    "spike_rate",
    "spike_magnitude",
    "swaps",
    "n_spiked_joints",
    "noise_std",
    "seed",
    "filled_rmse",
    "filled_mm",
    "observed_change_rms",
    "filled_mask_ok",
    "fill_methods",
    "spiked_rmse",
    "mse",
    "mpjpe",
    "mpjpe_mm",
    "flagged_spiked",
    "flagged_clean",
    "seconds",
    "error",
    "fps",
    "n_test",
)


def _g(v: Any, nd: int = 3) -> str:
    if v is None or v == "" or isinstance(v, str):
        return "" if v is None else str(v)
    f = float(v)
    return "" if not np.isfinite(f) else f"{f:.{nd}g}"


def _pct(v: Any) -> str:
    return "" if v == "" or v is None or not np.isfinite(float(v)) else f"{100 * float(v):.1f}%"


def _table(header: list[str], body: list[list[Any]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return lines + ["| " + " | ".join(str(c) for c in row) + " |" for row in body]


def _machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next(ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name"))
    except (OSError, StopIteration):
        pass
    mem = ""
    try:
        with open("/proc/meminfo") as fh:
            kb = int(next(ln.split()[1] for ln in fh if ln.startswith("MemTotal")))
        mem = f", {kb / 2**20:.0f} GiB"
    except (OSError, StopIteration, ValueError):
        pass
    return f"{platform.machine()} {cpu}, {os.cpu_count()} logical CPUs{mem}"


def _load() -> str:
    try:
        return "/".join(f"{v:.1f}" for v in os.getloadavg())
    except OSError:  # pragma: no cover
        return "?"


def _markdown(
    rows: list[dict[str, Any]],
    cells: list[dict[str, Any]],
    cases: list[Case],
    config: GapConfig,
    meta: dict[str, Any],
) -> str:
    import gkpca

    L: list[str] = ["# gkpca evaluate --section gaps: gaps and spikes (issue 14, item 5)", ""]
    L.append(f"- command: `{meta['command'] or 'gkpca.evaluation.gaps.run_gaps'}`")
    L.append(
        f"- gkpca {getattr(gkpca, '__version__', '?')}, Python {platform.python_version()}, "
        f"NumPy {np.__version__}; {_machine()}"
    )
    L.append(f"- data: {meta['source']}")
    L.append(
        f"- base seed {config.seed} (every row's seed is in gaps.csv); run time "
        f"{meta['elapsed']:.0f} s wall, {meta['cpu']:.0f} s CPU; load average {meta['load']} "
        "(the machine is shared: wall times depend on it)"
    )
    L += ["", "## Protocol", ""]
    L.append(
        "Every model is fitted on the case's clean training motion; the test take is another "
        "trial (cases as in `results.md`). **Gaps**: the clean test take gets i.i.d. noise at "
        f"{config.gap_noise_level:g} × sd, then `gkpca.noise.add_gaps` removes runs of one "
        "joint (a pose 3-block with a non-zero bone; gaps on one joint never touch) or of whole "
        "frames; lengths are in frames at the take's rate. Rows: linear and cubic-spline "
        "interpolation per coordinate (scipy's CubicSpline, not-a-knot, nearest value held "
        "outside the observed range), PCA gap filling in the style of Gløersen & Federolf 2016 "
        "(iterative reconstruction from the take's own components covering 99% of the "
        "variance), the main section's temporal filters on the spline-filled take (test-tuned "
        "against the clean take), per-frame KPCA (tuned on the training motion at the noise "
        "level) and the default `MotionDenoiser` on the spline-filled take, and gkpca's own gap "
        "filling: `denoise` of the take with NaN (KPCA and the default). Errors against the "
        "clean take: RMSE over the filled coordinates, their mean 3-vector error (mm), and the "
        "whole take's MSE per frame."
    )
    L.append("")
    L.append(
        f"**Spikes**: i.i.d. noise at {config.spike_level:g} × sd (std s), then "
        f"`gkpca.noise.add_spikes`: {config.spike_rate:g} of the frames get one joint moved by "
        f"±{config.spike_magnitude:g} s per coordinate (or, in the swap cell, half of them "
        "take another joint's vector). Rows: the spiked take, the temporal filters, per-frame "
        "KPCA, the default, and gkpca's robust path (`denoise(X, robust=True, parents=...)`, "
        "with the test take's rig, `Motion.pose_parents`) with the fraction of spiked joints "
        "it flags (`denoise_info_.outliers`) and of clean joints."
    )
    L.append("")
    for case in cases:
        L.append(
            f"- **{case.name}**: train {case.train.label}; test {case.test_label}; "
            f"{case.fps:g} fps (a gap of n frames lasts n / {case.fps:g} s), sd = "
            f"{case.train.sd:.4g}"
        )
    L += ["", "## Targets", ""]
    L.append(
        "Gaps ≥ 30 frames: filled-coordinate RMSE of gkpca's fill (the default) ≤ 0.5 × cubic "
        "spline; 5 frames: ≤ 1.0 ×. Spikes (2% of frames, 10 × std): whole-take MSE of the "
        "robust path ≤ 0.5 × the test-tuned Butterworth; ≥ 95% of spiked joints flagged, ≤ 1% "
        "of clean joints flagged. 'n/a': the row is missing (gkpca's fill or robust path "
        "raised: see the error column of gaps.csv). 'observed change / noise std': RMS change "
        "of the observed coordinates by gkpca's fill over the noise std (nothing lost: about "
        "1 or below). gkpca's fill chooses per gap among the engine's candidates by "
        "cross-validation on the take (`gkpca::robust::complete_chosen`: observed runs of the "
        "same length hidden and refilled); 'best single fill / spline (oracle)': the best "
        "candidate alone per cell, picked with the clean take (what a perfect single choice "
        "reaches; rows 'MotionDenoiser fill: X only'); 'chosen fills': the engine's choice "
        "per gap (`denoise_info_.fill_methods`; mix: a convex combination)."
    )
    L.append("")
    body = []
    for t in cells:
        if t["section"] != "gaps":
            continue
        body.append(
            [
                t["case"],
                t["cell"],
                _g(t["reference"], 4),
                _g(t["gkpca_ratio"]),
                _g(t["kpca_ratio"]),
                f"≤ {t['bound']:g}",
                _g(t["observed_ratio"]),
                t["status"]
                + (
                    f" (by {t['gkpca_ratio'] / t['bound'] - 1:+.0%})"
                    if t["status"] == "MISSED"
                    else ""
                ),
                f"{_g(t['oracle_ratio'])} ({t['oracle']})" if t["oracle"] else "",
                t["fill_methods"],
            ]
        )
    L += _table(
        [
            "case",
            "cell",
            "spline filled RMSE",
            "default fill / spline",
            "KPCA fill / spline",
            "target",
            "observed change / noise std",
            "status",
            "best single fill / spline (oracle)",
            "chosen fills (gaps)",
        ],
        body,
    )
    L.append("")
    body = []
    for t in cells:
        if t["section"] != "spikes":
            continue
        body.append(
            [
                t["case"],
                t["cell"],
                _g(t["reference"], 4),
                _g(t["default_ratio"]),
                _g(t["gkpca_ratio"]),
                t["status"],
                _pct(t["flagged_spiked"]),
                _pct(t["flagged_clean"]),
                t["flag_status"],
            ]
        )
    L += _table(
        [
            "case",
            "cell",
            "Butterworth MSE",
            "default / Butterworth",
            "robust / Butterworth (≤ 0.5)",
            "status",
            "spiked flagged (≥ 95%)",
            "clean flagged (≤ 1%)",
            "flags",
        ],
        body,
    )
    n = {s: sum(t["status"] == s for t in cells) for s in ("met", "MISSED", "n/a")}
    L += ["", f"- error targets: {n['met']} met, {n['MISSED']} missed, {n['n/a']} n/a"]
    for case in cases:
        L += ["", f"## {case.name}", ""]
        crow = [r for r in rows if r["case"] == case.name]
        gcells = list(dict.fromkeys(r["cell"] for r in crow if r["section"] == "gaps"))
        scells = list(dict.fromkeys(r["cell"] for r in crow if r["section"] == "spikes"))
        by = {(r["method"], r["cell"]): r for r in crow}
        if gcells:
            L.append(
                "Gaps: filled-coordinate RMSE (file units) / mean filled 3-vector error (mm) / "
                "whole-take MSE per frame:"
            )
            L.append("")
            body = []
            for meth in GAP_METHODS:
                line = [meth]
                for c in gcells:
                    r = by.get((meth, c))
                    if r is None or r.get("error"):
                        line.append("error" if r is not None else "")
                    else:
                        line.append(
                            f"{_g(r['filled_rmse'], 3)} / {_g(r['filled_mm'], 3)} / "
                            f"{_g(r['mse'], 3)}"
                        )
                body.append(line)
            L += _table(["method", *gcells], body)
            L.append("")
        if scells:
            L.append("Spikes: whole-take MSE per frame / RMSE on the spiked coordinates:")
            L.append("")
            body = []
            for meth in SPIKE_METHODS:
                line = [meth]
                for c in scells:
                    r = by.get((meth, c))
                    if r is None or r.get("error"):
                        line.append("error" if r is not None else "")
                    else:
                        line.append(f"{_g(r['mse'], 3)} / {_g(r['spiked_rmse'], 3)}")
                body.append(line)
            L += _table(["method", *scells], body)
            L.append("")
    import re

    first: dict[str, tuple[str, int]] = {}
    for r in rows:
        if r.get("error"):
            msg = re.sub(r" at row \d+, column \d+ \(shape \([\d, ]+\)\)", "", r["error"])
            m0, k = first.get(r["method"], (msg, 0))
            first[r["method"]] = (m0, k + 1)
    errs = [f"{m}: {msg} ({k} cells)" for m, (msg, k) in first.items()]
    if errs or meta["notes"]:
        L += ["## Notes", ""]
        L += [f"- {n}" for n in meta["notes"]]
        L += [f"- rows that raised: {e}" for e in errs]
    return "\n".join(L) + "\n"


def cli_run(args: Any) -> int:
    """``gkpca evaluate --section gaps``."""
    if args.data is not None and not Path(args.data).is_dir():
        raise InputError(f"--data {args.data} is not a folder")
    config = GAP_QUICK if args.quick else GapConfig()
    config = replace(config, seed=args.seed, base=replace(config.base, seed=args.seed))
    cmd = "gkpca evaluate --section gaps" + (f" --data {args.data}" if args.data else "")
    cmd += f" --out {args.out}" + (f" --seed {args.seed}" if args.seed else "")
    cmd += " --quick" if args.quick else ""
    res = run_gaps(
        args.out, args.data, config, progress=not getattr(args, "quiet", False), command=cmd
    )
    print(res["files"]["md"])
    return 0
