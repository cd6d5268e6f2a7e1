"""gkpca.noise: gaps, spikes, AR(1) and Gaussian noise (properties, oracles, reproducibility),
and the ``gkpca noise --model`` options."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from tests.cli_helpers import one_error_line, run

from gkpca import InputError, mocap, noise

PROP = settings(derandomize=True, max_examples=40, deadline=None)


def _runs(col: np.ndarray) -> list[tuple[int, int]]:
    """(start, length) of every run of True in a boolean vector."""
    d = np.diff(np.r_[0, col.astype(np.int8), 0])
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    return list(zip(starts.tolist(), (ends - starts).tolist(), strict=True))


@st.composite
def gap_problems(draw):
    n = draw(st.integers(200, 400))
    nj = draw(st.integers(1, 8))
    lo = draw(st.integers(1, 20))
    hi = draw(st.integers(lo, 30))
    n_gaps = draw(st.integers(0, 2 * nj))
    seed = draw(st.integers(0, 2**31))
    whole = draw(st.sampled_from([0.0, 0.3]))
    return n, nj, (lo, hi), n_gaps, seed, whole


@PROP
@given(gap_problems())
def test_gap_masks_are_the_nan_positions_and_every_run_is_one_gap_within_bounds(p):
    n, nj, length, n_gaps, seed, whole = p
    X = np.random.default_rng(0).normal(size=(n, 3 * nj))
    try:
        Xn, mask = noise.add_gaps(X, n_gaps, length=length, seed=seed, whole_frames=whole)
    except InputError as exc:  # a crowded take: refused, never overlapping gaps
        assert "no room" in str(exc)
        assume(False)
    assert np.array_equal(np.isnan(Xn), mask)
    assert np.array_equal(Xn[~mask], X[~mask])  # nothing else changed
    blocks = mask.reshape(n, nj, 3)
    assert np.all(blocks.all(axis=2) == blocks.any(axis=2))  # a joint loses all 3 values
    per_joint = blocks[:, :, 0]
    runs = [r for j in range(nj) for r in _runs(per_joint[:, j])]
    assert all(length[0] <= L <= length[1] for _, L in runs)
    # whole-frame gaps are one run on every joint; the others one run on one joint
    rec = noise.apply("gaps", X, seed=seed, n_gaps=n_gaps, length=length, whole_frames=whole)
    assert np.array_equal(rec.mask, mask)
    assert len(rec.events) == n_gaps
    assert sum(len(e["joints"]) for e in rec.events) == len(runs)


def test_gaps_only_hit_the_joints_asked_for_and_reach_the_ends_of_the_take():
    X = np.zeros((300, 15))
    hit_start = hit_end = False
    for seed in range(30):
        _, mask = noise.add_gaps(X, 3, length=(5, 30), joints=[1, 3], seed=seed, edges=0.5)
        blocks = mask.reshape(300, 5, 3).any(axis=2)
        assert not blocks[:, [0, 2, 4]].any()
        hit_start |= bool(blocks[0].any())
        hit_end |= bool(blocks[-1].any())
    assert hit_start and hit_end


def test_whole_frame_gaps_remove_every_joint():
    Xn, mask = noise.add_gaps(np.ones((100, 9)), 2, length=10, seed=3, whole_frames=1.0)
    rows = mask.any(axis=1)
    assert np.array_equal(mask.all(axis=1), rows) and rows.sum() == 20


def test_gaps_that_cannot_fit_are_refused_with_the_reason():
    with pytest.raises(InputError, match="no room"):
        noise.add_gaps(np.zeros((50, 3)), 5, length=(20, 20), seed=0)
    with pytest.raises(InputError, match="longer than the take"):
        noise.add_gaps(np.zeros((10, 3)), 1, length=(20, 30))
    with pytest.raises(InputError, match="multiple of 3"):
        noise.add_gaps(np.zeros((10, 4)), 1, length=2)
    with pytest.raises(InputError, match="out of range"):
        noise.add_gaps(np.zeros((10, 6)), 1, length=2, joints=[2])


@pytest.mark.parametrize("rho", [0.0, 0.5, 0.9, -0.6])
def test_ar1_has_the_stationary_std_and_lag_autocorrelation_asked_for(rho):
    std, n = 0.7, 40000
    E = noise.add_ar1(np.zeros((n, 3)), std, rho, seed=11)
    for c in range(3):
        e = E[:, c]
        assert abs(e.std() / std - 1) < 0.05
        for lag in (1, 2):
            r = np.corrcoef(e[lag:], e[:-lag])[0, 1]
            assert abs(r - rho**lag) < 0.03
    # stationary from the first frame: the first values have the std too (over columns)
    first = noise.add_ar1(np.zeros((2, 20000)), std, rho, seed=2)[0]
    assert abs(first.std() / std - 1) < 0.05


def test_ar1_rejects_a_non_stationary_rho():
    with pytest.raises(InputError, match="rho"):
        noise.add_ar1(np.zeros((5, 3)), 1.0, 1.0)


def test_gaussian_noise_is_numpys_draw_for_the_seed():
    X = np.arange(30.0).reshape(10, 3)
    Xn = noise.add_gaussian(X, 0.3, seed=5)
    assert np.array_equal(Xn, X + np.random.default_rng(5).normal(0, 0.3, X.shape))
    assert np.array_equal(X, np.arange(30.0).reshape(10, 3))  # the input is not changed


@st.composite
def spike_problems(draw):
    n = draw(st.integers(20, 300))
    nj = draw(st.integers(2, 8))
    rate = draw(st.floats(0.0, 0.5))
    per = draw(st.integers(1, nj))
    swaps = draw(st.sampled_from([0.0, 0.5, 1.0]))
    seed = draw(st.integers(0, 2**31))
    return n, nj, rate, per, swaps, seed


@PROP
@given(spike_problems())
def test_spikes_hit_the_asked_number_of_frames_and_joints_by_the_magnitude(p):
    n, nj, rate, per, swaps, seed = p
    X = np.random.default_rng(1).normal(size=(n, 3 * nj))
    scale = 0.25
    Xn, mask = noise.add_spikes(
        X, rate, 4.0, swaps=swaps, seed=seed, joints_per_frame=per, scale=scale
    )
    frames = mask.any(axis=1)
    assert frames.sum() == round(rate * n)
    blocks = mask.reshape(n, nj, 3)
    assert np.all(blocks.all(axis=2) == blocks.any(axis=2))
    assert np.all(blocks[frames].any(axis=2).sum(axis=1) == per)
    assert np.array_equal(Xn[~mask], X[~mask])
    d = (Xn - X).reshape(n, nj, 3)
    src = X.reshape(n, nj, 3)
    for f, j in zip(*np.nonzero(blocks.any(axis=2)), strict=True):
        spike = np.allclose(np.abs(d[f, j]), 4.0 * scale)
        swap = any(np.array_equal(Xn.reshape(n, nj, 3)[f, j], src[f, k]) for k in range(nj))
        assert spike or swap
        if swaps == 0.0:
            assert spike


def test_swaps_take_another_joints_vector():
    X = np.random.default_rng(0).normal(size=(100, 12))
    rec = noise.apply("spikes", X, seed=4, rate=0.2, magnitude=5.0, swaps=1.0)
    assert len(rec.events) == 20 and all(e["swap_from"] is not None for e in rec.events)
    for e in rec.events:
        f, j, k = e["frame"], e["joint"], e["swap_from"]
        assert np.array_equal(rec.poses[f, 3 * j : 3 * j + 3], X[f, 3 * k : 3 * k + 3])


def test_spike_magnitude_in_units_of_the_poses_sd():
    X = np.random.default_rng(0).normal(0, 2.0, size=(400, 6))
    Xn, mask = noise.add_spikes(X, 0.1, 3.0, seed=1, scale="sd")
    assert np.allclose(np.abs(Xn - X)[mask], 3.0 * X.std(axis=0).mean())


@pytest.mark.parametrize(
    "model, params",
    [
        ("gaussian", {"std": 0.2}),
        ("ar1", {"std": 0.2, "rho": 0.8}),
        ("gaps", {"n_gaps": 4, "length": (3, 9)}),
        ("spikes", {"rate": 0.1, "magnitude": 2.0, "swaps": 0.5}),
    ],
)
def test_every_model_is_reproducible_by_seed_and_differs_between_seeds(model, params):
    X = np.random.default_rng(2).normal(size=(120, 9))
    a = noise.apply(model, X, seed=7, **params)
    b = noise.apply(model, X, seed=7, **params)
    c = noise.apply(model, X, seed=8, **params)
    assert np.array_equal(a.poses, b.poses, equal_nan=True) and np.array_equal(a.mask, b.mask)
    assert not np.array_equal(a.poses, c.poses, equal_nan=True)
    assert a.seed == 7 and "seed 7" in a.summary()


# --------------------------------------------------------------------------- command line
def test_cli_gaps_go_to_npz_with_the_mask_and_the_seed(capsys, tmp_path):
    out = tmp_path / "gaps.npz"
    code, _, err = run(
        capsys, "noise", "procedural:walking", "--model", "gaps", "--gaps", "3",
        "--gap-length", "5,20", "--joints", "LeftLeg,RightLeg", "--seed", "9", "-o", out,
    )  # fmt: skip
    assert code == 0, err
    assert "seed 9" in err and err.count("gkpca: gap:") == 3
    take = mocap.load_npz(out)
    assert np.array_equal(np.isnan(take.poses), take.mask) and take.mask.any()
    assert take.meta["noise"]["seed"] == 9
    names = set(
        np.array(take.joint_names)[take.mask.reshape(len(take.poses), -1, 3)[:, :, 0].any(0)]
    )
    assert names <= {"LeftLeg", "RightLeg"}


@pytest.mark.parametrize("suffix", [".bvh", ".npy", ".csv"])
def test_cli_refuses_to_write_gaps_other_than_npz(capsys, tmp_path, suffix):
    out = tmp_path / f"gaps{suffix}"
    code, _, err = run(capsys, "noise", "procedural:walking", "--model", "gaps", "-o", out)
    line = one_error_line(err)
    assert code == 1 and ".npz" in line
    assert suffix != ".bvh" or "BVH cannot hold a gap" in line
    assert not out.exists()


def test_cli_rejects_options_of_another_model(capsys, tmp_path):
    out = tmp_path / "n.npy"
    code, _, err = run(
        capsys, "noise", "procedural:walking", "--std", "1", "--rate", "0.1", "-o", out
    )
    assert code == 1 and "--rate applies to --model spikes" in one_error_line(err)
    code, _, err = run(capsys, "noise", "procedural:walking", "--model", "ar1", "-o", out)
    assert code == 1 and "needs --std" in one_error_line(err)


def test_cli_spikes_in_pose_space_match_the_library(capsys, tmp_path):
    out = tmp_path / "s.npz"
    code, _, err = run(
        capsys, "noise", "procedural:walking", "--model", "spikes", "--rate", "0.05",
        "--magnitude", "2", "--seed", "3", "-o", out,
    )  # fmt: skip
    assert code == 0, err
    from gkpca import cli

    clean = mocap.procedural.generate("walking", n_frames=cli.DEFAULT_PROCEDURAL_FRAMES).poses
    want, _ = noise.add_spikes(clean, 0.05, 2.0, seed=3)
    take = mocap.load_npz(out)
    assert np.array_equal(take.poses, want)  # .npz: exact, not projected on the skeleton
    assert np.array_equal(take.outliers, noise.add_spikes(clean, 0.05, 2.0, seed=3)[1])
    assert not take.mask.any()  # nothing missing
