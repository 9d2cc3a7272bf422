"""Many fits on a dask client: one task per SBC replication or CV refit, same results."""

import threading
import time

import numpy as np
import pytest

from evertcal.calib import cluster, sbc
from evertcal.calib import crossval as cv
from evertcal.calib.model import Settings
from evertcal.datasets import load_default


@pytest.fixture(scope="module")
def threads_client():
    # workers in threads of this process: no sampling here, only the bookkeeping
    client = cluster.make_client(workers=2, processes=False)
    yield client
    cluster.close_client(client)


def _slow_square(i, delay):
    time.sleep(delay * (3 - i))  # the later items finish first
    return i * i, threading.current_thread().name


def _fails(i):
    if i == 1:
        raise RuntimeError("replication 1 broke")
    return i


def test_map_indexed_returns_results_in_item_order(threads_client):
    seen = []
    out = cluster.map_indexed(
        threads_client,
        _slow_square,
        [(i,) for i in range(4)],
        delay=0.05,
        progress=lambda i, res, done, total: seen.append((i, done, total)),
    )
    assert [r[0] for r in out] == [0, 1, 4, 9]
    assert sorted(i for i, _, _ in seen) == [0, 1, 2, 3]  # reported as each finished
    assert [d for _, d, _ in seen] == [1, 2, 3, 4] and {t for _, _, t in seen} == {4}


def test_map_indexed_raises_a_task_error(threads_client):
    with pytest.raises(RuntimeError, match="replication 1 broke"):
        cluster.map_indexed(threads_client, _fails, [(i,) for i in range(3)])


def test_run_tasks_gives_the_same_results_here_and_on_a_client(threads_client):
    here_seen, there_seen = [], []
    here = cluster.run_tasks(
        _slow_square, [(i, 0.0) for i in range(4)], progress=lambda *a: here_seen.append(a[2:])
    )
    there = cluster.run_tasks(
        _slow_square,
        [(i, 0.01) for i in range(4)],
        client=threads_client,
        progress=lambda *a: there_seen.append(a[2:]),
    )
    assert [r[0] for r in here] == [r[0] for r in there] == [0, 1, 4, 9]
    assert {r[1] for r in here} == {threading.current_thread().name}  # in this thread
    assert threading.current_thread().name not in {r[1] for r in there}
    assert here_seen == there_seen == [(1, 4), (2, 4), (3, 4), (4, 4)]


def test_run_tasks_raises_a_task_error_here():
    with pytest.raises(RuntimeError, match="replication 1 broke"):
        cluster.run_tasks(_fails, [(i,) for i in range(3)])


def test_connect_runs_in_process_unless_asked(monkeypatch):
    made = []
    monkeypatch.setattr(cluster, "make_client", lambda s=None, w=None: made.append((s, w)) or "c")
    monkeypatch.setattr(cluster, "close_client", lambda c: made.append(("closed", c)))
    for kw in ({}, {"workers": 1}):
        with cluster.connect(**kw) as c:
            assert c is None
    with cluster.connect(workers=2) as c:
        assert c == "c"
    with cluster.connect(scheduler="tcp://h:8786") as c:
        assert c == "c"
    mine = object()
    with cluster.connect(client=mine) as c:
        assert c is mine  # given, so left open
    assert made == [(None, 2), ("closed", "c"), ("tcp://h:8786", None), ("closed", "c")]
    with (
        pytest.raises(ValueError, match="workers must be an integer >= 1"),
        cluster.connect(workers=0),
    ):
        pass
    with pytest.raises(ValueError, match="not both"), cluster.connect("tcp://h:8786", client=mine):
        pass


def _fake_replicate(design, rep, seed, sampler):
    time.sleep(0.02 * (3 - rep))  # completion order is not replication order
    rng = np.random.default_rng([seed, rep])
    return {
        "rep": rep,
        "tries": 1,
        "ranks": {q.label: int(rng.integers(0, 100)) for q in design.quantities()},
        "divergences": 0,
        "min_ess_bulk": 300.0,
        "wall_s": 0.0,
    }


def test_sbc_on_a_client_matches_the_local_run(threads_client, monkeypatch):
    monkeypatch.setattr(sbc, "replicate", _fake_replicate)
    design = sbc.Design()
    lines = []
    local = sbc.run(design, 4, seed=5)
    remote = sbc.run(design, 4, seed=5, client=threads_client, progress=lambda *a: lines.append(a))
    assert remote["ranks"] == local["ranks"]
    assert [r["rep"] for r in remote["replications"]] == [0, 1, 2, 3]
    assert [done for done, _, _ in lines] == [1, 2, 3, 4]
    with pytest.raises(ValueError, match="not both"):
        sbc.run(design, 4, executor=object(), client=threads_client)


