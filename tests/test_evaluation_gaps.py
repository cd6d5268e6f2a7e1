"""gkpca evaluate --section gaps: the gap-filling baselines and the section's tables."""

from __future__ import annotations

import csv
from dataclasses import replace

import numpy as np
import pytest

from gkpca import noise
from gkpca.cli import main
from gkpca.evaluation import gaps
from gkpca.evaluation.fill import fill_linear, fill_pca, fill_spline

CFG = replace(
    gaps.GAP_QUICK,
    gap_cells=((5, False, 2), (30, True, 1)),
    base=replace(gaps.GAP_QUICK.base, procedural_frames=200),
)


@pytest.fixture(scope="module")
def res(tmp_path_factory: pytest.TempPathFactory) -> dict:
    return gaps.run_gaps(tmp_path_factory.mktemp("gaps"), None, CFG, progress=False)


def test_linear_fill_matches_numpy_interp_and_keeps_observed_values():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(80, 6))
    Xg, mask = noise.add_gaps(X, 4, length=(3, 12), seed=1, edges=0.5)
    Z = fill_linear(Xg)
    assert np.array_equal(Z[~mask], X[~mask])
    t = np.arange(80.0)
    for c in range(6):
        ok = ~mask[:, c]
        assert np.allclose(Z[:, c], np.interp(t, t[ok], X[ok, c]))


def test_spline_fill_is_exact_on_a_cubic_and_pca_fill_on_a_low_rank_take():
    t = np.linspace(-1, 1, 120)
    cubic = np.c_[t**3 - t, 2 * t**2, t]
    Xg, mask = noise.add_gaps(cubic, 1, length=20, seed=0, edges=0.0)
    assert np.allclose(fill_spline(Xg), cubic, atol=1e-9)
    # three columns driven by two sources: the missing one follows from the others
    s = np.c_[np.sin(3 * t), np.cos(5 * t)]
    X = np.c_[s, s @ [[1.0], [2.0]], s @ [[0.5, 1.0, -1.0], [1.0, 0.0, 2.0]]]
    Xg, mask = noise.add_gaps(X, 2, length=30, joints=[0], seed=2, edges=0.0)
    err_pca = np.abs(fill_pca(Xg) - X)[mask].max()
    err_lin = np.abs(fill_linear(Xg) - X)[mask].max()
    assert err_pca < 1e-3 < err_lin


def test_every_cell_has_every_row_and_interpolation_keeps_the_observed_values(res):
    rows = res["rows"]
    cells = {(r["case"], r["cell"]) for r in rows}
    assert len(cells) == 2 * (len(CFG.gap_cells) + len(CFG.spike_swaps))
    for case, cell in cells:
        got = {r["method"] for r in rows if r["case"] == case and r["cell"] == cell}
        want = gaps.GAP_METHODS if cell.startswith("gaps") else gaps.SPIKE_METHODS
        assert got == set(want)
    for r in rows:
        if r["method"] in ("linear interpolation", gaps.SPLINE) and not r["error"]:
            assert r["observed_change_rms"] == 0.0
            assert r["filled_rmse"] > 0


def test_targets_are_the_ratio_of_the_rows_they_name(res):
    by = {(r["case"], r["cell"], r["method"]): r for r in res["rows"]}
    for t in res["cells"]:
        if t["section"] == "gaps":
            ref = by[(t["case"], t["cell"], gaps.SPLINE)]["filled_rmse"]
            assert t["reference"] == ref
            g = by[(t["case"], t["cell"], gaps.GK_FILL)]
            if g["error"]:
                assert t["status"] == "n/a"
            else:
                assert t["gkpca_ratio"] == pytest.approx(g["filled_rmse"] / ref)
                assert t["status"] == ("met" if t["gkpca_ratio"] <= t["bound"] else "MISSED")
        else:
            ref = by[(t["case"], t["cell"], "Butterworth (test-tuned)")]["mse"]
            md = by[(t["case"], t["cell"], "MotionDenoiser")]["mse"]
            assert t["default_ratio"] == pytest.approx(md / ref)


def test_writes_gaps_md_and_csv(res):
    with res["files"]["csv"].open() as f:
        table = list(csv.DictReader(f))
    assert len(table) == len(res["rows"]) and set(table[0]) == set(gaps.CSV_COLUMNS)
    md = res["files"]["md"].read_text()
    assert "## Targets" in md and "x86_64" in md and "load average" in md
    for case in {r["case"] for r in res["rows"]}:
        assert f"## {case}" in md


def test_cli_section_gaps_leaves_the_main_section_alone(tmp_path, capsys, monkeypatch):
    seen = {}

    def fake(out, data, config, **kw):
        seen["config"] = config
        return {"files": {"md": tmp_path / "gaps.md"}}

    monkeypatch.setattr(gaps, "run_gaps", fake)
    assert main(["evaluate", "--section", "gaps", "--quick", "--out", str(tmp_path)]) == 0
    assert seen["config"].gap_cells == gaps.GAP_QUICK.gap_cells
    assert not (tmp_path / "results.md").exists()
