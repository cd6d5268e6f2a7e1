"""MotionDenoiser, judged as users judge it: fitted on one clean walk, it de-noises held-out
motion at any noise level without being told the level, never worse than the noisy input;
motion unlike the training one falls back to the temporal stage; bone lengths of another
subject are normalised and restored; model files round-trip."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import gkpca
from gkpca import mocap
from gkpca._motion_denoiser import bone_lengths
from mocap_helpers import cmu_path


def _mse(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.mean(np.sum((a - b) ** 2, axis=1)))


@pytest.fixture(scope="module")
def walk() -> dict:
    """A model fitted on the first 240 frames of 35_01.bvh; the rest is held out."""
    cmu = cmu_path()
    X = mocap.load(cmu / "35_01.bvh").poses
    train, test = X[:240], X[240:]
    est = gkpca.MotionDenoiser(fps=120.0).fit(train)
    return {"est": est, "train": train, "test": test, "sd": float(np.mean(np.std(train, 0)))}


@pytest.fixture(scope="module")
def walk_amc() -> gkpca.MotionDenoiser:
    cmu = cmu_path()
    return gkpca.MotionDenoiser(fps=120.0).fit(mocap.load(cmu / "35_01.amc").poses)


@settings(derandomize=True, max_examples=12, deadline=None)
@given(level=st.sampled_from([0.02, 0.05, 0.1, 0.25, 0.5, 1.0]), seed=st.integers(0, 2**16))
def test_output_error_never_above_the_noisy_inputs_on_held_out_motion(walk, level, seed):
    est, clean = walk["est"], walk["test"]
    noisy = clean + np.random.default_rng(seed).normal(0.0, level * walk["sd"], clean.shape)
    Z = est.denoise(noisy)
    assert Z.shape == noisy.shape
    assert _mse(clean, Z) <= _mse(clean, noisy)
    info = est.denoise_info_
    # the risk estimate the setting was chosen by is never above the noisy input's, and it
    # tracks the real error (an independent oracle: the clean motion)
    assert info.risk <= info.risk_noisy
    assert abs(info.risk - _mse(clean, Z)) <= 0.35 * _mse(clean, noisy)


@pytest.mark.parametrize("level", [0.05, 0.5])
def test_noise_level_is_estimated_from_the_input(walk, level):
    est, clean = walk["est"], walk["test"]
    noisy = clean + np.random.default_rng(1).normal(0.0, level * walk["sd"], clean.shape)
    est.denoise(noisy)
    info = est.denoise_info_
    assert info.noise_std.shape == (clean.shape[1],)
    assert info.noise_level == pytest.approx(level * walk["sd"], rel=0.3)
    rung = info.setting["rung"]
    ladder = [r["noise_std"] for r in est.rungs_]
    assert rung in ladder
    assert abs(np.log(rung) - np.log(info.noise_level)) == pytest.approx(
        min(abs(np.log(r) - np.log(info.noise_level)) for r in ladder)
    )


def test_denoise_info_reports_setting_and_fallback(walk):
    est, clean = walk["est"], walk["test"]
    noisy = clean + np.random.default_rng(2).normal(0.0, 0.25 * walk["sd"], clean.shape)
    Z, info = est.denoise(noisy, return_info=True)
    assert info is est.denoise_info_
    assert info.fallback.shape == (len(clean),) and info.fallback.dtype == bool
    assert info.n_fallback == int(info.fallback.sum())
    s = info.setting
    assert s["stage"] in ("input", "temporal", "kernel", "kernel+temporal")
    assert 0.0 <= s["alpha"] <= 1.0 and s["tau"] >= 1.0
    # the guard: no frame moves further than tau times the radius the noise explains
    radius = np.sqrt(np.sum(info.noise_std**2))
    moved = np.linalg.norm(Z - noisy, axis=1)
    assert moved.max() <= s["tau"] * radius * (1 + 1e-9)
    text = repr(info)
    assert len(text) < 120 and "noise_level" in text and "n_fallback" in text
    assert "fell back" in info.summary()


def test_motion_unlike_the_training_motion_falls_back_and_is_not_made_worse(walk_amc):
    """A walking model on boxing (CMU 13_17, another subject): most frames are flagged, and
    the output is still no worse than the noisy input."""
    cmu = cmu_path()
    box = mocap.load(cmu / "13_17.amc").poses[1000:1600]
    sd = walk_amc.train_sd_
    for level in (0.05, 0.5):
        noisy = box + np.random.default_rng(3).normal(0.0, level * sd, box.shape)
        Z = walk_amc.denoise(noisy)
        info = walk_amc.denoise_info_
        assert info.n_fallback >= 0.5 * len(box)
        assert _mse(box, Z) <= _mse(box, noisy)
    # the same model's held-out walking frames are mostly not flagged
    walk = mocap.load(cmu / "35_01.amc").poses
    noisy = walk + np.random.default_rng(4).normal(0.0, 0.5 * sd, walk.shape)
    walk_amc.denoise(noisy)
    assert walk_amc.denoise_info_.n_fallback <= 0.1 * len(walk)


def test_guard_and_fallback_can_be_switched_off(walk):
    train, clean = walk["train"], walk["test"]
    est = gkpca.MotionDenoiser(fps=120.0, guard=False, fallback=False)
    est.set_params(n_basis=120)
    est.fit(train)
    noisy = clean + np.random.default_rng(5).normal(0.0, 0.25 * walk["sd"], clean.shape)
    est.denoise(noisy)
    assert est.denoise_info_.n_fallback == 0
    assert est.denoise_info_.setting["tau"] == np.inf


def test_bone_lengths_are_normalised_to_the_training_skeleton_and_restored(walk_amc):
    """Another subject's bones (02_02.amc): the input is scaled to the training skeleton's
    lengths for the model and the output has the input's own lengths."""
    cmu = cmu_path()
    other = mocap.load(cmu / "02_02.amc").poses
    sd = walk_amc.train_sd_
    noisy = other + np.random.default_rng(6).normal(0.0, 0.1 * sd, other.shape)
    Z = walk_amc.denoise(noisy)
    info = walk_amc.denoise_info_
    own = bone_lengths(other)
    train = walk_amc.bone_lengths_
    used = train > 1e-9
    # the scale factors map the input's bones onto the training skeleton's
    np.testing.assert_allclose((own * info.bone_scale)[used], train[used], rtol=0.03)
    # the output keeps the input's own bone lengths, not the training skeleton's
    np.testing.assert_allclose(bone_lengths(Z)[used], own[used], rtol=0.03)
    assert _mse(other, Z) <= _mse(other, noisy)


