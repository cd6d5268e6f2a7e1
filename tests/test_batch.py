"""Batch de-noising of files, folders and patterns (``gkpca.denoise_files``, ``gkpca denoise
IN... -o DIR``): structure kept, inputs never overwritten, done files skipped, bad files
reported, parallel runs identical to serial ones."""

from __future__ import annotations

import csv
import os
import shutil
import subprocess
import sys
import types
from pathlib import Path

import numpy as np
import pytest

import gkpca
from cli_helpers import run
from gkpca import batch, mocap
from gkpca.mocap import procedural

CMU = Path(os.environ.get("GKPCA_DATA", "../shared/data")) / "cmu"


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    """takes/{day1,day2/sub}/*.bvh (procedural walks and boxing) and a PCA model."""
    root = tmp_path_factory.mktemp("corpus")
    takes = root / "takes"
    specs = [
        ("day1/walk0.bvh", "walking", 0, 50),
        ("day1/walk1.bvh", "walking", 1, 40),
        ("day2/box0.bvh", "boxing", 2, 30),
        ("day2/sub/walk3.bvh", "walking", 3, 35),
    ]
    for rel, kind, seed, n in specs:
        (takes / rel).parent.mkdir(parents=True, exist_ok=True)
        procedural.generate(kind, n_frames=n, seed=seed).save(takes / rel)
    model = root / "model.gkpca"
    train = np.concatenate(
        [procedural.generate(k, n_frames=120, seed=9).poses for k in ("walking", "boxing")]
    )
    gkpca.PCADenoiser(n_components=6).fit(train).save(model)
    return root, takes, model, [s[0] for s in specs]


