"""The gkpca command: each subcommand end to end, errors as one line, no overwriting inputs."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from cli_helpers import one_error_line, run
from gkpca import cli
from gkpca.mocap import load, procedural

WALK = "procedural:walking"


@pytest.mark.parametrize("sub", [[], ["fit"], ["denoise"], ["noise"], ["view"], ["demo"]])
def test_help_everywhere(capsys, sub):
    code, out, _ = run(capsys, *sub, "--help")
    assert code == 0 and "usage: gkpca" in out


def test_usage_error_exit_2(capsys):
    code, _, err = run(capsys, "fit")
    assert code == 2 and "required" in err
    assert run(capsys)[0] == 2


def test_noise_is_seeded_and_bounded(tmp_path, capsys):
    a, b, c = tmp_path / "a.bvh", tmp_path / "b.bvh", tmp_path / "c.bvh"
    for path, seed in ((a, 1), (b, 1), (c, 2)):
        assert run(capsys, "-q", "noise", WALK, "--std", "0.4", "--seed", seed, "-o", path)[0] == 0
    ma, mb, mc = load(a), load(b), load(c)
    assert np.allclose(ma.poses, mb.poses) and not np.allclose(ma.poses, mc.poses)
    clean = procedural.walking(n_frames=cli.DEFAULT_PROCEDURAL_FRAMES)
    err = np.sqrt(np.mean((ma.poses - clean.poses) ** 2))
    assert 0.05 < err < 0.4  # noise added, then projected back onto the skeleton


def test_fit_then_denoise_reduces_error(tmp_path, capsys):
    model = tmp_path / "walk.model"
    code, _, err = run(capsys, "fit", WALK, "-o", model, "--method", "pca", "--n-components", "8")
    assert code == 0 and model.exists() and "fitting" in err
    noisy = tmp_path / "noisy.bvh"
    run(capsys, "-q", "noise", WALK, "--std", "0.5", "--seed", "3", "-o", noisy)
    den = tmp_path / "den.bvh"
    code, _, err = run(capsys, "denoise", noisy, "-m", model, "-o", den)
    assert code == 0, err
    clean = procedural.walking(n_frames=cli.DEFAULT_PROCEDURAL_FRAMES).poses
    before = np.mean((load(noisy).poses - clean) ** 2)
    after = np.mean((load(den).poses - clean) ** 2)
    assert after < 0.7 * before


def test_kpca_fit_and_pose_size_check(tmp_path, capsys):
    model = tmp_path / "k.model"
    assert (
        run(
            capsys,
            "-q",
            "fit",
            "procedural:boxing",
            "-o",
            model,
            "--method",
            "kpca",
            "--n-components",
            "10",
        )[0]
        == 0
    )
    # a motion on another skeleton (111 vs 60 values) is refused
    from mocap_helpers import tiny_bvh_text

    other = tmp_path / "tiny.bvh"
    other.write_text(tiny_bvh_text(4))
    code, _, err = run(capsys, "denoise", other, "-m", model, "-o", tmp_path / "o.bvh")
    assert code == 1 and "trained on 111-value poses" in one_error_line(err)


def test_refuses_to_overwrite_inputs(tmp_path, capsys):
    src = tmp_path / "in.bvh"
    procedural.walking(n_frames=20).save(src)
    before = src.read_bytes()
    code, _, err = run(capsys, "noise", src, "--std", "0.1", "-o", src)
    assert code == 1 and "refusing to overwrite" in one_error_line(err)
    code, _, err = run(capsys, "noise", src, "--std", "0.1", "-o", tmp_path / "." / "in.bvh")
    assert code == 1
    model = tmp_path / "m.model"
    run(capsys, "-q", "fit", src, "-o", model, "--method", "pca")
    code, _, err = run(capsys, "denoise", src, "-m", model, "-o", model)
    assert code == 1 and "refusing" in err
    assert src.read_bytes() == before


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (
            ["noise", "missing.bvh", "--std", "1", "-o", "{tmp}/o.bvh"],
            "missing.bvh: file not found",
        ),
        (["noise", WALK, "--std", "1", "-o", "{tmp}/nodir/o.bvh"], "does not exist"),
        (["noise", WALK, "--std", "-1", "-o", "{tmp}/o.bvh"], "non-negative"),
        (["noise", "procedural:flying", "--std", "1", "-o", "{tmp}/o.bvh"], "unknown procedural"),
        (["denoise", WALK, "-m", "{tmp}/nomodel", "-o", "{tmp}/o.bvh"], "nomodel"),
        (["view", "{tmp}/bad.bvh", "-o", "{tmp}/v.png"], "bad.bvh:1:"),
        (["view", WALK, "-o", "{tmp}/v.txt"], "output must be"),
    ],
)
def test_errors_are_one_line(tmp_path, capsys, argv, fragment):
    (tmp_path / "bad.bvh").write_text("not a bvh\n")
    code, _, err = run(capsys, *[a.format(tmp=tmp_path) for a in argv])
    assert code == 1
    assert fragment in one_error_line(err)
    assert not (tmp_path / "o.bvh").exists()


def test_view_png_and_gif(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    src = tmp_path / "w.bvh"
    procedural.walking(n_frames=30).save(src)
    code, out, _ = run(
        capsys, "-q", "view", src, WALK, "-o", tmp_path / "v.png", "--labels", "file,proc"
    )
    assert code == 0 and out.strip().endswith("v.png")
    assert (tmp_path / "v.png").read_bytes()[:4] == b"\x89PNG"
    code, _, _ = run(capsys, "-q", "view", src, "-o", tmp_path / "v.gif", "--max-frames", "3")
    assert code == 0 and (tmp_path / "v.gif").read_bytes()[:3] == b"GIF"
    code, _, err = run(capsys, "view", src, "-o", tmp_path / "x.png", "--labels", "a,b")
    assert code == 1 and "labels" in err


def test_demo_prints_table_and_picture(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    pic = tmp_path / "demo.png"
    code, out, err = run(capsys, "demo", "--frames", "150", "--n-components", "12", "-o", pic)
    assert code == 0, err
    rows = {ln.split()[0]: ln.split() for ln in out.splitlines() if ln.split()}
    noisy_mse = float(rows["noisy"][-2])
    pca_mse = float(rows["PCA"][-2])
    kpca_mse = float(rows["KPCA"][-2])
    assert pca_mse < noisy_mse and kpca_mse < noisy_mse
    assert float(rows["default"][-2]) < noisy_mse  # the default, told nothing about the noise
    assert f"picture: {pic}" in out and pic.exists()


def test_python_dash_m(tmp_path):
    res = subprocess.run(
        [sys.executable, "-m", "gkpca", "noise", "--help"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 0 and "--std" in res.stdout
    res = subprocess.run(
        [sys.executable, "-m", "gkpca", "view", "nope.bvh", "-o", str(tmp_path / "x.png")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 1
    assert res.stderr.strip().splitlines()[-1].startswith("gkpca: error:")
    assert "Traceback" not in res.stderr


def test_progress_helper_writes_summary():
    import io

    buf = io.StringIO()
    with cli.Progress(4, "steps", stream=buf) as bar:
        for _ in range(4):
            bar.advance()
    assert buf.getvalue().startswith("steps: 4/4 in ")
    quiet = io.StringIO()
    with cli.Progress(2, "x", stream=quiet, enabled=False) as bar:
        bar.advance(2)
    assert quiet.getvalue() == ""