def test_bone_length_round_trip_on_a_rescaled_skeleton(walk):
    """Scaling every bone of the held-out walk (a subject of other proportions): the model
    sees the bones scaled back to the training lengths, the output has the scaled lengths,
    and it is still no worse than the noisy input."""
    est, clean = walk["est"], walk["test"]
    rng = np.random.default_rng(7)
    fb = rng.uniform(0.8, 1.25, clean.shape[1] // 3)
    f = np.repeat(fb, 3)
    big = clean * f
    noisy = big + rng.normal(0.0, 0.1 * walk["sd"], clean.shape)
    Z = est.denoise(noisy)
    used = bone_lengths(clean) > 0  # bones of length 0 (cgspeed's LHipJoint...) have none
    np.testing.assert_allclose(est.denoise_info_.bone_scale[used], 1 / fb[used], rtol=0.03)
    np.testing.assert_allclose(bone_lengths(Z)[used], bone_lengths(big)[used], rtol=0.03)
    assert _mse(big, Z) <= _mse(big, noisy)


def test_model_file_round_trip_denoises_identically(walk, tmp_path):
    est, clean = walk["est"], walk["test"]
    noisy = clean + np.random.default_rng(8).normal(0.0, 0.25 * walk["sd"], clean.shape)
    path = tmp_path / "walk.gkpca"
    est.save(str(path))
    est2 = gkpca.load(path)
    assert type(est2) is gkpca.MotionDenoiser
    assert est2.get_params() == est.get_params()
    np.testing.assert_array_equal(est2.denoise(noisy), est.denoise(noisy))
    assert est2.denoise_info_.setting == est.denoise_info_.setting
    np.testing.assert_array_equal(est2.denoise_info_.fallback, est.denoise_info_.fallback)
    np.testing.assert_array_equal(est2.noise_floor_, est.noise_floor_)


def test_model_file_without_a_noise_floor_uses_the_plain_estimate(walk, tmp_path):
    """A model file from before the noise floor (no ``noise_floor`` array) still loads, and
    its noise estimate is the plain one."""
    est, clean = walk["est"], walk["test"]
    noisy = clean + np.random.default_rng(9).normal(0.0, 0.05 * walk["sd"], clean.shape)
    old = copy.deepcopy(est)
    old.noise_floor_ = None
    path = tmp_path / "old.gkpca"
    old.save(str(path))
    back = gkpca.load(path)
    assert back.noise_floor_ is None
    back.denoise(noisy)
    np.testing.assert_allclose(
        back.denoise_info_.noise_std, gkpca.estimate_noise(noisy, fps=120.0), rtol=0, atol=0
    )
    est.denoise(noisy)
    np.testing.assert_allclose(
        est.denoise_info_.noise_std,
        gkpca.estimate_noise(noisy, fps=120.0, clean=walk["train"]),
        rtol=1e-12,
    )


def test_bad_input_is_named():
    est = gkpca.MotionDenoiser()
    with pytest.raises(gkpca.NotFittedError):
        est.denoise(np.zeros((20, 6)))
    with pytest.raises(gkpca.InputError, match="training frames"):
        est.fit(np.zeros((5, 6)))
    with pytest.raises(gkpca.InputError, match="fps"):
        gkpca.MotionDenoiser(fps=-1).fit(np.zeros((50, 6)))
    t = np.arange(200) / 120
    X = np.c_[np.sin(2 * t), np.cos(3 * t), np.sin(t)]
    est = gkpca.MotionDenoiser(n_basis=50).fit(X)
    with pytest.raises(gkpca.InputError, match="at least"):
        est.denoise(X[:3])
    with pytest.raises(gkpca.InputError, match="values per pose"):
        est.denoise(np.zeros((20, 4)))
    assert est.bone_lengths_ is not None  # 3 values: one bone


def test_cli_fits_motion_denoiser_by_default_and_reports_what_it_did(tmp_path, capsys):
    from cli_helpers import one_error_line, run

    model, noisy, out = tmp_path / "walk.gkpca", tmp_path / "noisy.bvh", tmp_path / "d.bvh"
    assert run(capsys, "-q", "fit", "procedural:walking", "-o", model)[0] == 0
    assert type(gkpca.load(model)) is gkpca.MotionDenoiser
    assert run(capsys, "-q", "noise", "procedural:walking:1", "--std", "0.3", "-o", noisy)[0] == 0
    code, _, err = run(capsys, "-q", "denoise", noisy, "-m", model, "-o", out)
    assert code == 0, err
    assert "estimated noise std" in err and "fell back" in err and "stage" in err
    clean = mocap.procedural.walking(n_frames=480, seed=1).poses
    assert _mse(clean, mocap.load(out).poses) < _mse(clean, mocap.load(noisy).poses)
    # the other methods' options are refused with the default method, in one line
    code, _, err = run(capsys, "fit", "procedural:walking", "-o", tmp_path / "m", "--sigma", "2")
    assert code == 1 and "--sigma" in one_error_line(err)
    assert run(capsys, "-q", "fit", "procedural:walking", "-o", model, "--method", "pca")[0] == 0


def test_thirty_fps_motion_is_denoised_and_not_made_worse():
    """At 30 fps (Bandai-Namco's rate) the temporal grid scales with the frame rate; windows
    too short for the smoothers' order are left out instead of failing."""
    from gkpca.mocap import procedural

    walk = procedural.walking(n_frames=480, seed=0).poses[::4]  # 120 -> 30 fps
    test = procedural.walking(n_frames=480, seed=1).poses[::4]
    est = gkpca.MotionDenoiser(fps=30.0).fit(walk)
    sd = float(np.mean(np.std(walk, 0)))
    noisy = test + np.random.default_rng(3).normal(0.0, 0.1 * sd, test.shape)
    Z = est.denoise(noisy)
    assert Z.shape == noisy.shape and np.all(np.isfinite(Z))
    assert _mse(test, Z) <= _mse(test, noisy)


@settings(derandomize=True, max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), m=st.integers(2, 3))
def test_simplex_combination_is_the_exact_optimum(seed, m):
    """``_simplex_min`` against a brute-force grid over ``{a >= 0, sum a <= 1}``: its point
    is feasible and no grid point has a lower ``a' g a + 2 a' v``."""
    from itertools import product

    from gkpca._motion_denoiser import _simplex_min

    rng = np.random.default_rng(seed)
    B = rng.normal(size=(m + 2, m))
    g = B.T @ B + 1e-3 * np.eye(m)
    v = rng.normal(size=m) * rng.uniform(0.1, 3.0)

    def f(a):
        return float(a @ g @ a + 2.0 * a @ v)

    grid = np.linspace(0.0, 1.0, 41)
    pts = [np.array(p) for p in product(grid, repeat=m) if sum(p) <= 1.0 + 1e-12]
    brute = min(f(a) for a in pts)
    found = _simplex_min(g, v, 1, m)
    best = 0.0  # a = 0
    if found is not None:
        val, a = found
        assert np.all(a >= 0) and a.sum() <= 1.0 + 1e-12
        assert val == pytest.approx(f(a), rel=1e-12, abs=1e-12)
        best = min(best, val)
    assert best <= brute + 1e-9
    assert best >= brute - 0.05 * (abs(brute) + 1.0)  # the grid is within 1/40 of it


def test_combination_can_be_turned_off_and_is_never_above_the_single_setting(walk):
    est, clean = walk["est"], walk["test"]
    noisy = clean + np.random.default_rng(5).normal(0.0, 0.25 * walk["sd"], clean.shape)
    single = copy.deepcopy(est).set_params(combine=False)
    Zs = single.denoise(noisy)
    assert single.denoise_info_.setting["mix"] is None
    Zc = est.denoise(noisy)
    assert est.denoise_info_.risk <= single.denoise_info_.risk
    if est.denoise_info_.setting["mix"] is not None:
        w = [t["weight"] for t in est.denoise_info_.setting["mix"]]
        assert min(w) > 0 and sum(w) <= 1 + 1e-12
        assert not np.array_equal(Zs, Zc)
        assert "combined with SURE weights" in est.denoise_info_.summary()
