"""Metrics per result row, the issue's targets per cell, and the written tables.

A row is one (case, noise level, method). Its metrics (:func:`measure`):

- ``mse``: the seed's pose error ``C = 1/N sum_i |x_i - x^_i|^2`` (pose-vector units squared);
- ``mpjpe``: mean per-joint position error (root-relative joint positions rebuilt from the
  pose vectors), file units, and ``mpjpe_mm`` where the unit is known;
- ``accel_error``: mean norm of the difference of joint accelerations (units / s^2), with the
  clean motion's own mean joint acceleration ``clean_accel`` for scale;
- ``bone_error``: mean absolute bone-length error (file units).

A cell is one (case, level). Targets (issue 17), for the new default ``D``:

- ``never worse``: ``mse(D) <= mse(noisy)``;
- ``vs filter``: ``mse(D) <= b × min(mse)`` of the test-tuned Butterworth, Savitzky–Golay and
  Gaussian, ``b = 0.8`` at levels >= 0.1 and 1.0 below;
- ``jitter`` (level 0.5 only): ``accel_error(D) <= 2 × clean_accel``.
"""

from __future__ import annotations

import csv
import io
import os
import platform
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .._base import mean_squared_error
from .methods import DEFAULT, FILTERS, MODELS, TUNED_FILTERS

__all__ = ["measure", "targets", "csv_bytes", "markdown", "CSV_COLUMNS", "METHOD_ORDER"]

#: Every method row, in table order.
METHOD_ORDER = ("noisy",) + FILTERS + MODELS

CSV_COLUMNS = (
    "case",
    "motion",
    "protocol",
    "method",
    "level",
    "noise_std",
    "seed",
    "mse",
    "mpjpe",
    "mpjpe_mm",
    "accel_error",
    "accel",
    "clean_accel",
    "bone_error",
    "params",
    "denoise_seconds",
    "frames_per_second",
    "noise_estimate",
    "n_fallback",
    "error",
    "n_train",
    "n_test",
    "n_values",
    "fps",
)


# --------------------------------------------------------------------------- metrics
def measure(
    clean: NDArray[np.float64], Z: NDArray[np.float64], layout: Any, fps: float
) -> dict[str, Any]:
    """The metrics of one output ``Z`` against the clean poses (:mod:`gkpca.metrics`; joint
    positions relative to the body root from the pose vectors, in ``layout``'s pose layout;
    millimetres when ``layout.unit_mm`` is known).

    Examples
    --------
    >>> from gkpca.mocap import procedural
    >>> m = procedural.walking(n_frames=30, seed=0)
    >>> r = measure(m.poses, m.poses, m, m.fps)
    >>> r["mse"], r["mpjpe"], r["accel_error"], r["bone_error"]
    (0.0, 0.0, 0.0, 0.0)
    """
    from .. import metrics

    unit_mm = getattr(layout, "unit_mm", None)
    mpjpe = metrics.mpjpe(Z, clean, layout=layout)
    if clean.shape[0] >= 3:
        acc_err = metrics.acceleration_error(Z, clean, fps, layout=layout)
        acc = metrics.mean_acceleration(Z, fps, layout=layout)
        clean_acc = metrics.mean_acceleration(clean, fps, layout=layout)
    else:
        acc_err = acc = clean_acc = float("nan")
    return {
        "mse": mean_squared_error(clean, Z),
        "mpjpe": mpjpe,
        "mpjpe_mm": "" if unit_mm is None else mpjpe * float(unit_mm),
        "accel_error": acc_err,
        "accel": acc,
        "clean_accel": clean_acc,
        "bone_error": float(np.mean(metrics.bone_length_error(Z, clean))),
    }


# --------------------------------------------------------------------------- targets
def _status(ok: bool | None) -> str:
    return "n/a" if ok is None else ("ok" if ok else "MISS")