def _fake_refit(train, held, settings, seed, **kw):
    time.sleep(0.01 * (4 - seed))  # the last refits finish first
    specs = list(dict.fromkeys(held["specimen"].values.astype(str).tolist()))
    return [
        {
            "specimen": s,
            "material": "LDPE",
            "construction": "everted",
            "collapse_law": settings.collapse_law,
            "n_tip": 1,
            "n_brackets": 1,
            "elpd": seed + 0.001 * j + (settings.collapse_law == "load"),
            "elpd_tip": 0.0,
            "elpd_collapse": 0.0,
        }
        for j, s in enumerate(specs)
    ]


def test_compare_cv_on_a_client_matches_the_local_run(threads_client, monkeypatch):
    monkeypatch.setattr(cv, "_refit_scores", _fake_refit)
    settings = {"load": Settings("load"), "displacement": Settings("displacement")}
    data = load_default()
    local = cv.compare_cv(settings, data, cv="kfold:3", seed=1)
    lines = []
    remote = cv.compare_cv(
        settings, data, cv="kfold:3", seed=1, client=threads_client, progress=lines.append
    )
    assert remote["pointwise"] == local["pointwise"]
    assert remote["total"] == local["total"]
    # fold k refits with seed + k wherever it runs
    assert {r["fold"] + 1 for r in remote["pointwise"]} == {
        int(r["elpd"]["displacement"]) for r in remote["pointwise"]
    }
    assert len(lines) == 6 and lines[-1].endswith("(6/6 refits done)")


# --- real fits on a local cluster of worker processes ------------------------------------------


@pytest.fixture(scope="module")
def process_client():
    # two spawned single-threaded worker processes, as `--workers 2` makes them
    client = cluster.make_client(workers=2)
    yield client
    cluster.close_client(client)


SHORT = sbc.Sampler(draws=100, tune=150, chains=2)

# What holds everywhere: the tasks get the same inputs and seeds as the local loop, so the
# simulated data and folds are identical, and a run on the cluster is reproducible. Bit-equal
# draws between this process and the workers held on a warm machine, but not with empty
# compiler caches (measured: every repeat equal within each mode, the two modes apart by up to
# 0.5 in a specimen's log score at 2 x 100 draws, i.e. two MCMC runs of the same posterior).
# So local and cluster results are compared to Monte Carlo error there.
ELPD_ATOL = 1.5  # log score per specimen; 3x the largest difference measured between modes


@pytest.mark.slow
def test_sbc_replications_on_worker_processes_equal_the_local_run(process_client):
    design = sbc.Design.default("load")
    local = sbc.run(design, 2, seed=3, sampler=SHORT)
    remote = sbc.run(design, 2, seed=3, sampler=SHORT, client=process_client)
    again = sbc.run(design, 2, seed=3, sampler=SHORT, client=process_client)
    for a, b, c in zip(
        local["replications"], remote["replications"], again["replications"], strict=True
    ):
        # the same simulated dataset (drawn from the replication's own seed) in both places
        for key in ("rep", "truth", "n_rows"):
            assert a[key] == b[key], key
        # and the cluster reproduces itself
        for key in ("truth", "ranks", "ess_bulk", "divergences", "n_rows"):
            assert b[key] == c[key], key
    assert again["ranks"] == remote["ranks"]


@pytest.mark.slow
def test_cv_refits_on_worker_processes_equal_the_local_run(process_client):
    ds = load_default()
    keep = (ds["scene"].values.astype(str) == "load_sweep") & (
        ds["material"].values.astype(str) == "LDPE"
    )
    small = ds.isel(obs=np.flatnonzero(keep))  # 6 sweeps: everted and straight
    settings = {"load": Settings("load"), "displacement": Settings("displacement")}
    kw = {"cv": "kfold:2", "draws": 100, "tune": 150, "chains": 2, "seed": 1}
    local = cv.compare_cv(settings, small, **kw)
    remote = cv.compare_cv(settings, small, client=process_client, **kw)
    again = cv.compare_cv(settings, small, client=process_client, **kw)
    assert remote["folds"] == local["folds"] == again["folds"]
    assert (
        [p["specimen"] for p in remote["pointwise"]]
        == [p["specimen"] for p in local["pointwise"]]
        == [p["specimen"] for p in again["pointwise"]]
    )
    # a repeat on the cluster, and the local run, agree to Monte Carlo error: a fresh
    # machine's first fits compile their kernels and later ones load them from the cache,
    # and a fresh-clone CI run saw two repeats differ by 0.16 in one specimen's log score
    for a, b, c in zip(local["pointwise"], remote["pointwise"], again["pointwise"], strict=True):
        for law in settings:
            assert abs(a["elpd"][law] - b["elpd"][law]) < ELPD_ATOL, (a["specimen"], law)
            assert abs(c["elpd"][law] - b["elpd"][law]) < ELPD_ATOL, (c["specimen"], law)
