"""Pictures: colour legend, ground line, scale bar, per-row errors against a clean reference,
own scale per rig, frame numbers of the file, and a notice when an animation is cut short."""

from __future__ import annotations

import numpy as np
import pytest

from gkpca import metrics, viz
from gkpca.mocap import procedural

pytest.importorskip("matplotlib")


@pytest.fixture(scope="module")
def walk():
    return procedural.walking(n_frames=60, seed=0)


def _record(monkeypatch):
    """Record what the figures draw: titles, y labels, horizontal lines, legend labels."""
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

    seen = {"title": [], "ylabel": [], "axhline": [], "legend": [], "text": []}
    for cls, name in [(Axes, "set_title"), (Axes, "set_ylabel"), (Axes, "axhline"),
                      (Figure, "legend"), (Axes, "text")]:  # fmt: skip
        orig = getattr(cls, name)

        def spy(self, *a, _orig=orig, _name=name, **k):
            seen[_name.replace("set_", "")].append(a)
            return _orig(self, *a, **k)

        monkeypatch.setattr(cls, name, spy)
    return seen


def test_strip_has_legend_ground_scale_errors_and_file_frame_numbers(tmp_path, walk, monkeypatch):
    noisy = walk.with_poses(walk.poses + np.random.default_rng(0).normal(0, 0.3, walk.poses.shape))
    seen = _record(monkeypatch)
    viz.plot_strip(
        [noisy, walk], tmp_path / "s.png", ["noisy", "clean"], n_columns=3,
        reference=1, first_frame=100,
    )  # fmt: skip
    assert [t[0] for t in seen["title"]] == ["frame 100", "frame 130", "frame 159"]
    err = metrics.mpjpe(noisy, walk, units="mm")  # the procedural rig's unit is known
    assert seen["ylabel"][0][0] == f"noisy\nerror {err:.3g} mm" and err > 0
    assert seen["ylabel"][1][0] == "clean"
    assert seen["legend"][0][1] == ["left", "right", "centre"]
    # a ground line per panel at each motion's lowest point over all its frames
    lows = [float(viz.project(m)[..., 1].min()) for m in (noisy, walk)]
    assert sorted({round(a[0], 9) for a in seen["axhline"]}) == sorted(round(v, 9) for v in lows)
    assert len(seen["axhline"]) == 6
    # one scale bar per row, labelled with a round length
    bars = [t[2] for t in seen["text"]]
    assert len(bars) == 2 and all(b.endswith(" cm") for b in bars)


def _bigger_rig(m, factor=3.0, rename=False):
    """The same motion on a rig ``factor`` times bigger (renamed: of unknown unit)."""
    from gkpca.mocap import Motion, Skeleton

    sk = m.skeleton
    names = [f"X{n}" for n in sk.names] if rename else sk.names
    big = Skeleton(names, sk.parents, np.asarray(sk.offsets) * factor, sk.end_site,
                   sk.channels)  # fmt: skip
    return Motion(big, m.rotations, m.root_positions * factor, m.frame_time)


def test_reference_errors_match_metrics_and_skip_other_rigs(walk):
    other = _bigger_rig(walk)
    shifted = walk.with_poses(walk.poses + 0.1)
    errs, unit = viz.reference_errors([shifted, other, walk], 2)
    assert errs[0] == pytest.approx(metrics.mpjpe(shifted, walk, units="mm")) and errs[0] > 0
    assert errs[1:] == [None, None] and unit == "mm"
    other = _bigger_rig(walk, rename=True)
    errs, unit = viz.reference_errors([other, other.with_poses(other.poses + 0.1)], 0)
    assert unit == "units" and errs[1] == pytest.approx(
        metrics.mpjpe(other.with_poses(other.poses + 0.1), other)
    )
    assert viz.reference_errors([walk], None) == ([None], "")


def test_mixed_rigs_get_their_own_scale(walk):
    big = _bigger_rig(walk)
    views = [viz.project(walk), viz.project(big)]
    same = viz._row_limits([walk, walk[5:]], [views[0], views[0][5:]], [0.0, 0.0])
    assert same[0] == same[1]
    mixed = viz._row_limits([walk, big], views, [0.0, 0.0])
    assert mixed[0] == viz._row_limits([walk], views[:1], [0.0])[0]
    assert mixed[1] == viz._row_limits([big], views[1:], [0.0])[0] != mixed[0]


def test_a_capped_animation_says_so(tmp_path, walk):
    with pytest.warns(UserWarning, match=r"showing frames 10-19 of 10-69 \(max_frames=4\)"):
        viz.animate([walk], tmp_path / "a.gif", fps=40, max_frames=4, first_frame=10)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        viz.animate([walk[:12]], tmp_path / "b.gif", fps=40, max_frames=4)  # not capped


def test_scale_bar_in_millimetres_when_the_unit_is_known(walk):
    class Inches:
        unit_mm = 25.4

    length, label = viz._scale_bar(Inches(), 40.0)  # 40 in = 1016 mm wide: a quarter ~ 254 mm
    assert label == "20 cm" and length == pytest.approx(200 / 25.4)
    assert viz._scale_bar(_bigger_rig(walk, rename=True), 40.0)[1] == "10 units"