def _summary(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def test_folder_keeps_structure_and_matches_single_file_denoising(corpus, tmp_path):
    root, takes, model, rels = corpus
    out = tmp_path / "clean"
    res = gkpca.denoise_files(takes, model, out, jobs=1)
    assert [f.status for f in res.files] == ["ok"] * len(rels)
    est = gkpca.load(model)
    for rel in rels:
        got = mocap.load(out / rel)
        src = mocap.load(takes / rel)
        # Oracle: the model's de-noising of the input's poses, rebuilt on its skeleton.
        want = src.with_poses(est.denoise(src.poses))
        np.testing.assert_allclose(got.poses, want.poses, atol=1e-4)
        assert got.n_frames == src.n_frames
    rows = _summary(out / "summary.csv")
    assert [r["status"] for r in rows] == ["ok"] * len(rels)
    assert [int(r["frames"]) for r in rows] == [mocap.load(takes / r).n_frames for r in rels]
    assert all(r["noise_std"] == "" and r["n_fallback"] == "" for r in rows)  # PCA reports none
    assert set(rows[0]) == set(batch.SUMMARY_COLUMNS)


def test_a_killed_writers_temporary_file_is_removed(corpus, tmp_path):
    """A worker killed while writing (SIGKILL cannot be caught) leaves save_atomic's temporary
    file; the batch, once every writer has finished, removes those of the outputs it wrote,
    and nothing else."""
    root, takes, model, rels = corpus
    out = tmp_path / "clean"
    target = out / rels[0]
    target.parent.mkdir(parents=True)
    stale = target.parent / f".{target.name}.x1y2z3_q.tmp{target.suffix}"
    stale.write_text("partial")
    keep = [target.parent / f".{target.name}.notes.tmp{target.suffix}", target.parent / "a.tmp"]
    for k in keep:
        k.write_text("the user's")
    res = gkpca.denoise_files(takes, model, out, jobs=1)
    assert [f.status for f in res.files] == ["ok"] * len(rels)
    assert not stale.exists()
    assert all(k.read_text() == "the user's" for k in keep)
    assert mocap.load(target).n_frames == mocap.load(takes / rels[0]).n_frames


def test_rerun_skips_done_files_unless_forced_or_changed(corpus, tmp_path):
    root, takes, model, rels = corpus
    work = tmp_path / "takes"
    shutil.copytree(takes, work)
    out = tmp_path / "clean"
    gkpca.denoise_files(work, model, out, jobs=1)
    mtimes = {r: (out / r).stat().st_mtime_ns for r in rels}
    again = gkpca.denoise_files(work, model, out, jobs=1)
    assert [f.status for f in again.files] == ["skipped"] * len(rels)
    assert [f.frames for f in again.files] == [mocap.load(work / r).n_frames for r in rels]
    assert {r: (out / r).stat().st_mtime_ns for r in rels} == mtimes
    # A changed input, or a missing output, is redone; the others stay skipped.
    procedural.walking(n_frames=44, seed=7).save(work / rels[0])
    (out / rels[1]).unlink()
    third = gkpca.denoise_files(work, model, out, jobs=1)
    assert [f.status for f in third.files] == ["ok", "ok", "skipped", "skipped"]
    assert mocap.load(out / rels[0]).n_frames == 44
    forced = gkpca.denoise_files(work, model, out, jobs=1, force=True)
    assert [f.status for f in forced.files] == ["ok"] * len(rels)
    # Another model is another job.
    other = tmp_path / "other.gkpca"
    gkpca.PCADenoiser(n_components=3).fit(procedural.walking(n_frames=80).poses).save(other)
    assert {f.status for f in gkpca.denoise_files(work, other, out, jobs=1).files} == {"ok"}


def test_bad_file_is_reported_and_the_rest_written(corpus, tmp_path, capsys):
    root, takes, model, rels = corpus
    work = tmp_path / "takes"
    shutil.copytree(takes, work)
    (work / "day1" / "broken.bvh").write_text("HIERARCHY\nROOT Hips\n{\n")
    out = tmp_path / "clean"
    code, _, err = run(capsys, "denoise", work, "-m", model, "-o", out, "--jobs", "1")
    assert code == 1
    assert "broken.bvh" in err and "gkpca: error:" in err
    rows = {r["input"]: r for r in _summary(out / "summary.csv")}
    assert rows[str(work / "day1" / "broken.bvh")]["status"] == "error"
    assert rows[str(work / "day1" / "broken.bvh")]["error"]
    assert sum(r["status"] == "ok" for r in rows.values()) == len(rels)
    assert not (out / "day1" / "broken.bvh").exists()
    assert not list(out.rglob(".*.tmp*"))  # no temporary file left behind


def test_inputs_are_never_overwritten(corpus, tmp_path):
    root, takes, model, rels = corpus
    work = tmp_path / "takes"
    shutil.copytree(takes, work)
    before = {r: (work / r).read_bytes() for r in rels}
    res = gkpca.denoise_files(work, model, work, jobs=1)
    assert [f.status for f in res.files] == ["error"] * len(rels)
    assert all("overwrite" in f.error for f in res.files)
    assert {r: (work / r).read_bytes() for r in rels} == before


def test_pattern_and_output_folder_inside_the_input_folder(corpus, tmp_path, capsys):
    root, takes, model, rels = corpus
    work = tmp_path / "takes"
    shutil.copytree(takes, work)
    out = work / "clean"
    code, _, err = run(
        capsys, "-q", "denoise", str(work / "**" / "walk*.bvh"), "-m", model, "-o", out
    )
    assert code == 0, err
    walks = sorted(r for r in rels if "walk" in Path(r).name)
    assert sorted(str(p.relative_to(out)) for p in out.rglob("*.bvh")) == walks
    # The second run does not pick up its own outputs under takes/clean as inputs.
    res = gkpca.denoise_files([str(work / "**" / "*.bvh")], model, out, jobs=1)
    assert len(res.files) == len(rels)


def test_parallel_run_writes_the_same_files_as_serial(corpus, tmp_path):
    root, takes, model, rels = corpus
    a = gkpca.denoise_files(takes, model, tmp_path / "a", jobs=1)
    b = gkpca.denoise_files(takes, model, tmp_path / "b", jobs=2)
    assert [f.status for f in b.files] == ["ok"] * len(rels)
    assert [f.input for f in a.files] == [f.input for f in b.files]
    for rel in rels:
        assert (tmp_path / "a" / rel).read_bytes() == (tmp_path / "b" / rel).read_bytes()


def test_progress_bar_counts_files_and_frames(corpus, tmp_path):
    import io

    root, takes, model, rels = corpus

    class Tty(io.StringIO):
        def isatty(self):
            return True

    s = Tty()
    gkpca.denoise_files(takes, model, tmp_path / "c", jobs=1, progress=True, stream=s)
    text = s.getvalue()
    frames = sum(mocap.load(takes / r).n_frames for r in rels)
    assert f"{len(rels)}/{len(rels)} files, {frames} frames" in text
    assert "ETA" in text


def test_single_file_form_still_writes_one_bvh(corpus, tmp_path, capsys):
    root, takes, model, rels = corpus
    out = tmp_path / "one.bvh"
    code, _, err = run(capsys, "denoise", takes / rels[0], "-m", model, "-o", out)
    assert code == 0, err
    assert mocap.load(out).n_frames == mocap.load(takes / rels[0]).n_frames
    assert not (tmp_path / "summary.csv").exists()


def test_amc_inputs_with_their_asf(tmp_path):
    amc = CMU / "35_01.amc"
    if not amc.is_file():
        if os.environ.get("GKPCA_REQUIRE_DATA"):
            pytest.fail(f"{amc} missing")
        pytest.skip("CMU data absent")
    work = tmp_path / "in"
    work.mkdir()
    for name in ("35_01.amc", "35.asf", "35_01.bvh"):
        shutil.copy(CMU / name, work / name)
    motion = mocap.load(work / "35_01.amc")
    model = tmp_path / "m.gkpca"
    gkpca.PCADenoiser(n_components=8).fit(motion.poses[:200]).save(model)
    res = gkpca.denoise_files(work, model, tmp_path / "out", jobs=1)
    by_input = {Path(f.input).name: f for f in res.files}
    # 35_01.bvh takes the name 35_01.bvh; the AMC's output is 35_01.amc.bvh.
    assert by_input["35_01.amc"].status == "ok", by_input["35_01.amc"].error
    assert Path(by_input["35_01.amc"].output).name == "35_01.amc.bvh"
    assert Path(by_input["35_01.bvh"].output).name == "35_01.bvh"
    assert mocap.load(tmp_path / "out" / "35_01.amc.bvh").n_frames == motion.n_frames


def test_info_values_read_optional_diagnostics():
    est = types.SimpleNamespace(
        denoise_info_=types.SimpleNamespace(noise_std=np.array([0.1, 0.3]), n_fallback=4)
    )
    assert batch._info_values(est) == (pytest.approx(0.2), 4, None)
    assert batch._info_values(types.SimpleNamespace()) == (None, None, None)


def test_missing_inputs_and_bad_model_fail_clearly(corpus, tmp_path, capsys):
    root, takes, model, rels = corpus
    code, _, err = run(capsys, "denoise", tmp_path / "nope", "-m", model, "-o", tmp_path / "o")
    assert code == 1 and "no such file or folder" in err
    code, _, err = run(
        capsys, "denoise", str(tmp_path / "*.bvh"), "-m", model, "-o", tmp_path / "o"
    )
    assert code == 1 and "matches no" in err
    bad = tmp_path / "bad.gkpca"
    bad.write_bytes(b"nonsense")
    code, _, err = run(capsys, "denoise", takes, "-m", bad, "-o", tmp_path / "o")
    assert code == 1 and "gkpca: error:" in err


def test_everything_but_dask_works_without_dask(corpus, tmp_path):
    root, takes, model, rels = corpus
    code = f"""
import sys
sys.modules["dask"] = None
sys.modules["distributed"] = None
import gkpca
from gkpca import cli
r = gkpca.denoise_files({str(takes)!r}, {str(model)!r}, {str(tmp_path / "o")!r}, jobs=1)
assert [f.status for f in r.files] == ["ok"] * {len(rels)}, r.files
rc = cli.main(["denoise", {str(takes)!r}, "-m", {str(model)!r}, "-o", {str(tmp_path / "p")!r},
               "--scheduler", "tcp://127.0.0.1:1"])
assert rc == 1
try:
    gkpca.GreedyKernelPCADenoiser().fit([{str(takes / rels[0])!r}])
except ImportError as exc:
    assert "gkpca[dask]" in str(exc)
else:
    raise AssertionError("a list of files needs Dask")
"""
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "gkpca[dask]" in p.stderr
