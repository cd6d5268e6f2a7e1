"""Stick-figure pictures: files are real images/animations of the requested size."""

from __future__ import annotations

import numpy as np
import pytest

from gkpca import viz
from gkpca.mocap import procedural

pytest.importorskip("matplotlib")


@pytest.fixture(scope="module")
def walk():
    return procedural.walking(n_frames=60, seed=0)


def test_png_strip(tmp_path, walk):
    from PIL import Image

    out = viz.plot_strip(
        [walk, walk[10:], walk[20:]], tmp_path / "s.png", labels=["a", "b", "c"], n_columns=4
    )
    with Image.open(out) as im:
        assert im.format == "PNG"
        w, h = im.size
        assert w > h  # 4 columns by 3 rows
        arr = np.asarray(im.convert("L"))
        assert arr.min() < 100  # something was drawn
    assert [p.name for p in tmp_path.iterdir()] == ["s.png"]


def test_gif_animation_has_frames(tmp_path, walk):
    from PIL import Image

    out = viz.animate(
        [walk, walk], tmp_path / "a.gif", labels=["noisy", "clean"], fps=30, max_frames=5
    )
    with Image.open(out) as im:
        assert im.format == "GIF"
        assert im.n_frames == 5
        first = np.asarray(im.convert("L")).copy()
        im.seek(4)
        last = np.asarray(im.convert("L"))
    assert not np.array_equal(first, last)  # the figure moves


def test_render_dispatch_and_errors(tmp_path, walk):
    assert viz.render([walk], tmp_path / "x.png", n_columns=2).read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(ValueError, match="labels"):
        viz.plot_strip([walk], tmp_path / "y.png", labels=["a", "b"])
    with pytest.raises(ValueError, match="no motions"):
        viz.animate([], tmp_path / "z.gif")
    with pytest.raises(ValueError, match=".gif or .mp4"):
        viz.animate([walk], tmp_path / "z.avi")
    if not viz.ffmpeg_available():
        with pytest.raises(RuntimeError, match="ffmpeg"):
            viz.animate([walk], tmp_path / "z.mp4")


def test_projection_follows_the_root(walk):
    v = viz.project(walk, azimuth=0.0)
    assert np.allclose(v[:, 0, 0], 0)  # root centred horizontally
    assert np.allclose(v[:, :, 1], walk.positions[:, :, 1])  # vertical is world Y
    moving = viz.project(walk, azimuth=0.0, follow=False)
    assert moving[-1, 0, 0] > moving[0, 0, 0] + 5  # walks along +Z = screen right
