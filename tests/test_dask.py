"""gkpca on a Dask LocalCluster (two worker processes on this machine): batch de-noising with
``client=``, a worker killed mid-batch, and the exact distributed greedy selection and fit."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import numpy as np
import pytest

import gkpca
from gkpca import batch, distributed, mocap
from gkpca.mocap import procedural

dd = pytest.importorskip("distributed")
da = pytest.importorskip("dask.array")


def _cluster(**kw):
    return dd.LocalCluster(
        n_workers=2,
        processes=True,
        threads_per_worker=1,
        dashboard_address=None,
        worker_dashboard_address=None,
        silence_logs=50,
        **kw,
    )


@pytest.fixture(scope="module")
def client():
    with _cluster() as cluster, dd.Client(cluster) as c:
        yield c


@pytest.fixture(scope="module")
def corpus(tmp_path_factory):
    root = tmp_path_factory.mktemp("dcorpus")
    takes = root / "takes"
    for i in range(6):
        sub = takes / f"s{i % 2}"
        sub.mkdir(parents=True, exist_ok=True)
        procedural.generate(("walking", "boxing")[i % 2], n_frames=40 + 7 * i, seed=i).save(
            sub / f"t{i}.bvh"
        )
    model = root / "m.gkpca"
    gkpca.PCADenoiser(n_components=6).fit(procedural.walking(n_frames=150, seed=9).poses).save(
        model
    )
    return root, takes, model


def test_batch_on_the_cluster_writes_what_a_local_run_writes(client, corpus, tmp_path):
    root, takes, model = corpus
    local = gkpca.denoise_files(takes, model, tmp_path / "local", jobs=1)
    res = gkpca.denoise_files(takes, model, tmp_path / "dask", client=client)
    assert [f.status for f in res.files] == ["ok"] * len(local.files)
    for f, g in zip(local.files, res.files, strict=True):
        rel = Path(f.output).relative_to(tmp_path / "local")
        assert Path(g.output) == tmp_path / "dask" / rel
        assert Path(f.output).read_bytes() == Path(g.output).read_bytes()
    again = gkpca.denoise_files(takes, model, tmp_path / "dask", client=client)
    assert {f.status for f in again.files} == {"skipped"}


def test_failures_are_reported_per_file_on_the_cluster(client, corpus, tmp_path):
    root, takes, model = corpus
    bad = tmp_path / "bad.bvh"
    bad.write_text("not a bvh\n")
    good = next(takes.rglob("*.bvh"))
    res = gkpca.denoise_files([good, bad], model, tmp_path / "o", client=client)
    assert [f.status for f in res.files] == ["ok", "error"]
    assert res.files[1].error


def _slow_model(path):
    # KPCA over 1000 frames: each file takes a noticeable time (~0.5 s) on a worker.
    X = procedural.walking(n_frames=1000, seed=4).poses
    gkpca.KernelPCADenoiser(n_components=24, tol=1e-12).fit(X).save(path)


@pytest.mark.filterwarnings("ignore:Port")
def test_killed_worker_only_costs_its_tasks(tmp_path):
    takes = tmp_path / "takes"
    takes.mkdir()
    for i in range(6):
        procedural.walking(n_frames=400, seed=i).save(takes / f"w{i}.bvh")
    model = tmp_path / "k.gkpca"
    _slow_model(model)
    with _cluster() as cluster, dd.Client(cluster) as c:
        pids = c.run(os.getpid)
        victim = sorted(pids.values())[0]
        killed = []

        def on_result(r):
            if not killed:
                killed.append(victim)
                os.kill(victim, signal.SIGKILL)

        res = gkpca.denoise_files(takes, model, tmp_path / "out", client=c, on_result=on_result)
    assert killed
    assert len(res.files) == 6
    assert {f.status for f in res.files} <= {"ok", "skipped", "error"}
    journal = [
        json.loads(line) for line in (tmp_path / "out" / batch.JOURNAL).read_text().splitlines()
    ]
    per_output: dict[str, int] = {}
    for rec in journal:
        per_output[rec["output"]] = per_output.get(rec["output"], 0) + 1
    for f in res.files:
        if f.status == "error":
            continue  # reported
        out = str(Path(f.output).resolve())
        assert per_output.get(out) == 1, (f, per_output)
        assert mocap.load(f.output).n_frames == 400
    assert not list((tmp_path / "out").glob(".*.tmp*"))


def _data(n, d, seed):
    rng = np.random.default_rng(seed)
    # Quantised values: many exact ties, the hard case for pivot order.
    return np.round(rng.normal(size=(n, d)) * 2) / 2


@pytest.mark.parametrize("n,m,sigma", [(5000, 40, 2.0), (2100, 25, None)])
def test_distributed_selection_picks_exactly_what_greedy_select_picks(client, n, m, sigma):
    X = _data(n, 5, n)
    want = gkpca.greedy_select(X, sigma, n_basis=m)
    got = distributed.greedy_select_distributed(
        da.from_array(X, chunks=(777, 5)), sigma, n_basis=m, client=client
    )
    np.testing.assert_array_equal(got.indices, want.indices)
    assert got.sigma == want.sigma
    # Shards start at multiples of the engine's chunk: the curves are bitwise equal too.
    assert got.residual_mean.tobytes() == want.residual_mean.tobytes()
    assert got.residual_max.tobytes() == want.residual_max.tobytes()
    assert got.residuals.tobytes() == want.residuals.tobytes()
    assert got.stop == want.stop
    np.testing.assert_array_equal(got.x_basis, X[want.indices])


def test_distributed_selection_stops_by_the_same_rules(client):
    X = _data(3000, 3, 1)
    for kw in ({"tol_mean": 0.2, "fraction": 1.0}, {"tol": 0.5, "fraction": 1.0}, {}):
        want = gkpca.greedy_select(X, 1.5, **kw)
        got = distributed.greedy_select_distributed(
            da.from_array(X, chunks=1000), 1.5, client=client, n_shards=3, **kw
        )
        np.testing.assert_array_equal(got.indices, want.indices)
        assert got.stop == want.stop, kw


def test_fit_on_a_dask_array_equals_fit_in_memory(client):
    X = procedural.walking(n_frames=2500, seed=3).poses
    a = gkpca.GreedyKernelPCADenoiser(n_components=8, fraction=0.05, random_state=0).fit(X)
    b = gkpca.GreedyKernelPCADenoiser(n_components=8, fraction=0.05, random_state=0).fit(
        da.from_array(X, chunks=600)
    )
    np.testing.assert_array_equal(a.basis_indices_, b.basis_indices_)
    np.testing.assert_array_equal(a.alphas_, b.alphas_)
    assert a.sigma_ == b.sigma_
    noisy = X[:50] + np.random.default_rng(0).normal(0, 0.3, X[:50].shape)
    np.testing.assert_array_equal(a.denoise(noisy), b.denoise(noisy))


def test_fit_on_files_read_by_the_workers(client, tmp_path):
    paths = []
    for i in range(3):
        p = tmp_path / f"w{i}.bvh"
        procedural.walking(n_frames=900 + 100 * i, seed=i).save(p)
        paths.append(str(p))
    X = np.concatenate([mocap.load(p).poses for p in paths])
    a = gkpca.GreedyKernelPCADenoiser(n_components=6, n_basis=30, sigma=3.0).fit(X)
    b = gkpca.GreedyKernelPCADenoiser(n_components=6, n_basis=30, sigma=3.0).fit(paths)
    np.testing.assert_array_equal(a.basis_indices_, b.basis_indices_)
    np.testing.assert_array_equal(a.X_fit_, b.X_fit_)


def test_distributed_fit_rejects_what_it_cannot_do(client):
    X = da.from_array(_data(100, 2, 0), chunks=50)
    for kw in ({"window": 3}, {"basis": "nystrom"}, {"selection": "uniform"}):
        with pytest.raises(gkpca.InputError):
            gkpca.GreedyKernelPCADenoiser(**kw).fit(X)
