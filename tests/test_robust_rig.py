"""The rig (each joint's parent, ``Motion.pose_parents``) in the robust path: the spike
detector then asks whether a lone turn of a joint is alone among the joints a turn of the
body would move with it, not among all joints; ``gkpca denoise --robust`` passes the file's
rig and says what it flagged."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import gkpca
from cli_helpers import run
from gkpca import _core
from gkpca._skeleton_check import parents_in_order
from gkpca.mocap import procedural

SIGMA = 0.002


def _turned(v: np.ndarray, chord: float) -> np.ndarray:
    """``v`` turned (its length kept) so that it moves by ``chord``."""
    length = float(np.linalg.norm(v))
    e = np.array([0.0, 0.0, 1.0]) if abs(v[2]) < 0.9 * length else np.array([1.0, 0.0, 0.0])
    u = np.cross(v, e)
    u /= np.linalg.norm(u)
    a = 2.0 * np.arcsin(chord / (2.0 * length))
    return np.cos(a) * v + np.sin(a) * length * u


@pytest.fixture(scope="module")
def take():
    motion = procedural.walking(n_frames=360, seed=1)
    X = motion.poses + np.random.default_rng(4).normal(0, SIGMA, motion.poses.shape)
    return motion, X


def _ends(parents: np.ndarray) -> list[int]:
    """Joints no other joint has as parent (end sites), each with a parent."""
    return [g for g in range(len(parents)) if parents[g] >= 0 and g not in set(parents)]


def _chain(parents: np.ndarray, g: int) -> set[int]:
    out = {g}
    while parents[g] >= 0:
        g = int(parents[g])
        out.add(g)
    return out


def test_with_the_rig_two_lone_turns_at_one_frame_on_different_chains_are_flagged(take):
    motion, X = take
    parents = np.asarray(motion.pose_parents)
    ends = _ends(parents)
    # two end segments whose chains share no joint (a left and a right limb)
    a, b = next(
        (p, q) for p in ends for q in ends if p < q and not _chain(parents, p) & _chain(parents, q)
    )
    Y = X.copy()
    for g in (a, b):
        block = slice(3 * g, 3 * g + 3)
        Y[180, block] = _turned(Y[180, block], 20 * SIGMA * np.sqrt(3))
        assert np.isclose(np.linalg.norm(Y[180, block]), np.linalg.norm(X[180, block]))
    sig = np.full(X.shape[1], SIGMA)

    def flagged(**kw):
        out, _, _ = _core.detect_outliers(np.ascontiguousarray(Y), sig, **kw)
        return out.reshape(len(Y), -1, 3).any(axis=2)

    # without the rig each turn is "not alone" (the other is off at the same frame)
    plain = flagged()
    assert not plain[180, a] and not plain[180, b]
    rig = flagged(parents=parents.tolist())
    assert rig[180, a] and rig[180, b]
    assert np.count_nonzero(rig) - np.count_nonzero(plain) == 2


def test_a_rig_that_relates_every_joint_gives_the_result_without_a_rig(take):
    motion, X = take
    est = gkpca.PCADenoiser(n_components=12).fit(procedural.walking(n_frames=480).poses)
    Y = X.copy()
    rng = np.random.default_rng(2)
    for t in rng.choice(len(Y), 8, replace=False):
        g = int(rng.integers(0, Y.shape[1] // 3))
        Y[t, 3 * g : 3 * g + 3] += 12 * SIGMA * rng.choice([-1.0, 1.0], 3)
    one_chain = list(range(-1, Y.shape[1] // 3 - 1))  # 0 <- 1 <- 2 ...
    Z0 = est.denoise(Y, robust=True)
    flags0 = est.denoise_info_.outliers.copy()
    Z1 = est.denoise(Y, robust=True, parents=one_chain)
    assert np.array_equal(est.denoise_info_.outliers, flags0) and flags0.any()
    assert np.array_equal(Z0, Z1)


def test_a_wrong_rig_is_refused_with_what_is_wrong(take):
    motion, X = take
    est = gkpca.PCADenoiser(n_components=12).fit(procedural.walking(n_frames=480).poses)
    parents = list(np.asarray(motion.pose_parents))
    n = len(parents)
    for bad, what in [
        (parents[:-1], f"one entry per joint \\({n}"),
        ([*parents[:-1], n + 3], f"parents\\[{n - 1}\\] = {n + 3}"),
        ([(g + 1) % n for g in range(n)], "its own ancestor"),
        (["hip"] * n, "sequence of joint indices"),
    ]:
        with pytest.raises(gkpca.InputError, match=what):
            est.denoise(X, robust=True, parents=bad)


def test_denoise_robust_on_the_command_line_flags_spikes_and_says_so(tmp_path, capsys):
    train, clean = tmp_path / "train.bvh", tmp_path / "take.bvh"
    procedural.walking(n_frames=480, seed=0).save(train)
    procedural.walking(n_frames=360, seed=1).save(clean)
    model, jitter, noisy = tmp_path / "m.gkpca", tmp_path / "j.bvh", tmp_path / "noisy.bvh"
    assert run(capsys, "-q", "fit", train, "--method", "pca", "-o", model)[0] == 0
    assert run(capsys, "-q", "noise", clean, "--std", "0.002", "-o", jitter)[0] == 0
    code, _, err = run(capsys, "noise", jitter, "--model", "spikes", "--magnitude", "0.05",
                       "--seed", "3", "-o", noisy)  # fmt: skip
    assert code == 0, err

    def n_outliers(err: str) -> int:
        (n,) = [int(ln.split("outliers=")[1].split()[0]) for ln in err.splitlines()
                if "outliers=" in ln]  # fmt: skip
        return n

    code, _, err = run(capsys, "denoise", noisy, "-m", model, "-o", tmp_path / "plain.bvh")
    assert code == 0 and n_outliers(err) == 0, err
    code, _, err = run(capsys, "denoise", noisy, "-m", model, "--robust", "-o", tmp_path / "r.bvh")
    assert code == 0 and n_outliers(err) > 0, err
    # a batch: a folder done without --robust is done again with it (the journal's key)
    out = tmp_path / "out"
    assert run(capsys, "-q", "denoise", noisy, "-m", model, "-o", out)[0] == 0
    code, stdout, err = run(capsys, "denoise", noisy, "-m", model, "-o", out)
    assert code == 0 and "1 already done" in stdout + err, stdout + err
    code, stdout, err = run(capsys, "denoise", noisy, "-m", model, "--robust", "-o", out)
    assert code == 0 and "1 de-noised, 0 already done" in stdout + err, stdout + err
    # and --robust is checked like any option
    code, _, err = run(capsys, "denoise", noisy, "-m", model, "--robust=yes", "-o", out)
    assert code == 2 and "robust" in err


@settings(derandomize=True, max_examples=60, deadline=None)
@given(st.integers(1, 12).flatmap(
    lambda n: st.tuples(
        st.lists(st.integers(-1, n - 1), min_size=n, max_size=n),
        st.permutations(list(range(n))),
    )
))  # fmt: skip
def test_the_rig_follows_the_joints_into_the_models_order(case):
    raw, perm = case
    parents = [p if p < g else -1 for g, p in enumerate(raw)]  # a forest: parents come first
    order = np.array([3 * j + c for j in perm for c in range(3)])
    new = parents_in_order(parents, order)
    for place, joint in enumerate(perm):
        if parents[joint] < 0:
            assert new[place] == -1
        else:  # the new parent is the place the old parent went to
            assert perm[new[place]] == parents[joint]
    assert np.array_equal(parents_in_order(parents, None), parents)