def targets(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """The issue's targets per cell (see the module docstring); one dict per (case, level).

    Each has ``never_worse``, ``vs_filter`` and ``jitter`` (``"ok"``, ``"MISS"`` or ``"n/a"``;
    ``jitter`` is ``""`` away from level 0.5), the ratios they test and the best filter.
    """
    cells: dict[tuple[str, float], dict[str, dict[str, Any]]] = {}
    for r in rows:
        cells.setdefault((r["case"], float(r["level"])), {})[r["method"]] = r
    out = []
    for (case, level), c in cells.items():
        noisy = c["noisy"]["mse"]
        filt = {m: c[m]["mse"] for m in TUNED_FILTERS if m in c}
        best = min(filt, key=lambda m: filt[m]) if filt else ""
        bound = 0.8 if level >= 0.1 - 1e-12 else 1.0
        d = c.get(DEFAULT)
        t: dict[str, Any] = {
            "case": case,
            "level": level,
            "noisy_mse": noisy,
            "best_filter": best,
            "best_filter_mse": filt.get(best, float("nan")),
            "filter_bound": bound,
            "default_mse": d["mse"] if d else float("nan"),
        }
        t["vs_noisy"] = t["default_mse"] / noisy if d and noisy > 0 else float("nan")
        t["vs_filter"] = t["default_mse"] / t["best_filter_mse"] if d and best else float("nan")
        t["never_worse"] = _status(None if d is None else d["mse"] <= noisy)
        t["beats_filter"] = _status(None if d is None or not best else t["vs_filter"] <= bound)
        if abs(level - 0.5) < 1e-12:
            ratio = d["accel_error"] / d["clean_accel"] if d else float("nan")
            t["accel_ratio"] = ratio
            t["jitter"] = _status(None if d is None else bool(ratio <= 2.0))
        else:
            t["accel_ratio"] = ""
            t["jitter"] = ""
        if d is not None and d.get("error"):  # the new default raised: every target fails
            for k in ("never_worse", "beats_filter", "jitter"):
                t[k] = "FAIL (error)" if t[k] else ""
        out.append(t)
    return out


# --------------------------------------------------------------------------- files
def _fmt(v: Any) -> str:
    if isinstance(v, (float, np.floating)):
        return "" if not np.isfinite(v) else f"{float(v):.6g}"
    return str(v)


def csv_bytes(
    rows: list[dict[str, Any]], columns: tuple[str, ...] | list[str] = CSV_COLUMNS
) -> bytes:
    """``results.csv``: one row per (case, level, method), every metric (long form); the
    ``columns`` in that order (``gaps.csv`` has its own)."""
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(columns), extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({c: _fmt(r.get(c, "")) for c in columns})
    return buf.getvalue().encode()


def _table(header: Sequence[str], body: Sequence[Sequence[Any]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    return lines + ["| " + " | ".join(str(c) for c in row) + " |" for row in body]


def _g(v: Any, nd: int = 3) -> str:
    if v == "" or v is None:
        return ""
    if isinstance(v, str):
        return v
    f = float(v)
    return "" if not np.isfinite(f) else f"{f:.{nd}g}"


def _cell(row: dict[str, Any] | None, key: str, nd: int) -> str:
    if row is None:
        return ""
    if row.get("error"):
        return "error"
    return _g(row.get(key, ""), nd)


def _matrix(
    rows: list[dict[str, Any]], case: str, levels: Sequence[float], key: str, nd: int = 3
) -> list[str]:
    by = {(r["method"], float(r["level"])): r for r in rows if r["case"] == case}
    methods = [
        m
        for m in METHOD_ORDER
        if any(by.get((m, lv), {}).get(key) or by.get((m, lv), {}).get("error") for lv in levels)
    ]
    body = []
    for m in methods:
        body.append([m] + [_cell(by.get((m, lv)), key, nd) for lv in levels])
    return _table(["method"] + [f"{lv:g} × sd" for lv in levels], body)


def _kwargs(params: Sequence[tuple[str, Any]]) -> str:
    return "".join(f", {k}={v!r}" for k, v in params)


def markdown(
    rows: list[dict[str, Any]],
    cells: list[dict[str, Any]],
    cases: list[Any],
    config: Any,
    meta: dict[str, Any],
) -> bytes:
    """``results.md``: protocol, the targets per cell, the tables per case, speed, notes."""
    from .. import __version__

    levels = list(config.levels)
    L = ["# gkpca evaluate: de-noising real motion (issue 17, item 6)", ""]
    L += [
        f"- command: `{meta.get('command', '')}`",
        f"- gkpca {__version__}, Python {platform.python_version()}, NumPy {np.__version__}; "
        f"{platform.machine()}, {os.cpu_count()} logical CPUs ({platform.platform()})",
        f"- data: {meta.get('source', '')}",
        f"- base seed {config.seed} (the noise seed of every row is in results.csv); run time "
        f"{meta.get('elapsed', float('nan')):.0f} s wall, "
        f"{meta.get('cpu', float('nan')):.0f} s CPU (all threads); load average "
        f"{meta.get('load', '?')} (the machine is shared: wall times depend on it)",
        "",
        "## Protocol",
        "",
        "Models are fitted on clean training motion and de-noise a clean test motion with "
        "i.i.d. Gaussian noise added in pose space (std = level × sd, sd = the mean "
        "per-coordinate std of the training poses; one seed per case and level)."
        + (
            " Cases named '..., noise on the skeleton' get that noise projected onto the rigid "
            "skeleton (joint rotations fitted to the noisy poses, bone lengths kept: what a "
            "take written as BVH by `gkpca noise` holds, so what de-noising a file meets; the "
            "noise along each bone is gone, about half the pose-space noise's MSE is left)."
            if "skeleton" in config.noise_models
            else ""
        )
        + " Temporal filters see only the noisy test clip. 'Test-tuned' filters pick, per clip "
        "and level, the grid value closest to the clean clip (a best case no user has): "
        "Butterworth order 2 "
        f"cutoffs {list(config.butterworth_cutoffs)} Hz below 0.45 × fps plus Winter's cutoff; "
        f"Savitzky–Golay polyorder {config.savgol_polyorder}, windows "
        f"{list(config.savgol_windows)} frames; Gaussian sigma {list(config.gaussian_sigmas)} "
        "frames. 'Butterworth (Winter)' is order 2 with the cutoff from Winter's residual "
        "analysis of the noisy clip. The seed's PCA, KPCA and GKPCA (30%) are tuned as "
        "`gkpca reproduce` tunes them: on the training motion only (held-out blocks, "
        f"{config.n_splits} splits, synthetic noise at the tested level: they are told the true "
        f"noise level), sigma {list(config.sigma_factors)} × the median distance, k in "
        f"{list(config.k_values)}. scikit-learn's KernelPCA (rbf, fit_inverse_transform=True) "
        f"is tuned the same way over sigma {list(config.sklearn_sigma_factors)} × median, alpha "
        f"{list(config.sklearn_alphas)}, k {list(config.sklearn_k_values)}. The new default, "
        f"`gkpca.MotionDenoiser(fps=...{_kwargs(config.default_params)})`, is fitted once per "
        "training set and told nothing about the noise.",
        "",
        "Metrics: pose MSE per frame (the seed's C = 1/N sum |x - x^|^2); mean per-joint "
        "position error (root-relative joints rebuilt from the pose vectors; file units and mm); "
        "acceleration error (mean norm of the joint-acceleration difference, units/s^2; the "
        "clean motion's own mean joint acceleration is given for scale); mean bone-length "
        "error (file units).",
        "",
    ]
    for c in cases:
        mm = f"{c.mm_per_unit:.4g} mm per unit" if c.mm_per_unit else "unit unknown"
        L.append(
            f"- **{c.name}**: train {c.train.label}; test {c.test_label}; {c.fps:g} fps, {mm}, "
            f"sd = {c.train.sd:.4g}"
        )
    L += ["", "## Targets per cell (new default)", ""]
    L += [
        "never worse: MSE ≤ noisy; vs filter: MSE ≤ 0.8 × the best test-tuned filter at "
        "≥ 0.1 × sd, ≤ 1.0 × below; jitter (0.5 × sd): acceleration error ≤ 2 × the clean "
        "motion's mean joint acceleration.",
        "",
    ]
    body = []
    for t in cells:
        body.append(
            [
                t["case"],
                f"{t['level']:g}",
                _g(t["noisy_mse"], 4),
                _g(t["default_mse"], 4),
                f"{_g(t['best_filter_mse'], 4)} ({t['best_filter'].split(' (')[0]})",
                _g(t["vs_noisy"]),
                f"{_g(t['vs_filter'])} (≤ {t['filter_bound']:g})",
                _g(t["accel_ratio"]),
                t["never_worse"],
                t["beats_filter"],
                t["jitter"],
            ]
        )
    L += _table(
        [
            "case",
            "level",
            "noisy",
            "default",
            "best tuned filter",
            "default / noisy",
            "default / filter",
            "accel err / clean accel",
            "never worse",
            "vs filter",
            "jitter",
        ],
        body,
    )
    L.append("")
    ratio = {"never_worse": "vs_noisy", "beats_filter": "vs_filter", "jitter": "accel_ratio"}
    for key in ("never_worse", "beats_filter", "jitter"):
        vals = [t[key] for t in cells if t[key]]
        n_fail = sum(v.startswith("FAIL") for v in vals)
        miss = [
            f"{t['case']} {t['level']:g} ({_g(t[ratio[key]])})" for t in cells if t[key] == "MISS"
        ]
        L.append(
            f"- {key.replace('_', ' ')}: {vals.count('ok')} ok, {vals.count('MISS')} miss, "
            f"{vals.count('n/a')} n/a, {n_fail} failed (error) of {len(vals)} cells"
            + (f"; misses (ratio): {', '.join(miss)}" if miss else "")
        )
    L.append("")
    metric_tables = (
        ("mse", "pose MSE per frame", 4),
        ("mpjpe_mm", "mean per-joint position error (mm)", 3),
        ("accel_error", "acceleration error (units/s^2)", 3),
        ("bone_error", "bone-length error (file units)", 3),
    )
    for c in cases:
        L += [f"## {c.name}", ""]
        for key, title, nd in metric_tables:
            if key == "mpjpe_mm" and not c.mm_per_unit:
                key, title = "mpjpe", "mean per-joint position error (file units)"
            L += [f"{title}:", ""]
            L += _matrix(rows, c.name, levels, key, nd)
            L.append("")
        clean_acc = next((r["clean_accel"] for r in rows if r["case"] == c.name), float("nan"))
        L += [f"Clean motion's mean joint acceleration: {_g(clean_acc)} units/s^2.", ""]
        L += ["Chosen settings:", ""]
        L += _matrix(rows, c.name, levels, "params", 0)
        L.append("")
    L += ["## Speed of the new default", ""]
    sp = meta.get("speed", [])
    if sp:
        L += _table(
            [
                "training set",
                "frames",
                "fit s (tuning included)",
                "fit CPU s",
                "de-noising frames/s",
                "frames per CPU s",
            ],
            [
                [
                    s["key"],
                    s["n_train"],
                    _g(s["fit_seconds"]),
                    _g(s["fit_cpu"]),
                    _g(s["fps"]),
                    _g(s["fps_cpu"]),
                ]
                for s in sp
            ],
        )
        L += [
            "",
            "De-noising speed: the test clips' frames over the wall (and CPU, all threads) time "
            "of `denoise`, all levels of the training set's cases, one call each. The machine is "
            "shared with other jobs (load average above): wall times are upper bounds.",
            "",
        ]
    else:
        L += ["Not measured (no new default).", ""]
    other = meta.get("fit_seconds", {})
    if other:
        L += ["Other fits (seconds): " + "; ".join(f"{k}: {v:.1f}" for k, v in other.items()), ""]
    notes = meta.get("notes", [])
    if notes:
        L += ["## Notes", ""] + [f"- {n}" for n in notes] + [""]
    L += ["Files: results.md, results.csv, results.png.", ""]
    return "\n".join(L).encode()
