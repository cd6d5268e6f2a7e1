"""Command-line usability: --version, every option's default in --help, outputs written in the
format their suffix names (or refused), ``fit --tune``, and the picture notices."""

from __future__ import annotations

import argparse
import csv

import numpy as np
import pytest

import gkpca
from cli_helpers import one_error_line, run
from gkpca import cli, mocap


def test_version(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.build_parser().parse_args(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"gkpca {gkpca.__version__}"


def _subparsers(parser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            yield from action.choices.items()


def test_every_option_shows_its_default_in_help():
    parser = cli.build_parser()
    missing = []
    for name, sub in [("gkpca", parser), *_subparsers(parser)]:
        formatter = sub._get_formatter()
        for action in sub._actions:
            if not action.option_strings or action.required:
                continue
            if isinstance(action, (argparse._HelpAction, argparse._VersionAction)):
                continue
            line = formatter._expand_help(action)  # what --help prints for the option
            if "default" not in line:
                missing.append(f"{name} {action.option_strings[-1]}")
    assert not missing, f"options without a default in --help: {missing}"
    demo = " ".join(dict(_subparsers(parser))["demo"].format_help().split())
    assert "GKPCA reduced-set fraction (default: 0.3)" in demo


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    path = tmp_path_factory.mktemp("m") / "walk.gkpca"
    assert cli.main(["-q", "fit", "procedural:walking", "--method", "pca", "-o", str(path)]) == 0
    return path


def test_denoise_writes_csv_and_npy_by_suffix(capsys, tmp_path, model):
    motion = mocap.procedural.generate("walking", n_frames=cli.DEFAULT_PROCEDURAL_FRAMES, seed=3)
    expected = gkpca.load(model).denoise(motion.poses)
    out_csv, out_npy = tmp_path / "clean.csv", tmp_path / "clean.npy"
    for out in (out_csv, out_npy):
        code, _, err = run(capsys, "-q", "denoise", "procedural:walking:3", "-m", model, "-o", out)
        assert code == 0, err
    with out_csv.open() as f:
        rows = list(csv.reader(f))
    assert rows[0] == list(motion.pose_columns)
    got = np.array(rows[1:], dtype=np.float64)
    # the written poses are those of the rebuilt motion (bone lengths restored), as in BVH
    rebuilt = motion.with_poses(expected).poses
    assert np.array_equal(got, rebuilt)
    assert np.array_equal(np.load(out_npy), rebuilt)
    assert out_csv.read_text().count("\n") == len(motion.poses) + 1


@pytest.mark.parametrize("command", ["denoise", "noise"])
def test_an_unsupported_output_suffix_is_refused_and_nothing_written(
    capsys, tmp_path, model, command
):
    out = tmp_path / "clean.txt"
    extra = ["-m", model] if command == "denoise" else ["--std", "0.1"]
    code, _, err = run(capsys, "-q", command, "procedural:walking", *extra, "-o", out)
    assert code == 1
    assert ".bvh" in one_error_line(err) and "clean.txt" in one_error_line(err)
    assert not out.exists()


def test_noise_to_npy_adds_the_noise_in_pose_space(capsys, tmp_path):
    out = tmp_path / "noisy.npy"
    code, _, err = run(
        capsys, "-q", "noise", "procedural:walking", "--std", "0", "--seed", "1", "-o", out
    )
    assert code == 0, err
    motion = mocap.procedural.generate("walking", n_frames=cli.DEFAULT_PROCEDURAL_FRAMES, seed=0)
    assert np.allclose(np.load(out), motion.poses, atol=1e-9)


def test_fit_tune_picks_the_setting_that_tune_picks(capsys, tmp_path):
    out = tmp_path / "tuned.gkpca"
    code, _, err = run(
        capsys, "fit", "procedural:walking", "--method", "pca", "--tune", "--tune-noise", "0.5",
        "-o", out,
    )  # fmt: skip
    assert code == 0, err
    X = mocap.procedural.generate("walking", n_frames=cli.DEFAULT_PROCEDURAL_FRAMES).poses
    best = gkpca.tune(gkpca.PCADenoiser(), X, 0.5, random_state=0)
    assert f"tuned (noise std 0.5): {best.best_params_}" in err
    assert gkpca.load(out).n_components_ == best.n_components_


def test_view_notices_a_capped_animation_and_numbers_frames_of_the_file(capsys, tmp_path):
    pytest.importorskip("matplotlib")
    out = tmp_path / "a.gif"
    code, _, err = run(
        capsys, "-q", "view", "procedural:walking", "procedural:walking:1",
        "--reference", "procedural:walking:1", "--max-frames", "3", "--fps", "30", "-o", out,
    )  # fmt: skip
    assert code == 0, err
    step = round(120 / 30)
    assert f"gkpca: notice: animation a.gif: showing frames 0-{2 * step} of 0-479" in err
    code, _, err = run(
        capsys, "-q", "view", "procedural:walking", "--errors", tmp_path / "e.png",
        "-o", tmp_path / "b.png",
    )  # fmt: skip
    assert code == 1 and "--errors needs --reference" in one_error_line(err)
