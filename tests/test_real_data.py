"""Real motion: fit on CMU walk 35_01, de-noise a noisy copy of walk 35_02 (issue 2).

A minimal BVH reader lives here (independent of ``gkpca.mocap``): it parses the hierarchy and
the motion, runs forward kinematics with the root translation and orientation removed, and
describes a pose by its bone vectors (each joint's and end site's position minus its parent's).
Frame 1 of a cgspeed BVH is a made-up reference pose and is dropped.

The de-noising settings (k and sigma for KPCA, k for PCA) are chosen on the training trial
only: fit on its first 75 %, de-noise a noisy copy of the last 25 %. The test trial is used once.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest

import gkpca

NOISE_FRACTION = 0.5  # noise std as a fraction of the mean per-coordinate std of the training poses
KPCA_GRID = {"n_components": [4, 8, 16, 32, 64], "sigma_factor": [0.5, 1.0, 2.0, 4.0]}
PCA_GRID = [1, 2, 4, 8, 12, 16, 24, 32]


# --------------------------------------------------------------------------------------------
# a minimal BVH reader
# --------------------------------------------------------------------------------------------
class Bvh:
    """Joints (ROOT/JOINT and End Site) in file order, parents, offsets, channels, motion."""

    def __init__(self, path: Path) -> None:
        tok = path.read_text().split()
        if tok[0] != "HIERARCHY":
            raise ValueError(f"{path}: not a BVH file")
        self.names: list[str] = []
        self.parents: list[int] = []
        self.offsets: list[np.ndarray] = []
        self.channels: list[list[str]] = []
        stack: list[int] = []
        i = 1
        while tok[i] != "MOTION":
            t = tok[i]
            if t in ("ROOT", "JOINT", "End"):
                name = tok[i + 1] if t != "End" else f"{self.names[stack[-1]]}/end"
                self.names.append(name)
                self.parents.append(stack[-1] if stack else -1)
                self.offsets.append(np.zeros(3))
                self.channels.append([])
                i += 2
            elif t == "{":
                stack.append(len(self.names) - 1)
                i += 1
            elif t == "}":
                stack.pop()
                i += 1
            elif t == "OFFSET":
                self.offsets[stack[-1]] = np.array([float(v) for v in tok[i + 1 : i + 4]])
                i += 4
            elif t == "CHANNELS":
                c = int(tok[i + 1])
                self.channels[stack[-1]] = tok[i + 2 : i + 2 + c]
                i += 2 + c
            else:
                raise ValueError(f"{path}: unexpected token {t!r}")
        assert tok[i + 1] == "Frames:" and tok[i + 3 : i + 5] == ["Frame", "Time:"]
        n_frames = int(tok[i + 2])
        self.frame_time = float(tok[i + 5])
        n_ch = sum(len(c) for c in self.channels)
        values = np.array(tok[i + 6 :], dtype=np.float64)
        if values.size != n_frames * n_ch:
            raise ValueError(f"{path}: {values.size} motion values, expected {n_frames}x{n_ch}")
        self.motion = values.reshape(n_frames, n_ch)


def _axis_rotation(axis: str, degrees: np.ndarray) -> np.ndarray:
    """Rotation matrices (frames x 3 x 3) about a coordinate axis, right-handed."""
    a = np.deg2rad(degrees)
    c, s = np.cos(a), np.sin(a)
    R = np.zeros((a.shape[0], 3, 3))
    i = "XYZ".index(axis)
    j, k = (i + 1) % 3, (i + 2) % 3
    R[:, i, i] = 1.0
    R[:, j, j] = c
    R[:, k, k] = c
    R[:, j, k] = -s
    R[:, k, j] = s
    return R


def bone_vectors(bvh: Bvh, drop_reference: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Poses (frames x 3B): for every non-root joint and end site with a non-zero offset, its
    position minus its parent's, with root translation zero and root rotation the identity.

    A joint's local rotation is the product of its rotation channels in channel order (so
    ``Zrotation Yrotation Xrotation`` gives Rz Ry Rx), and
    ``p_child = p_parent + R_parent_global @ offset_child``. Zero-length bones (whose vector is
    identically zero) are left out. Also returns the bone lengths.
    """
    motion = bvh.motion[1:] if drop_reference else bvh.motion
    nf = motion.shape[0]
    col = 0
    R_global: list[np.ndarray] = []
    vectors, lengths = [], []
    for j, parent in enumerate(bvh.parents):
        R_local = np.broadcast_to(np.eye(3), (nf, 3, 3))
        for ch in bvh.channels[j]:
            if ch.endswith("rotation"):
                R_local = R_local @ _axis_rotation(ch[0].upper(), motion[:, col])
            col += 1
        if parent < 0:  # root: orientation and translation removed
            R_global.append(np.broadcast_to(np.eye(3), (nf, 3, 3)))
            continue
        R_global.append(R_global[parent] @ R_local)
        if np.any(bvh.offsets[j] != 0):
            vectors.append(R_global[parent] @ bvh.offsets[j])
            lengths.append(np.linalg.norm(bvh.offsets[j]))
    return np.concatenate(vectors, axis=1), np.array(lengths)


