"""The evaluation's figure: error against noise level per case, every method."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np

from .._fsutil import write_atomic
from .methods import DEFAULT
from .report import METHOD_ORDER

__all__ = ["plot"]

_STYLE: dict[str, tuple[str, str]] = {
    "noisy": ("black", "--"),
    "Butterworth (Winter)": ("tab:olive", ":"),
    "Butterworth (test-tuned)": ("tab:green", "-"),
    "Savitzky-Golay (test-tuned)": ("tab:cyan", "-"),
    "Gaussian (test-tuned)": ("tab:purple", "-"),
    "RTS smoother": ("tab:brown", ":"),
    "PCA": ("tab:orange", "--"),
    "scikit-learn KernelPCA": ("tab:pink", "--"),
    "KPCA": ("tab:blue", "--"),
    "GKPCA (30%)": ("navy", "-."),
    DEFAULT: ("tab:red", "-"),
}


def plot(rows: list[dict[str, Any]], cases: list[str], path: Path) -> Path:
    """Write a PNG: pose MSE (top) and acceleration error / clean acceleration (bottom)
    against the noise level, one column per case (log-log axes)."""
    from ..viz import _pyplot

    plt = _pyplot()
    n = max(1, len(cases))
    fig, axes = plt.subplots(2, n, figsize=(4.2 * n, 7.4), squeeze=False)
    for j, case in enumerate(cases):
        sub = [r for r in rows if r["case"] == case]
        for m in METHOD_ORDER:
            pts = sorted((float(r["level"]), r) for r in sub if r["method"] == m)
            if not pts:
                continue
            x = np.array([p[0] for p in pts])
            colour, ls = _STYLE.get(m, ("k", "-"))
            marker = "o" if m == DEFAULT else ("." if "tuned" in m else "")
            lw = 2.4 if m == DEFAULT else 1.2
            mse = np.array([p[1]["mse"] for p in pts], dtype=float)
            acc = np.array([p[1]["accel_error"] / p[1]["clean_accel"] for p in pts], dtype=float)
            kw = dict(color=colour, lw=lw, marker=marker, ms=5, label=m)
            axes[0][j].plot(x, mse, ls, **kw)
            axes[1][j].plot(x, acc, ls, **kw)
        axes[0][j].set_title(case, fontsize=10)
        axes[1][j].axhline(2.0, color="tab:red", lw=0.8, ls=":")
        for i, label in enumerate(("pose MSE per frame", "accel. error / clean accel.")):
            ax = axes[i][j]
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.grid(alpha=0.3, which="both")
            ax.set_xlabel("noise std (× mean coordinate sd)")
            if j == 0:
                ax.set_ylabel(label)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(6, len(labels)), fontsize=8)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    write_atomic(path, buf.getvalue())
    return path
