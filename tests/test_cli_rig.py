"""The command line on real rigs: outputs keep all frames; error plots."""

from __future__ import annotations

import numpy as np
import pytest

from cli_helpers import one_error_line, run
from gkpca.mocap import load
from mocap_helpers import cmu_path


@pytest.fixture(scope="module")
def cmu():
    return cmu_path()


def test_noise_and_denoise_keep_the_reference_frame(cmu, tmp_path, capsys):
    src = cmu / "35_01.bvh"
    raw = load(src, drop_reference_frame=False)
    model, noisy, den = tmp_path / "w.model", tmp_path / "noisy.bvh", tmp_path / "den.bvh"
    assert run(capsys, "-q", "fit", cmu / "35_02.bvh", "--method", "pca", "-o", model)[0] == 0
    code, _, err = run(capsys, "noise", src, "--std", "0.3", "-o", noisy)
    assert code == 0 and "reference pose" in err and "passed through unchanged" in err
    code, _, err = run(capsys, "denoise", noisy, "-m", model, "-o", den)
    assert code == 0 and "reference pose" in err, err
    for out in (noisy, den):
        back = load(out, drop_reference_frame=False)
        assert back.n_frames == raw.n_frames  # the input's frame count
        assert np.allclose(back.positions[0], raw.positions[0], atol=1e-6)  # frame 1 unchanged
        assert not np.allclose(back.positions[1:], raw.positions[1:], atol=1e-3)  # rest moved
    # without dropping it, the reference frame is just a frame: the summary says so
    code, _, err = run(capsys, "noise", src, "--std", "0.3", "--drop-reference-frame", "no",
                       "-o", tmp_path / "n2.bvh")  # fmt: skip
    assert code == 0 and "no reference frame: all 359 frames" in err


def test_view_plots_errors_against_a_reference(tmp_path, capsys):
    pytest.importorskip("matplotlib")
    from PIL import Image

    noisy = tmp_path / "noisy.bvh"
    run(capsys, "-q", "noise", "procedural:walking", "--std", "0.3", "-o", noisy)
    errors, strip = tmp_path / "errors.png", tmp_path / "strip.png"
    code, out, err = run(capsys, "-q", "view", noisy, "--reference", "procedural:walking",
                         "--errors", errors, "-o", strip)  # fmt: skip
    assert code == 0, err
    assert "mean joint error" in out and " mm" in out
    with Image.open(errors) as im:
        assert im.format == "PNG" and im.size[0] > 400
        arr = np.asarray(im.convert("RGB")).astype(int)
    coloured = np.abs(arr[..., 0] - arr[..., 2]) > 60  # bars and lines are drawn in colour
    assert coloured.mean() > 0.01
    code, _, err = run(capsys, "view", noisy, "--errors", errors, "-o", strip)
    assert code == 1 and "--reference" in one_error_line(err)
    short = tmp_path / "short.bvh"
    load(noisy)[:50].save(short)
    code, _, err = run(capsys, "view", short, "--reference", "procedural:walking",
                       "--errors", errors, "-o", strip)  # fmt: skip
    assert code == 1 and "frames" in one_error_line(err)
