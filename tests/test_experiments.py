"""gkpca.experiments and ``gkpca reproduce``: files written, tables consistent, real-data claims.

The smoke run uses small procedural motions (``experiments.QUICK``); the claim test tunes on a
real CMU walk (35_01) only and checks the seed's ordering on another walk (35_02).
"""

from __future__ import annotations

import csv
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

import gkpca
from gkpca import GreedyKernelPCADenoiser, InputError, KernelPCADenoiser, PCADenoiser
from gkpca import experiments as ex
from gkpca.cli import main
from gkpca.tuning import default_param_grid, tune_levels

FILES = ("figure2.png", "figure3.png", "fraction.png", "results.csv", "results.md")


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    out = tmp_path_factory.mktemp("repro")
    report = ex.run(out, None, ex.QUICK, progress=False)
    with open(out / "results.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    return out, report, rows


def _num(r, key):
    return float(r[key]) if r[key] != "" else float("nan")


def test_every_file_is_written(smoke):
    out, report, _ = smoke
    assert sorted(p.name for p in report.files.values()) == sorted(FILES)
    for name in FILES:
        p = out / name
        assert p.is_file() and p.stat().st_size > 500, name
    for name in FILES[:3]:
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temp files left


def test_noisy_input_error_is_d_times_variance(smoke):
    """An independent check of the noise: E|e|^2 = d std^2 per frame."""
    _, _, rows = smoke
    noisy = [r for r in rows if r["experiment"] == "figure2" and r["method"] == "noisy"]
    assert len(noisy) == 2 * 2 * len(ex.QUICK.noise_levels)  # motions x protocols x levels
    for r in noisy:
        d, n, std = int(r["n_values"]), int(r["n_test"]), _num(r, "noise_std")
        expected = d * std**2
        assert _num(r, "mse") == pytest.approx(expected, rel=5 * np.sqrt(2 / (n * d)))
        assert int(r["seed"]) >= 0


def test_tables_agree_and_hold_every_method(smoke):
    out, report, rows = smoke
    fig2 = [r for r in rows if r["experiment"] == "figure2"]
    cells = {}
    for r in fig2:
        cells.setdefault((r["motion"], r["protocol"], r["noise_level"]), {})[r["method"]] = r
    assert len(cells) == 2 * 2 * len(ex.QUICK.noise_levels)
    md = (out / "results.md").read_text()
    for c in cells.values():
        assert set(c) == {"noisy", "PCA", "KPCA", "GKPCA"}
        for meth in ("PCA", "KPCA", "GKPCA"):
            assert f"| {float(c[meth]['mse']):.4g} |" in md  # the Markdown shows the CSV's numbers
            assert _num(c[meth], "seconds") > 0
        g = c["GKPCA"]
        # at most 30% of the training frames (fewer when the selection exhausts the span)
        assert 1 <= int(g["n_basis"]) <= int(np.floor(0.3 * int(g["n_train"]) + 0.5))
        assert int(g["n_components"]) <= int(g["n_basis"])
    # the claim counts in the report follow from the CSV
    misses = [k for k, c in cells.items() if not _num(c["KPCA"], "mse") < _num(c["PCA"], "mse")]
    assert len(report.checks["KPCA below PCA"]["misses"]) == len(misses)
    assert f"KPCA below PCA: {len(cells) - len(misses)}/{len(cells)} cells" in md
    assert f"base seed {ex.QUICK.seed}" in md


def test_feature_noise_rows_measure_what_they_add(smoke):
    _, _, rows = smoke
    fe = [r for r in rows if r["experiment"] == "figure3_feature"]
    assert {r["method"] for r in fe} == {"KPCA", "GKPCA"}
    assert len(fe) == 2 * len(ex.QUICK.feature_noise)
    for r in fe:
        target, measured = _num(r, "noise_level"), _num(r, "x")
        k, n = int(r["n_components"]), int(r["n_test"])
        # |e|^2 through the kernel matrix: a chi-square of k n terms around the target
        assert measured == pytest.approx(target, rel=6 * np.sqrt(2 / (k * n)), abs=1e-12)
    for meth in ("KPCA", "GKPCA"):
        pts = sorted((_num(r, "x"), _num(r, "mse")) for r in fe if r["method"] == meth)
        assert pts[-1][1] > pts[0][1]  # more feature noise, larger pose error


def test_cost_and_fraction_rows(smoke):
    _, report, rows = smoke
    cost = [r for r in rows if r["experiment"] == "figure3_cost"]
    sizes = sorted({int(r["x"]) for r in cost})
    assert sizes == list(ex.QUICK.cost_sizes)
    for r in cost:
        assert _num(r, "seconds_per_pose") > 0 and int(r["n_train"]) == int(r["x"])
    frac = [r for r in rows if r["experiment"] == "fraction"]
    assert sorted(_num(r, "x") for r in frac if r["method"] == "GKPCA") == sorted(
        ex.QUICK.fractions * 2
    )
    assert "KPCA cost linear in N" in report.checks


@pytest.mark.parametrize("cls", [KernelPCADenoiser, GreedyKernelPCADenoiser])
def test_numpy_fixed_point_matches_the_engine(cls):
    t = np.linspace(0, 4 * np.pi, 150)
    X = np.c_[np.cos(t), np.sin(t), 0.4 * np.sin(2 * t)]
    est = cls(n_components=8, sigma=0.8).fit(X)
    Y = X[::3] + 0.05
    Z, measured = ex.feature_noise_preimage(est, Y, 0.0, seed=0)
    np.testing.assert_allclose(Z, est.denoise(Y), atol=1e-6)
    assert measured == 0.0
    Z2, m2 = ex.feature_noise_preimage(est, Y, 0.3, seed=1)
    assert m2 == pytest.approx(0.3, rel=0.2) and not np.allclose(Z2, Z)


def test_missing_cmu_files_are_named(tmp_path):
    (tmp_path / "35_01.bvh").write_text("x")
    with pytest.raises(InputError, match="35_02.bvh"):
        ex.cmu_trials(tmp_path)
    with pytest.raises(InputError, match="moderate_level"):
        ex.run(tmp_path / "o", None, replace(ex.QUICK, moderate_level=0.7))


def test_cli_reproduce_quick(tmp_path, capsys):
    out = tmp_path / "r"
    assert main(["-q", "reproduce", "--quick", "--out", str(out), "--seed", "3"]) == 0
    assert sorted(p.name for p in out.iterdir()) == sorted(FILES)
    assert "base seed 3" in (out / "results.md").read_text()
    assert capsys.readouterr().out.strip().endswith("results.md")
    f = tmp_path / "file"
    f.write_text("")
    assert main(["reproduce", "--out", str(f)]) == 1
    assert "not a folder" in capsys.readouterr().err
    assert main(["reproduce", "--data", str(tmp_path / "nope"), "--out", str(out)]) == 1


# --------------------------------------------------------------------------- real motion
def test_real_walking_kernel_methods_beat_pca(cmu_dir: Path):
    """Tuned on CMU walk 35_01 only; a noisy copy of walk 35_02 is de-noised once."""
    train = gkpca.mocap.load(cmu_dir / "35_01.bvh").poses
    test = gkpca.mocap.load(cmu_dir / "35_02.bvh").poses
    std = 0.5 * float(train.std(axis=0).mean())
    noisy = test + np.random.default_rng(2024).normal(0.0, std, test.shape)
    err = {}
    for name, est in (
        ("PCA", PCADenoiser()),
        ("KPCA", KernelPCADenoiser()),
        ("GKPCA", GreedyKernelPCADenoiser(fraction=0.3, random_state=0)),
    ):
        seed_grid = default_param_grid(est, train, extended=False)  # per frame, as the seed
        (model,) = tune_levels(est, train, [std], seed_grid, random_state=1, max_eval_frames=120)
        err[name] = gkpca.mean_squared_error(test, model.denoise(noisy))
    noisy_err = gkpca.mean_squared_error(test, noisy)
    assert err["PCA"] < noisy_err
    assert err["KPCA"] < 0.9 * err["PCA"]
    assert err["GKPCA"] < 0.9 * err["PCA"]
    assert err["GKPCA"] < 1.10 * err["KPCA"]  # the seed: GKPCA (30%) close to KPCA


def test_method_comparison_rows_and_section(smoke):
    out, _, rows = smoke
    r_cmp = [r for r in rows if r["experiment"] == "methods"]
    methods = {r["method"] for r in r_cmp}
    need = {
        "noisy",
        "PCA",
        "PCA windowed",
        "KPCA fixed-point",
        "KPCA learned",
        "KPCA kwok-tsang",
        "KPCA windowed",
        "GKPCA fixed-point",
        "GKPCA windowed",
        "gkpca tuned",
    }
    assert need <= methods
    cells = {(r["motion"], r["noise_level"]) for r in r_cmp}
    assert len(cells) == 2 * len(ex.QUICK.compare_levels)
    for motion, level in cells:
        cell = {r["method"]: r for r in r_cmp if (r["motion"], r["noise_level"]) == (motion, level)}
        # the tuner's pick is the variant with the best cross-validated error
        cv = {m: _num(r, "cv_mse") for m, r in cell.items() if m not in ("noisy", "gkpca tuned")}
        cv.pop("scikit-learn KernelPCA", None)
        assert _num(cell["gkpca tuned"], "cv_mse") == pytest.approx(min(cv.values()))
        assert (
            "window=1" in cell["PCA"]["params"] and "window=1" not in cell["PCA windowed"]["params"]
        )
        assert _num(cell["gkpca tuned"], "mse") < _num(cell["noisy"], "mse")
    md = (out / "results.md").read_text()
    assert "## Pre-images, temporal windows and scikit-learn" in md and "gkpca tuned" in md
    try:
        import sklearn  # noqa: F401
    except ImportError:
        assert "scikit-learn is not installed" in md
    else:
        assert "scikit-learn KernelPCA" in methods
