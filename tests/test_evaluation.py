"""gkpca evaluate: the protocol on procedural motion (structure, and properties that can fail)."""

from __future__ import annotations

import csv
from dataclasses import replace

import numpy as np
import pytest

from gkpca import evaluation
from gkpca.cli import main
from gkpca.evaluation import methods, report
from gkpca.mocap import procedural

CFG = replace(evaluation.QUICK, procedural_frames=200)


@pytest.fixture(scope="module")
def ev(tmp_path_factory: pytest.TempPathFactory) -> evaluation.Evaluation:
    return evaluation.run(tmp_path_factory.mktemp("evaluate"), None, CFG, progress=False)


def test_writes_markdown_csv_and_png(ev: evaluation.Evaluation) -> None:
    assert ev.files["png"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with ev.files["csv"].open() as f:
        table = list(csv.DictReader(f))
    assert len(table) == len(ev.rows)
    assert set(table[0]) == set(report.CSV_COLUMNS)
    md = ev.files["md"].read_text()
    assert "## Targets per cell (new default)" in md
    for case in {r["case"] for r in ev.rows}:
        assert f"## {case}" in md


def test_every_cell_has_the_input_filters_and_seed_models(ev: evaluation.Evaluation) -> None:
    cases = {r["case"] for r in ev.rows}
    assert len(cases) == 2
    need = {"noisy", "PCA", "KPCA", "GKPCA (30%)", *methods.FILTERS}
    for case in cases:
        for level in CFG.levels:
            got = {r["method"] for r in ev.rows if r["case"] == case and r["level"] == level}
            assert need <= got, (case, level, need - got)
    assert len(ev.cells) == len(cases) * len(CFG.levels)


def test_noisy_row_matches_an_independent_numpy_computation(ev: evaluation.Evaluation) -> None:
    n, s = CFG.procedural_frames, CFG.seed
    for kind in ("walking", "boxing"):
        train = procedural.generate(kind, n_frames=n, seed=s).poses
        clean = procedural.generate(kind, n_frames=n, seed=s + 1).poses
        sd = train.std(axis=0).mean()
        for r in ev.rows:
            if r["method"] != "noisy" or r["motion"] != f"procedural {kind}":
                continue
            e = np.random.default_rng(r["seed"]).normal(0.0, r["level"] * sd, clean.shape)
            assert r["noise_std"] == pytest.approx(r["level"] * sd, rel=1e-12)
            assert r["mse"] == pytest.approx(np.mean(np.sum(e**2, axis=1)), rel=1e-10)
            bones = np.linalg.norm(clean.reshape(n, -1, 3), axis=2)
            noisy_b = np.linalg.norm((clean + e).reshape(n, -1, 3), axis=2)
            assert r["bone_error"] == pytest.approx(np.abs(noisy_b - bones).mean())


def test_test_tuned_filters_are_the_best_of_their_grid(ev: evaluation.Evaluation) -> None:
    by = {(r["case"], r["level"], r["method"]): r for r in ev.rows}
    assert ev.grids
    for (case, level, method), pts in ev.grids.items():
        assert by[(case, level, method)]["mse"] == pytest.approx(min(e for _, e in pts))
    for case, level, method in by:
        if method == "Butterworth (Winter)":  # Winter's cutoff is on the tuned grid
            tuned = by[(case, level, "Butterworth (test-tuned)")]["mse"]
            assert tuned <= by[(case, level, method)]["mse"] * (1 + 1e-12)


def test_target_statuses_follow_the_numbers(ev: evaluation.Evaluation) -> None:
    by = {(r["case"], r["level"], r["method"]): r for r in ev.rows}
    for t in ev.cells:
        d = by.get((t["case"], t["level"], methods.DEFAULT))
        if d is None:
            assert t["never_worse"] == t["beats_filter"] == "n/a"
            continue
        noisy = by[(t["case"], t["level"], "noisy")]["mse"]
        best = min(by[(t["case"], t["level"], m)]["mse"] for m in methods.TUNED_FILTERS)
        bound = 0.8 if t["level"] >= 0.1 else 1.0
        assert t["never_worse"] == ("ok" if d["mse"] <= noisy else "MISS")
        assert t["beats_filter"] == ("ok" if d["mse"] <= bound * best else "MISS")
        if t["level"] == 0.5:
            ok = d["accel_error"] <= 2 * d["clean_accel"]
            assert t["jitter"] == ("ok" if ok else "MISS")


def test_joint_error_matches_forward_kinematics() -> None:
    a = procedural.walking(n_frames=40, seed=3)
    b = procedural.walking(n_frames=40, seed=4)

    def local(m: object) -> np.ndarray:  # root-relative joints in the root's axes
        R = m.rotations[:, 0]  # type: ignore[attr-defined]
        P = m.positions - m.root_positions[:, None]  # type: ignore[attr-defined]
        return np.einsum("fji,fnj->fni", R, P)

    want = np.linalg.norm(local(a) - local(b), axis=2)[:, 1:].mean()
    got = report.measure(a.poses, b.poses, a, a.fps)
    assert got["mpjpe"] == pytest.approx(want, rel=1e-9)
    assert got["mpjpe_mm"] == pytest.approx(a.unit_mm * want, rel=1e-9)


def test_cli_rejects_a_missing_data_folder(
    tmp_path: object, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(["evaluate", "--data", "/nonexistent/data", "--out", str(tmp_path)]) == 1
    assert "/nonexistent/data" in capsys.readouterr().err


def test_filter_target_is_tighter_from_a_tenth_of_the_sd() -> None:
    def cell(level: float, default: float) -> list[dict[str, object]]:
        base = {"case": "c", "level": level, "accel_error": 3.0, "clean_accel": 1.0}
        rows = [{**base, "method": "noisy", "mse": 2.0}]
        rows += [{**base, "method": m, "mse": 1.0 + i} for i, m in enumerate(methods.TUNED_FILTERS)]
        return rows + [{**base, "method": methods.DEFAULT, "mse": default}]

    got = {
        (t["level"], t["vs_filter"]): (t["never_worse"], t["beats_filter"], t["jitter"])
        for t in report.targets(cell(0.05, 0.9) + cell(0.5, 0.9) + cell(1.0, 0.7))
    }
    assert got == {
        (0.05, 0.9): ("ok", "ok", ""),
        (0.5, 0.9): ("ok", "MISS", "MISS"),
        (1.0, 0.7): ("ok", "ok", ""),
    }


def test_skeleton_noise_keeps_bone_lengths_and_leaves_noise() -> None:
    """The "skeleton" noise model: the noisy poses are those of a rigid skeleton (every bone
    keeps its clean length in every frame), their noise is smaller than the pose-space noise
    it came from, and not zero."""
    from gkpca.evaluation.protocol import noisy, procedural_cases, with_noise_models

    cfg = replace(CFG, noise_models=("pose", "skeleton"))
    cases = with_noise_models(procedural_cases(cfg), cfg)
    assert [c.noise for c in cases] == ["pose", "pose", "skeleton", "skeleton"]
    pose, skel = cases[0], cases[2]
    Xp, std, _ = noisy(pose, 0, 1, cfg)
    Xs, _, _ = noisy(skel, 0, 1, cfg)  # the same seed as the pose case's
    n, d = Xs.shape

    def lengths(A):
        return np.linalg.norm(A.reshape(n, d // 3, 3), axis=2)

    np.testing.assert_allclose(lengths(Xs), lengths(skel.test), rtol=1e-7, atol=1e-9)
    assert not np.allclose(lengths(Xp), lengths(pose.test), rtol=1e-3)
    e_pose = np.mean((Xp - pose.test) ** 2)
    e_skel = np.mean((Xs - skel.test) ** 2)
    assert 0.2 * e_pose < e_skel < 0.9 * e_pose
    with pytest.raises(Exception, match="noise_models"):
        replace(CFG, noise_models=("radial",))
