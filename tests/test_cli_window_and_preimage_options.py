"""gkpca fit --window / --preimage / --preimage-lambda: saved, used, checked."""

from __future__ import annotations

import numpy as np
import pytest

import gkpca
from cli_helpers import one_error_line, run
from gkpca import cli
from gkpca.mocap import load, procedural

WALK = "procedural:walking"


@pytest.mark.parametrize(
    ("method", "extra", "expect"),
    [
        ("pca", ["--window", "3"], {"window": 3}),
        ("kpca", ["--preimage", "learned"], {"preimage": "learned", "window": 1}),
        (
            "kpca",
            ["--window", "3", "--preimage", "kwok-tsang"],
            {"preimage": "kwok-tsang", "window": 3},
        ),
        (
            "gkpca",
            ["--preimage-lambda", "0.5"],
            {"preimage_lambda": 0.5, "preimage": "fixed-point"},
        ),
        ("gkpca", ["--window", "2", "--preimage", "learned"], {"window": 2, "preimage": "learned"}),
    ],
)
def test_fit_options_reach_the_saved_model(tmp_path, capsys, method, extra, expect):
    model = tmp_path / "m.model"
    code, _, err = run(
        capsys, "-q", "fit", WALK, "-o", model, "--method", method, "--n-components", "6", *extra
    )
    assert code == 0, err
    est = gkpca.load(str(model))
    for name, value in expect.items():
        assert est.get_params()[name] == value, name
    assert est.window_ == expect.get("window", 1)
    # the saved model de-noises like the same estimator fitted in Python
    X = procedural.walking(n_frames=cli.DEFAULT_PROCEDURAL_FRAMES).poses
    ref = cli._make_estimator(
        method,
        6,
        None,
        0.3,
        window=expect.get("window", 1),
        preimage=expect.get("preimage") if method != "pca" else None,
        preimage_lambda=expect.get("preimage_lambda"),
    ).fit(X)
    Y = X[:40] + 0.3 * np.random.default_rng(0).normal(size=X[:40].shape)
    np.testing.assert_allclose(est.denoise(Y), ref.denoise(Y), rtol=1e-7, atol=1e-9)


def test_windowed_model_denoises_a_file(tmp_path, capsys):
    model, noisy, den = tmp_path / "w.model", tmp_path / "n.bvh", tmp_path / "d.bvh"
    args = ["-q", "fit", WALK, "-o", model, "--method", "kpca", "--n-components", "12"]
    assert run(capsys, *args, "--window", "3")[0] == 0
    assert run(capsys, "-q", "noise", WALK, "--std", "0.5", "--seed", "3", "-o", noisy)[0] == 0
    code, _, err = run(capsys, "-q", "denoise", noisy, "-m", model, "-o", den)
    assert code == 0, err
    clean = procedural.walking(n_frames=cli.DEFAULT_PROCEDURAL_FRAMES).poses
    out = load(den).poses
    assert out.shape == clean.shape  # exactly the input's frames
    assert np.mean((out - clean) ** 2) < 0.7 * np.mean((load(noisy).poses - clean) ** 2)


@pytest.mark.parametrize(
    ("extra", "word"),
    [
        (["--method", "pca", "--preimage", "learned"], "--preimage"),
        (["--method", "pca", "--preimage-lambda", "1"], "--preimage"),
        (["--method", "kpca", "--preimage", "learned", "--preimage-lambda", "1"], "lambda"),
        (["--method", "kpca", "--window", "100000"], "--window"),
    ],
)
def test_bad_combinations_are_one_error_line(tmp_path, capsys, extra, word):
    code, _, err = run(capsys, "fit", WALK, "-o", tmp_path / "m.model", *extra)
    assert code == 1
    assert word in one_error_line(err)
    assert not (tmp_path / "m.model").exists()


@pytest.mark.parametrize(
    "extra",
    [
        ["--window", "0"],
        ["--window", "x"],
        ["--preimage", "newton"],
        ["--preimage-lambda", "-1"],
        ["--preimage-lambda", "nan"],
    ],
)
def test_bad_values_are_usage_errors(tmp_path, capsys, extra):
    code, _, err = run(capsys, "fit", WALK, "-o", tmp_path / "m.model", *extra)
    assert code == 2 and extra[0] in err


def test_window_with_several_training_motions_is_refused(tmp_path, capsys):
    code, _, err = run(
        capsys, "fit", WALK, "procedural:walking:5", "-o", tmp_path / "m", "--window", "3"
    )
    assert code == 1 and "--window" in one_error_line(err)
    assert run(capsys, "-q", "fit", WALK, "procedural:walking:5", "-o", tmp_path / "m")[0] == 0


def test_help_lists_the_new_options(capsys):
    code, out, _ = run(capsys, "fit", "--help")
    assert code == 0
    for opt in ("--window", "--preimage", "--preimage-lambda", "kwok-tsang"):
        assert opt in out