# --------------------------------------------------------------------------------------------
# fixtures
# --------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def walks(cmu_dir):
    out = {}
    for trial in ("35_01", "35_02"):
        path = cmu_dir / f"{trial}.bvh"
        if not path.is_file():
            pytest.fail(f"{path} missing from the CMU data folder")
        out[trial] = Bvh(path)
    return out


def test_reader_on_cmu_walks(walks):
    """The reader itself: structure as documented in the data README, rigid bones."""
    for trial, frames in (("35_01", 359), ("35_02", 407)):
        bvh = walks[trial]
        assert bvh.motion.shape == (frames, 96)
        assert sum(n.endswith("/end") for n in bvh.names) == 7
        assert len(bvh.names) == 31 + 7
        assert bvh.names[0] == "Hips" and bvh.frame_time == pytest.approx(1 / 120, rel=1e-3)
        P, lengths = bone_vectors(bvh)
        assert P.shape[0] == frames - 1
        # rigid motion: every bone vector keeps its offset's length in every frame
        got = np.linalg.norm(P.reshape(P.shape[0], -1, 3), axis=2)
        np.testing.assert_allclose(got, np.broadcast_to(lengths, got.shape), rtol=1e-12)
        # the motion moves: bones do rotate
        assert P.std(axis=0).max() > 0.5
    # the reference frame is a different, made-up pose
    ref, _ = bone_vectors(walks["35_01"], drop_reference=False)
    assert np.linalg.norm(ref[0] - ref[1]) > 1.0


def _mse(a, b):
    return gkpca.mean_squared_error(a, b)


def test_kpca_denoises_real_walk_better_than_pca(walks):
    train, _ = bone_vectors(walks["35_01"])
    test, _ = bone_vectors(walks["35_02"])
    assert train.shape[1] == test.shape[1]
    noise_std = NOISE_FRACTION * float(train.std(axis=0).mean())

    # model selection on the training trial only
    n_fit = int(0.75 * len(train))
    fit_part, held = train[:n_fit], train[n_fit:]
    held_noisy = held + np.random.default_rng(1).normal(scale=noise_std, size=held.shape)
    med = gkpca.median_distance(fit_part)
    kpca_scores = {}
    for k, f in itertools.product(KPCA_GRID["n_components"], KPCA_GRID["sigma_factor"]):
        est = gkpca.KernelPCADenoiser(n_components=k, sigma=f * med).fit(fit_part)
        kpca_scores[k, f] = _mse(held, est.denoise(held_noisy))
    pca_scores = {
        k: _mse(held, gkpca.PCADenoiser(n_components=k).fit(fit_part).denoise(held_noisy))
        for k in PCA_GRID
    }
    k_kpca, f_kpca = min(kpca_scores, key=kpca_scores.get)
    k_pca = min(pca_scores, key=pca_scores.get)

    # the test trial, once
    noisy = test + np.random.default_rng(2).normal(scale=noise_std, size=test.shape)
    sigma = f_kpca * gkpca.median_distance(train)
    kpca = gkpca.KernelPCADenoiser(n_components=k_kpca, sigma=sigma).fit(train)
    Z, info = kpca.denoise(noisy, return_info=True)
    pca = gkpca.PCADenoiser(n_components=k_pca).fit(train)
    err = {"noisy": _mse(test, noisy), "pca": _mse(test, pca.denoise(noisy)), "kpca": _mse(test, Z)}
    print(
        f"\nCMU 35_01 -> 35_02: {train.shape[0]} training poses, {test.shape[0]} test poses, "
        f"{train.shape[1]} values, noise std {noise_std:.4f}\n"
        f"  selected on 35_01 hold-out: KPCA k={k_kpca} sigma={f_kpca}*median={sigma:.4f} "
        f"(hold-out MSE {kpca_scores[k_kpca, f_kpca]:.4f}); PCA k={k_pca} "
        f"(hold-out MSE {pca_scores[k_pca]:.4f})\n"
        f"  test MSE: noisy {err['noisy']:.4f}  PCA {err['pca']:.4f}  KPCA {err['kpca']:.4f}  "
        f"(KPCA converged {info.n_converged}/{len(Z)}, mean iterations {info.n_iter.mean():.1f})"
    )
    assert info.n_flagged == 0
    assert err["pca"] < err["noisy"]
    assert err["kpca"] < err["noisy"]
    assert err["kpca"] < err["pca"]
