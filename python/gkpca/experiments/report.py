"""The written results: the checks of the seed's claims, ``results.csv`` and ``results.md``."""

from __future__ import annotations

import csv
import io
import os
import platform
from collections.abc import Sequence
from typing import Any

import numpy as np

from .protocol import CSV_COLUMNS, Config, Trial


# ------------------------------------------------------------------------------- checks
def _checks(rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The seed's claims, cell by cell (a cell: motion, protocol, noise level)."""
    cells: dict[tuple[str, str, float], dict[str, dict[str, Any]]] = {}
    for r in rows:
        if r["experiment"] == "figure2":
            cells.setdefault((r["motion"], r["protocol"], r["noise_level"]), {})[r["method"]] = r
    out: dict[str, Any] = {}
    claims = {
        "KPCA below PCA": lambda c: c["KPCA"]["mse"] < c["PCA"]["mse"],
        "GKPCA below PCA": lambda c: c["GKPCA"]["mse"] < c["PCA"]["mse"],
        "GKPCA within 5% of KPCA": lambda c: c["GKPCA"]["mse"] <= 1.05 * c["KPCA"]["mse"],
        "GKPCA de-noising time <= 0.35 x KPCA's": lambda c: (
            c["GKPCA"]["seconds"] <= 0.35 * c["KPCA"]["seconds"]
        ),
    }
    for name, test in claims.items():
        misses = [f"{m} {p} {lv:g}" for (m, p, lv), c in sorted(cells.items()) if not test(c)]
        out[name] = {"cells": len(cells), "misses": misses}
    cost = [r for r in rows if r["experiment"] == "figure3_cost"]
    for name in ("KPCA", "GKPCA"):
        pts = sorted((r["x"], r["seconds_per_pose"]) for r in cost if r["method"] == name)
        if len(pts) >= 3:
            x, y = np.array(pts).T
            b, a = np.polyfit(x, y, 1)
            r2 = 1.0 - np.sum((y - (a + b * x)) ** 2) / max(np.sum((y - y.mean()) ** 2), 1e-300)
            out[f"{name} cost linear in N"] = {"slope": b, "intercept": a, "r2": r2}
    return out


def _fmt(v: Any) -> str:
    if isinstance(v, (float, np.floating)):
        return "" if not np.isfinite(v) else f"{float(v):.6g}"
    return str(v)


def _csv(rows: list[dict[str, Any]]) -> bytes:
    buf = io.StringIO()
    cols = list(CSV_COLUMNS) + ["fit_seconds", "cv_mse", "params"]
    w = csv.DictWriter(buf, fieldnames=cols, extrasaction="ignore", lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({c: _fmt(r.get(c, "")) for c in cols})
    return buf.getvalue().encode()


def _md_table(header: Sequence[str], body: Sequence[Sequence[Any]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in body]
    return lines


def _f(v: Any, nd: int = 4) -> str:
    return "" if v == "" or v is None else f"{float(v):.{nd}g}"


def _markdown(
    rows: list[dict[str, Any]],
    checks: dict[str, Any],
    trials: list[Trial],
    config: Config,
    source: str,
    elapsed: float,
    extra: dict[str, Any],
) -> bytes:
    """``results.md``: one section per experiment."""
    L = _md_header(trials, config, source, elapsed)
    L += _md_figure2(rows)
    L += _md_claims(checks)
    L += _md_figure3_feature(rows, extra)
    L += _md_figure3_cost(rows)
    L += _md_fraction(rows)
    L += _comparison_markdown(rows, config, extra)
    L += ["Files: figure2.png, figure3.png, fraction.png, results.csv, results.md.", ""]
    return "\n".join(L).encode()


def _md_header(trials: list[Trial], config: Config, source: str, elapsed: float) -> list[str]:
    """The title, the versions and machine, the data and the protocol."""
    from .. import __version__

    L: list[str] = ["# gkpca reproduce: the seed's experiments", ""]
    L += [
        f"- gkpca {__version__}, Python {platform.python_version()}, NumPy {np.__version__}",
        f"- machine: {platform.machine()}, {platform.processor() or platform.platform()}, "
        f"{os.cpu_count()} logical CPUs ({platform.platform()})",
        f"- data: {source}",
        f"- base seed {config.seed} (derived seeds per row in results.csv), "
        f"run time {elapsed:.0f} s",
        "",
        "Protocol: every method is tuned on its training trial only (held-out contiguous "
        f"blocks, {config.n_splits} splits, synthetic noise at the tested level), then refitted "
        "on the whole training trial and applied once. Noise std = level x the mean "
        "per-coordinate sd of the training poses. MSE is C = 1/N sum_i |x_i - x^_i|^2 "
        "(squared pose-vector error per frame). Times: single-thread de-noising, fastest "
        f"of {config.timing_repeats}.",
        "",
    ]
    for t in trials:
        L.append(
            f"- {t.motion}: train {t.train_label}; test {t.test_label}"
            + (f"; cost: {t.cost_label}" if t.cost_label else "")
        )
    return L


def _md_figure2(rows: list[dict[str, Any]]) -> list[str]:
    """Figure 2: the MSE table with the checks per cell, and the tuned settings."""
    L: list[str] = []
    L += ["", "## Figure 2: pose-space MSE", ""]
    cells: dict[tuple[str, str, float], dict[str, dict[str, Any]]] = {}
    for r in rows:
        if r["experiment"] == "figure2":
            cells.setdefault((r["motion"], r["protocol"], r["noise_level"]), {})[r["method"]] = r
    body = []
    for (m, p, lv), c in cells.items():
        ratio = c["GKPCA"]["mse"] / c["KPCA"]["mse"]
        tr = c["GKPCA"]["seconds"] / c["KPCA"]["seconds"]
        miss = []
        if not c["KPCA"]["mse"] < c["PCA"]["mse"]:
            miss.append("KPCA>=PCA")
        if not c["GKPCA"]["mse"] < c["PCA"]["mse"]:
            miss.append("GKPCA>=PCA")
        if ratio > 1.05:
            miss.append("GKPCA>1.05 KPCA")
        if tr > 0.35:
            miss.append("time>0.35")
        body.append(
            [
                m,
                p,
                f"{lv:g}",
                _f(c["noisy"]["noise_std"]),
                _f(c["noisy"]["mse"]),
                _f(c["PCA"]["mse"]),
                _f(c["KPCA"]["mse"]),
                _f(c["GKPCA"]["mse"]),
                f"{ratio:.3f}",
                f"{tr:.2f}",
                "ok" if not miss else "MISS: " + ", ".join(miss),
            ]
        )
    L += _md_table(
        [
            "motion",
            "protocol",
            "level",
            "noise std",
            "noisy",
            "PCA",
            "KPCA",
            "GKPCA 30%",
            "GKPCA/KPCA",
            "time GKPCA/KPCA",
            "checks",
        ],
        body,
    )
    L += [
        "",
        "Tuned settings (training data only; sigma as a multiple of the median pairwise "
        "distance of the training poses):",
        "",
    ]
    body = []
    seen = set()
    for r in rows:
        if r["experiment"] != "figure2" or r["protocol"] != "different-trial":
            continue
        key = (r["motion"], r["noise_level"])
        if key in seen:
            continue
        seen.add(key)
        c = cells[(r["motion"], r["protocol"], r["noise_level"])]
        body.append(
            [
                r["motion"],
                f"{r['noise_level']:g}",
                c["PCA"]["n_components"],
                f"{c['KPCA']['n_components']} / {_f(c['KPCA']['sigma_factor'], 3)}",
                f"{c['GKPCA']['n_components']} / {_f(c['GKPCA']['sigma_factor'], 3)}"
                f" (M = {c['GKPCA']['n_basis']})",
            ]
        )
    L += _md_table(["motion", "level", "PCA k", "KPCA k / sigma", "GKPCA k / sigma"], body)
    return L


def _md_claims(checks: dict[str, Any]) -> list[str]:
    """The checks of the seed's claims (cells that miss named)."""
    L: list[str] = []
    L += ["", "## The seed's claims, checked", ""]
    for name, v in checks.items():
        if "misses" in v:
            n_ok = v["cells"] - len(v["misses"])
            L.append(
                f"- {name}: {n_ok}/{v['cells']} cells"
                + (f"; misses: {', '.join(v['misses'])}" if v["misses"] else "")
            )
        else:
            L.append(
                f"- {name}: slope {v['slope'] * 1e6:.4g} us per pose per training frame, "
                f"intercept {v['intercept'] * 1e3:.3g} ms, R^2 = {v['r2']:.4f}"
            )
    return L


def _md_figure3_feature(rows: list[dict[str, Any]], extra: dict[str, Any]) -> list[str]:
    """Figure 3 (top): feature-space noise against pose-space MSE."""
    L: list[str] = []
    L += ["", "## Figure 3 (top): feature-space noise (walking)", ""]
    fe = [r for r in rows if r["experiment"] == "figure3_feature"]
    levels = sorted({r["noise_level"] for r in fe})
    by = {(r["method"], r["noise_level"]): r for r in fe}
    body = []
    for f in levels:
        k, g = by.get(("KPCA", f)), by.get(("GKPCA", f))
        body.append(
            [
                f"{f:g}",
                _f(k["x"]) if k else "",
                _f(k["mse"]) if k else "",
                _f(g["x"]) if g else "",
                _f(g["mse"]) if g else "",
            ]
        )
    L += _md_table(
        [
            "target feature mse",
            "KPCA feature mse",
            "KPCA pose mse",
            "GKPCA feature mse",
            "GKPCA pose mse",
        ],
        body,
    )
    L += [
        "",
        f"Self-check: with no feature noise the NumPy fixed point used here matches "
        f"gkpca's de-noiser to {extra.get('preimage_check', float('nan')):.2g} (max abs).",
        "",
    ]
    return L


def _md_figure3_cost(rows: list[dict[str, Any]]) -> list[str]:
    """Figure 3 (bottom): de-noising cost against the training-set size."""
    L: list[str] = []
    L += ["## Figure 3 (bottom): de-noising cost vs training-set size", ""]
    co = [r for r in rows if r["experiment"] == "figure3_cost"]
    byc = {(r["method"], r["x"]): r for r in co}
    body = []
    for n in sorted({r["x"] for r in co}):
        k, g = byc.get(("KPCA", n)), byc.get(("GKPCA", n))
        body.append(
            [
                n,
                _f(1e3 * k["seconds_per_pose"]) if k else "",
                _f(k["n_iter"], 3) if k else "",
                g["n_basis"] if g else "",
                _f(1e3 * g["seconds_per_pose"]) if g else "",
                _f(g["n_iter"], 3) if g else "",
                f"{g['seconds'] / k['seconds']:.2f}" if k and g else "",
            ]
        )
    L += _md_table(
        [
            "N",
            "KPCA ms/pose",
            "KPCA iters",
            "GKPCA M",
            "GKPCA ms/pose",
            "GKPCA iters",
            "GKPCA/KPCA",
        ],
        body,
    )
    return L


def _md_fraction(rows: list[dict[str, Any]]) -> list[str]:
    """The fraction sweep: GKPCA's error and time relative to KPCA's."""
    L: list[str] = []
    L += ["", "## Fraction sweep (different trial, moderate noise)", ""]
    fr = [r for r in rows if r["experiment"] == "fraction"]
    body = []
    for r in fr:
        kp = next(x for x in fr if x["motion"] == r["motion"] and x["method"] == "KPCA")
        body.append(
            [
                r["motion"],
                r["method"],
                _f(r["x"], 3),
                r["n_basis"] or r["n_train"],
                r["n_components"],
                _f(r["mse"]),
                f"{r['mse'] / kp['mse']:.3f}",
                f"{r['seconds'] / kp['seconds']:.2f}",
            ]
        )
    L += _md_table(
        ["motion", "method", "fraction", "M", "k", "mse", "mse / KPCA", "time / KPCA"], body
    )
    L += ["", "Sigma and k are KPCA's tuned values (k capped at M) for every fraction.", ""]
    return L


def _comparison_markdown(
    rows: list[dict[str, Any]], config: Config, extra: dict[str, Any]
) -> list[str]:
    r_cmp = [r for r in rows if r["experiment"] == "methods"]
    if not r_cmp:
        return []
    L = ["## Pre-images, temporal windows and scikit-learn's KernelPCA", ""]
    L += [
        "Each row is tuned on the training trial only (subsampled to at most "
        f"{config.compare_max_frames} frames; {config.n_splits} held-out contiguous blocks, all "
        "their frames, the same synthetic noise for every method; windowed models fit on the "
        "frames on each side of a block separately, never on windows across the cut), refitted "
        "on the whole training trial and applied once to the noisy test trial. Grids: sigma "
        f"factors {list(config.compare_sigma_factors)} of the median distance (between windows "
        f"for windowed models), k in {list(config.compare_k_values)}, windows "
        f"{list(config.compare_windows)} (the windowed fixed point with sigma factors "
        f"{list(config.compare_window_sigma_factors)}), Kwok-Tsang per frame with n_neighbors "
        f"in {list(config.compare_kt_neighbors)}, learned pre-image width 1 or 2 x the median "
        f"feature-space distance and alpha in {list(config.compare_alphas)}; scikit-learn "
        "KernelPCA (rbf, fit_inverse_transform=True): gamma = 1/(2 sigma^2) on the same sigma "
        f"factors, alpha in {list(config.compare_sklearn_alphas)}, the same k. 'gkpca tuned' is "
        "the candidate with the best cross-validated error over all the gkpca searches (PCA, "
        "KPCA, GKPCA, all pre-images and windows): what the tuner picks from training data.",
        "",
    ]
    if extra.get("comparison_note"):
        L += [f"Note: {extra['comparison_note']}", ""]
    body = []
    for r in r_cmp:
        cell = [
            x for x in r_cmp if x["motion"] == r["motion"] and x["noise_level"] == r["noise_level"]
        ]
        pca = next((x["mse"] for x in cell if x["method"] == "PCA"), float("nan"))
        skl = next((x["mse"] for x in cell if x["method"] == "scikit-learn KernelPCA"), None)
        body.append(
            [
                r["motion"],
                _f(r["noise_level"], 3),
                r["method"],
                _f(r["mse"]),
                _f(r.get("cv_mse", "")),
                f"{r['mse'] / pca:.3f}",
                "" if skl is None else f"{r['mse'] / skl:.3f}",
                r.get("picked") or r.get("params", ""),
            ]
        )
    L += _md_table(
        ["motion", "level", "method", "test mse", "cv mse", "/ PCA", "/ sklearn", "parameters"],
        body,
    )
    L.append("")
    return L
