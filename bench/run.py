"""``make bench``: gkpca against scikit-learn, NumPy and the machine's own limits, in one run.

Sections (each printed as a Markdown table, all collected in ``bench/results.md``):

1. machine: CPU model and cores (``/proc/cpuinfo``), memory, load average during the run;
   numpy's GEMM rate (f64 matmul, 2000^3) and the exponential throughput of gkpca's kernel
   (a Gaussian block with d = 1, where the GEMM is negligible);
2. KPCA fit + de-noise on CMU 13_17 (all frames as training, 1000 noisy poses, noise std 0.5,
   k = 32, sigma = median distance) against scikit-learn ``KernelPCA`` (rbf,
   ``fit_inverse_transform=True``, ``eigen_solver`` arpack and randomized), with each method's
   de-noising MSE;
3. kernel block ``K(X, X)`` GFLOP/s (GEMM flops ``2 n^2 d``) against numpy's GEMM rate on the
   same shape and against a NumPy kernel block;
4. de-noising throughput (poses/s) at training sizes 600, 1500, 4840 and for GKPCA (30% basis)
   against a vectorised NumPy version of the same fixed point (same tolerance, same
   expansion gamma, active set shrinking), and against a roofline from the measured GEMM rate
   and exp throughput;
5. greedy selection (d = 90, M = 1000) at N = 20k, 200k, 1M (``--quick``: no 1M): time, peak
   resident memory (one fresh process per size), the fitted growth exponent; the
   step-by-step reference at 20k for comparison;
6. a log-log plot of cost against N for fit, selection and de-noising (``out/bench.png``).

The machine may be shared: every figure is the minimum over ``--repeat`` runs.

Usage: ``python bench/run.py [--quick] [--repeat 3] [--out bench/results.md]``
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

import gkpca
from gkpca import _core, mocap

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import bench_select  # noqa: E402  (the selection child lives there)

ROOT = HERE.parent
GIB = 1024.0**3


# -- helpers -------------------------------------------------------------------------------------
def data_dir() -> Path:
    env = os.environ.get("GKPCA_DATA")
    root = Path(env) if env else ROOT.parent / "shared" / "data"
    return root / "cmu"


def best_of(f: Callable[[], Any], repeat: int) -> tuple[float, Any]:
    """Minimum wall time over ``repeat`` calls, and the last result."""
    times, out = [], None
    for _ in range(max(1, repeat)):
        t0 = time.perf_counter()
        out = f()
        times.append(time.perf_counter() - t0)
    return min(times), out


def table(head: list[str], rows: list[list[Any]]) -> str:
    def cell(v: Any) -> str:
        if isinstance(v, float):
            if v != 0 and (abs(v) >= 1e5 or abs(v) < 1e-3):
                return f"{v:.3g}"
            return f"{v:.3f}" if abs(v) < 10 else f"{v:.1f}"
        return str(v)

    lines = ["| " + " | ".join(head) + " |", "|" + "|".join("---" for _ in head) + "|"]
    lines += ["| " + " | ".join(cell(v) for v in r) + " |" for r in rows]
    return "\n".join(lines)


class Report:
    def __init__(self) -> None:
        self.parts: list[str] = []

    def add(self, text: str) -> None:
        print(text, flush=True)
        print(flush=True)
        self.parts.append(text)

    def markdown(self) -> str:
        return "\n\n".join(self.parts) + "\n"


# -- 1. machine ----------------------------------------------------------------------------------
def machine() -> dict[str, Any]:
    model = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    mem = float("nan")
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal"):
                mem = int(line.split()[1]) * 1024 / GIB
    except OSError:
        pass
    return {
        "cpu": model,
        "cores": os.cpu_count(),
        "mem_gib": mem,
        "python": platform.python_version(),
        "numpy": np.__version__,
        "load": os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan"),
    }


def gemm_rate(repeat: int, m: int = 2000, k: int = 2000, n: int = 2000) -> float:
    rng = np.random.default_rng(0)
    a, b = rng.random((m, k)), rng.random((k, n))
    t, _ = best_of(lambda: a @ b, repeat + 2)
    return 2.0 * m * k * n / t / 1e9


def exp_rate(repeat: int) -> tuple[float, float]:
    """Exponentials per second: gkpca's Gaussian kernel at d = 1 on cache-sized blocks (so
    that neither the rank-1 GEMM nor memory traffic dominates), and numpy's np.exp (one
    thread, times the number of cores)."""
    a = np.linspace(0, 3, 64).reshape(-1, 1)
    b = np.linspace(0, 3, 2048).reshape(-1, 1)
    calls = 200

    def blocks() -> None:
        for _ in range(calls):
            _core.kernel_block(a, b, sigma=1.0)

    t, _ = best_of(blocks, repeat + 2)
    v = np.linspace(-30, 0, 1 << 16)
    out = np.empty_like(v)

    def np_exp() -> None:
        for _ in range(calls):
            np.exp(v, out=out)

    tn, _ = best_of(np_exp, repeat + 2)
    return calls * a.size * b.size / t, calls * v.size / tn * (os.cpu_count() or 1)


# -- 2. fit + de-noise against scikit-learn ------------------------------------------------------
def cmu_workload() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    X = np.ascontiguousarray(mocap.load(data_dir() / "13_17.amc").poses, dtype=np.float64)
    rng = np.random.default_rng(0)
    idx = np.sort(rng.choice(len(X), 1000, replace=False))
    noisy = X[idx] + rng.normal(0.0, 0.5, (1000, X.shape[1]))
    return X, noisy, X[idx]


def vs_sklearn(X, noisy, clean, k: int, repeat: int, rep: Report) -> dict[str, Any]:
    from sklearn.decomposition import KernelPCA

    sigma = gkpca.median_distance(X)
    rows = []
    res: dict[str, Any] = {}

    def ours() -> tuple[float, float, Any]:
        t0 = time.perf_counter()
        est = gkpca.KernelPCADenoiser(n_components=k, sigma=sigma).fit(X)
        t1 = time.perf_counter()
        Z = est.denoise(noisy)
        t2 = time.perf_counter()
        return t1 - t0, t2 - t1, (est, Z)

    runs = [ours() for _ in range(max(1, repeat))]
    fit, den = min(r[0] for r in runs), min(r[1] for r in runs)
    est, Z = runs[-1][2]
    res["gkpca"] = {"fit": fit, "denoise": den, "mse": gkpca.mean_squared_error(Z, clean)}
    res["gkpca_est"] = est
    for solver in ("arpack", "randomized"):
        fits, dens = [], []
        Zs = None
        for _ in range(max(1, min(repeat, 2))):
            kp = KernelPCA(
                n_components=k,
                kernel="rbf",
                gamma=1.0 / (2 * sigma**2),
                fit_inverse_transform=True,
                eigen_solver=solver,
                random_state=0,
            )
            t0 = time.perf_counter()
            kp.fit(X)
            t1 = time.perf_counter()
            Zs = kp.inverse_transform(kp.transform(noisy))
            t2 = time.perf_counter()
            fits.append(t1 - t0)
            dens.append(t2 - t1)
        res[solver] = {
            "fit": min(fits),
            "denoise": min(dens),
            "mse": gkpca.mean_squared_error(Zs, clean),
        }
    total = res["gkpca"]["fit"] + res["gkpca"]["denoise"]
    for name, label in [
        ("gkpca", "gkpca KernelPCADenoiser (fixed point)"),
        ("arpack", "sklearn KernelPCA arpack (learned pre-image)"),
        ("randomized", "sklearn KernelPCA randomized (learned pre-image)"),
    ]:
        r = res[name]
        t = r["fit"] + r["denoise"]
        rows.append([label, r["fit"], r["denoise"], t, t / total, r["mse"]])
    rep.add(
        f"### KPCA fit + de-noise, CMU 13_17 ({X.shape[0]} x {X.shape[1]} training, "
        f"1000 noisy poses, noise std 0.5, k = {k}; noisy MSE "
        f"{gkpca.mean_squared_error(noisy, clean):.3f})\n\n"
        + table(
            ["method", "fit s", "de-noise s", "total s", "time / gkpca", "MSE"],
            rows,
        )
    )
    return res


# -- 3. kernel block -----------------------------------------------------------------------------
def kernel_block_section(X, repeat: int, gemm: float, rep: Report) -> dict[str, float]:
    n, d = X.shape
    sigma = gkpca.median_distance(X)
    flops = 2.0 * n * n * d
    t_ours, _ = best_of(lambda: _core.kernel_block(X, X, sigma=sigma), repeat + 1)
    t_gemm, _ = best_of(lambda: X @ X.T, repeat + 1)

    def np_block() -> np.ndarray:
        sq = np.einsum("ij,ij->i", X, X)
        d2 = sq[:, None] + sq[None, :] - 2.0 * (X @ X.T)
        np.maximum(d2, 0, out=d2)
        d2 *= -1.0 / (2 * sigma**2)
        return np.exp(d2, out=d2)

    t_np, _ = best_of(np_block, repeat + 1)
    rows = [
        [
            "gkpca kernel_block (GEMM + exp)",
            t_ours,
            flops / t_ours / 1e9,
            flops / t_ours / 1e9 / gemm,
        ],
        ["numpy X @ X.T only (no exp)", t_gemm, flops / t_gemm / 1e9, flops / t_gemm / 1e9 / gemm],
        ["numpy kernel block (GEMM + exp)", t_np, flops / t_np / 1e9, flops / t_np / 1e9 / gemm],
    ]
    rep.add(
        f"### Kernel block K(X, X), {n} x {n}, d = {d} (GEMM flops 2 n^2 d)\n\n"
        + table(["what", "s", "GFLOP/s", "of numpy GEMM rate"], rows)
    )
    return {"ours": flops / t_ours / 1e9, "numpy_gemm": flops / t_gemm / 1e9}


# -- 4. de-noising throughput --------------------------------------------------------------------
def numpy_fixed_point(B, gamma, Z0, sigma, step_tol, max_iter=500):
    """The same fixed point as gkpca, vectorised over poses with NumPy (active set shrinking)."""
    sq = np.einsum("ij,ij->i", B, B)
    Z = Z0.copy()
    active = np.arange(len(Z))
    iters = np.zeros(len(Z), dtype=int)
    c = -1.0 / (2 * sigma**2)
    for _ in range(max_iter):
        if active.size == 0:
            break
        Za = Z[active]
        d2 = np.einsum("ij,ij->i", Za, Za)[:, None] + sq[None, :] - 2.0 * (Za @ B.T)
        np.maximum(d2, 0, out=d2)
        W = gamma[active] * np.exp(c * d2)
        Znew = (W @ B) / W.sum(axis=1)[:, None]
        step = np.sqrt(((Znew - Za) ** 2).sum(axis=1))
        Z[active] = Znew
        iters[active] += 1
        active = active[step > step_tol]
    return Z, iters


def rms_spread(B: np.ndarray) -> float:
    return float(np.sqrt(((B - B.mean(axis=0)) ** 2).sum(axis=1).mean()))


def denoise_section(X, noisy, clean, k, repeat, gemm, exps, rep: Report) -> list[dict[str, Any]]:
    sigma = gkpca.median_distance(X)
    out = []
    rows = []
    configs: list[tuple[str, Callable[[], Any]]] = []
    for n in (600, 1500, X.shape[0]):
        sub = np.ascontiguousarray(X[np.linspace(0, len(X) - 1, n).round().astype(int)])
        configs.append(
            (f"KPCA n = {n}", lambda sub=sub: gkpca.KernelPCADenoiser(k, sigma=sigma).fit(sub))
        )
    configs.append(
        (
            f"GKPCA 30% of {X.shape[0]}",
            lambda: gkpca.GreedyKernelPCADenoiser(k, sigma=sigma, fraction=0.3).fit(X),
        )
    )
    for label, make in configs:
        t_fit, est = best_of(make, repeat)
        B = np.ascontiguousarray(est.X_fit_)
        t_ours, Z = best_of(lambda est=est: est.denoise(noisy), repeat)
        iters = est.denoise_info_.n_iter
        gamma = est.expansion(noisy)
        step_tol = 1e-7 * rms_spread(B)
        t_np, (Zn, it_np) = best_of(
            lambda B=B, gamma=gamma, tol=step_tol: numpy_fixed_point(B, gamma, noisy, sigma, tol),
            max(1, repeat - 1),
        )
        nb, d = B.shape
        # Roofline: per iteration and pose, a kernel row (2 nb d flops + nb exp) and the
        # weighted sum (2 nb d flops); once per pose the projection (kernel row, 2 GEMMs k).
        total_it = float(iters.sum())
        work = total_it * (4.0 * nb * d) + len(noisy) * (2.0 * nb * d + 4.0 * nb * k)
        n_exp = (total_it + len(noisy)) * nb
        roof = work / (gemm * 1e9) + n_exp / exps
        diff = float(np.abs(Z - Zn).max())
        rows.append(
            [
                label,
                nb,
                t_fit,
                t_ours,
                len(noisy) / t_ours,
                len(noisy) / t_np,
                t_np / t_ours,
                roof / t_ours,
                float(iters.mean()),
                gkpca.mean_squared_error(Z, clean),
                diff,
            ]
        )
        out.append({"label": label, "n": nb, "fit": t_fit, "denoise": t_ours, "numpy": t_np})
    rep.add(
        "### De-noising throughput, 1000 noisy poses (gkpca: projection + fixed point; "
        "NumPy: the fixed point alone, given gkpca's expansion)\n\n"
        + table(
            [
                "model",
                "basis",
                "fit s",
                "de-noise s",
                "gkpca poses/s",
                "NumPy poses/s",
                "speed-up",
                "of roofline",
                "mean iters",
                "MSE",
                "max |gkpca - NumPy|",
            ],
            rows,
        )
        + f"\n\nRoofline: GEMM work at {gemm:.0f} GFLOP/s plus exponentials at "
        f"{exps / 1e9:.2f} G/s (both measured above)."
    )
    return out


# -- 5. selection ---------------------------------------------------------------------------------
def select_one(n: int, m: int, blocked: bool) -> dict[str, Any]:
    """One greedy selection (d = 90) in a fresh interpreter, by bench/bench_select.py."""
    return bench_select.run(n, 90, m, blocked=blocked)


def selection_section(sizes, m, repeat, rep: Report) -> list[dict[str, Any]]:
    rows, res = [], []
    for n in sizes:
        reps = repeat if n <= 200_000 else 1
        runs = [select_one(n, m, True) for _ in range(max(1, reps))]
        r = min(runs, key=lambda r: r["seconds"])
        r["peak"] = max(x["peak"] for x in runs)
        res.append(r)
        rows.append(
            [
                f"{n:,}",
                r["m"],
                r["seconds"],
                r["peak"] / GIB,
                r["before"] / GIB,
                8 * n * m / GIB,
                "blocked (default)",
            ]
        )
    step = select_one(sizes[0], m, False)
    same = step["head"] == res[0]["head"]
    rows.append(
        [
            f"{sizes[0]:,}",
            step["m"],
            step["seconds"],
            step["peak"] / GIB,
            step["before"] / GIB,
            8 * sizes[0] * m / GIB,
            f"step by step (reference; same picks: {same})",
        ]
    )
    ns = np.array([r["n"] for r in res], dtype=float)
    ts = np.array([r["seconds"] for r in res])
    expo = float(np.polyfit(np.log(ns), np.log(ts), 1)[0]) if len(ns) >= 2 else float("nan")
    rep.add(
        f"### Greedy selection, d = 90, M = {m} (one fresh process per run; min time, "
        "max peak RSS)\n\n"
        + table(["N", "M", "time s", "peak GiB", "before GiB", "factor 8NM GiB", "variant"], rows)
        + f"\n\nFitted growth exponent of time in N: {expo:.2f} (theory: 1 at fixed M)."
    )
    return res


# -- 6. plot ---------------------------------------------------------------------------------------
def plot(fits, sels, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.4, 4.4))
    kp = [r for r in fits if r["label"].startswith("KPCA")]
    ax.loglog([r["n"] for r in kp], [r["fit"] for r in kp], "o-", label="KPCA fit")
    ax.loglog([r["n"] for r in kp], [r["denoise"] for r in kp], "s-", label="de-noise 1000 poses")
    ax.loglog(
        [r["n"] for r in kp], [r["numpy"] for r in kp], "s:", label="de-noise, NumPy baseline"
    )
    ax.loglog([r["n"] for r in sels], [r["seconds"] for r in sels], "^-", label="selection M=1000")
    ax.set_xlabel("N (training frames)")
    ax.set_ylabel("seconds")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    ax.set_title("gkpca cost against N")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


START, END = "<!-- bench:start -->", "<!-- bench:end -->"


def update_readme(results: Path, readme: Path) -> None:
    """Replace README's performance section (between the markers) with the results file
    (without its top heading: the README's "Performance" heading stands for it)."""
    lines = results.read_text().splitlines()
    body = "\n".join(lines[1:] if lines and lines[0].startswith("## ") else lines)
    text = readme.read_text()
    block = f"{START}\n{body.strip()}\n{END}"
    if START in text and END in text:
        head, rest = text.split(START, 1)
        text = head + block + rest.split(END, 1)[1]
    else:
        text = (
            text.rstrip()
            + "\n\n## Performance\n\nGenerated by `make bench` "
            + ("(`bench/run.py`; `python bench/run.py --update-readme` copies it here).\n\n")
            + block
            + "\n"
        )
    readme.write_text(text)
    print(f"updated {readme}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="skip selection at N = 1M")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--k", type=int, default=32)
    ap.add_argument("--m", type=int, default=1000)
    ap.add_argument("--out", default=str(HERE / "results.md"))
    ap.add_argument("--plot", default=str(ROOT / "out" / "bench.png"))
    ap.add_argument("--skip-select", action="store_true")
    ap.add_argument(
        "--update-readme",
        action="store_true",
        help="only copy --out into README.md's performance section (between the bench markers)",
    )
    args = ap.parse_args()
    if args.update_readme:
        update_readme(Path(args.out), ROOT / "README.md")
        return
    rep = Report()
    mach = machine()
    gemm = gemm_rate(args.repeat)
    exps, np_exps = exp_rate(args.repeat)
    rep.add(
        "## gkpca benchmarks (`make bench`)\n\n"
        f"Machine: {mach['cpu']}, {mach['cores']} cores, {mach['mem_gib']:.0f} GiB; Python "
        f"{mach['python']}, NumPy {mach['numpy']}; load average at start {mach['load']:.1f} "
        "(the machine may be shared: every figure is the minimum of several runs).\n\n"
        + table(
            ["measure", "value"],
            [
                ["numpy GEMM (f64 matmul 2000^3)", f"{gemm:.1f} GFLOP/s"],
                ["gkpca exp (Gaussian blocks 64 x 2048, d = 1)", f"{exps / 1e9:.2f} G/s"],
                ["numpy np.exp (one thread x cores)", f"{np_exps / 1e9:.2f} G/s"],
            ],
        )
    )
    X, noisy, clean = cmu_workload()
    vs_sklearn(X, noisy, clean, args.k, args.repeat, rep)
    kernel_block_section(X, args.repeat, gemm, rep)
    # The roofline takes the machine's fastest measured exponential (numpy's vectorised exp
    # on all cores, unless gkpca's own is faster).
    fits = denoise_section(X, noisy, clean, args.k, args.repeat, gemm, max(exps, np_exps), rep)
    sels: list[dict[str, Any]] = []
    if not args.skip_select:
        sizes = [20_000, 200_000] + ([] if args.quick else [1_000_000])
        sels = selection_section(sizes, args.m, args.repeat, rep)
    plot(fits, sels, Path(args.plot))
    rep.add(f"Plot: `{os.path.relpath(args.plot, ROOT)}` (log-log cost against N).")
    Path(args.out).write_text(rep.markdown())
    print(f"written {args.out} and {args.plot}")


if __name__ == "__main__":
    main()
