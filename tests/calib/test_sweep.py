"""Design sweeps on dask: grid YAML, reduction over draws, Zarr store, resume, client.

The ``sweep`` command is tested in tests/cli/test_sweep_cli.py; the dask ``client`` and the
in-memory ``sweep_reference`` are fixtures of tests/conftest.py.
"""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
import xarray as xr
import zarr

from evertcal.calib import predict, sweep_store
from evertcal.calib import sweep as sw
from evertcal.testing import hand_run

G = 9.80665  # standard gravity, m/s^2 (a mass given as a load is its weight)
MATERIALS = ["ldpe", "nylon"]


def make_run(collapse_law="load", n_chain=2, n_draw=60, seed=1):
    """The shared hand-made run, without calibration data, under lower-case labels."""
    return hand_run(
        collapse_law, chains=n_chain, draws=n_draw, seed=seed, materials=MATERIALS, data=False
    )


CONSTRUCTIONS = ["everted", "straight"]


# Collapse load pi p R^3 / L at L = 0.3 m, p = 10.34 kPa, R = 12.7 mm: 0.221 N. Loads run past
# it so the grid holds conditions with the hinge in some draws and in all of them.
GRID = {
    "material": "ldpe",
    "construction": "everted",
    "load": {"start": 0.0, "stop": 0.3, "num": 13, "unit": "N"},
    "length": ["0.25 m", "0.3 m", "0.35 m"],
    "pressure": "10.34 kPa",
    "radius": "12.7 mm",
    "thickness": "0.0508 mm",
}


def read(path) -> xr.Dataset:
    with xr.open_zarr(path, consolidated=False) as ds:
        return ds.load()


# --------------------------------------------------------------------------- grid


def test_grid_values_in_si_and_dims_in_file_order():
    spec = {
        "material": "nylon",
        "construction": "straight",
        "pressure": {"start": 5, "stop": 20, "num": 4, "unit": "kPa", "spacing": "log"},
        "load": ["15.8 g", "0.2 N"],
        "length": "35.7 cm",
        "radius": "12.7 mm",
        "thickness": {"start": 40, "stop": 60, "num": 3, "unit": "um"},
    }
    grid = sw.parse_grid(spec)
    assert grid.dims == ("pressure", "load", "thickness")
    assert grid.shape == (4, 2, 3)
    assert grid.size == 24
    np.testing.assert_allclose(grid.conditions["pressure"].values, np.geomspace(5e3, 20e3, 4))
    np.testing.assert_allclose(grid.conditions["load"].values, [0.0158 * G, 0.2])
    np.testing.assert_allclose(grid.conditions["thickness"].values, [40e-6, 50e-6, 60e-6])
    assert grid.fixed() == pytest.approx({"length": 0.357, "radius": 0.0127})
    assert grid.conditions["length"].unit == "m"
    assert not grid.conditions["radius"].varying


def test_load_grid_reads_yaml(tmp_path):
    path = tmp_path / "grid.yaml"
    path.write_text(
        "material: ldpe\nconstruction: everted\n"
        "load: {start: 0, stop: 0.2, num: 5, unit: N}\n"
        "length: [0.3 m, 0.4 m]\npressure: 10.34 kPa\nradius: 12.7 mm\nthickness: 0.0508 mm\n"
    )
    grid, text = sw.load_grid(path)
    assert text == path.read_text()
    assert grid.dims == ("load", "length")
    np.testing.assert_allclose(grid.conditions["load"].values, np.linspace(0, 0.2, 5))
    assert grid.fixed()["pressure"] == pytest.approx(10340.0)


def test_load_grid_errors(tmp_path):
    with pytest.raises(sw.GridError, match="no such grid file"):
        sw.load_grid(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("load: [1 N\n")
    with pytest.raises(sw.GridError, match="not valid YAML"):
        sw.load_grid(bad)


def _with(**changes):
    spec = dict(GRID)
    for key, value in changes.items():
        if value is None:
            spec.pop(key)
        else:
            spec[key] = value
    return spec


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        (_with(radius=None), "missing key 'radius'"),
        (_with(material=None), "missing key 'material'"),
        ({**GRID, "temperature": "20 degC"}, "unknown key 'temperature'"),
        (_with(material=3), "material must be a non-empty string, got 3"),
        (_with(radius="12.7"), r"radius: '12.7' has no unit"),
        (_with(radius=0.0127), r"radius: '0.0127' has no unit"),
        (_with(pressure="10 mm"), r"pressure: '10 mm' is not a pressure"),
        (_with(thickness="thin"), r"thickness: cannot read 'thin'"),
        (_with(length=True), "length: expected a quantity with a unit"),
        (_with(length=["0.3 m", "0.4"]), r"length\[1\]: '0.4' has no unit"),
        (_with(length=[]), "length: the list of values is empty"),
        (_with(load={"start": 0, "stop": 1, "unit": "N"}), "load: a range needs 'num'"),
        (_with(load={"start": 0, "stop": 1, "num": 2.5, "unit": "N"}), r"load.num .* got 2.5"),
        (_with(load={"start": 0, "stop": 1, "num": 1, "unit": "N"}), "load.num .*>= 2, got 1"),
        (_with(load={"start": "0 N", "stop": 1, "num": 3, "unit": "N"}), "load.start must be"),
        (_with(load={"start": 0, "stop": 1, "num": 3, "unit": 5}), "load.unit must be a unit"),
        (_with(load={"start": 0, "stop": 1, "num": 3, "unit": "kPa"}), "load.start: .* force"),
        (
            _with(load={"start": 0, "stop": 1, "num": 3, "unit": "N", "step": 1}),
            "load: unknown key 'step'",
        ),
        (
            _with(load={"start": 0, "stop": 1, "num": 3, "unit": "N", "spacing": "cubic"}),
            "load.spacing must be 'linear' or 'log', got 'cubic'",
        ),
        (
            _with(load={"start": 0, "stop": 1, "num": 3, "unit": "N", "spacing": "log"}),
            "load: log spacing needs start > 0 .* start=0.0",
        ),
        (_with(load="-0.1 N"), r"load must be >= 0 N, got -0.1"),
        (_with(radius=["1 mm", "0 mm"]), r"radius must be > 0 m, got 0.0"),
        (
            _with(length={"start": -1, "stop": 1, "num": 3, "unit": "m"}),
            r"length must be > 0 m, got -1.0",
        ),
        (_with(load="inf N"), "load must be finite"),
        (_with(load=["0.1 N"], length="0.3 m"), None),  # one-value list: valid, a dimension
        ({**GRID, "load": "0.1 N", "length": "0.3 m"}, "no quantity varies"),
        ([1, 2], "expected a mapping"),
    ],
)
def test_grid_validation_errors(spec, match):
    if match is None:
        assert sw.parse_grid(spec).shape == (1,)
        return
    with pytest.raises(sw.GridError, match=match):
        sw.parse_grid(spec)


def test_grid_hash_follows_values():
    a = sw.parse_grid(GRID)
    b = sw.parse_grid(_with(pressure="10.35 kPa"))
    assert a.sha256() == sw.parse_grid(dict(GRID)).sha256()
    assert a.sha256() != b.sha256()


# --------------------------------------------------------------------------- chunking


@pytest.mark.parametrize(
    ("shape", "chunk", "expected"),
    [
        ((100, 100, 100), 4194, (1, 34, 100)),  # room for 41 rows: 100 rows in 3 pieces of 34
        ((10, 1000), 300, (1, 250)),  # 1000 in 4 pieces of 250, not 300 + 300 + 300 + 100
        ((2, 2500), 2097, (1, 1250)),
        ((10, 20), 1000, (10, 20)),  # the whole grid fits one chunk
        ((7,), 1, (1,)),
        ((4, 5), 10, (2, 5)),
    ],
)
def test_chunk_shape(shape, chunk, expected):
    chunks = sw.chunk_shape(shape, chunk)
    assert chunks == expected
    assert math.prod(chunks) <= chunk


@pytest.mark.parametrize("chunk", [0, -3, 2.5, True])
def test_chunk_shape_rejects(chunk):
    with pytest.raises(ValueError, match="chunk must be an integer >= 1"):
        sw.chunk_shape((10,), chunk)


def test_default_chunk_targets_task_size():
    per_task = sw.TASK_EVALUATIONS // 4000
    assert sw.default_chunk(4000, 10**6) == per_task  # a large grid: tasks of full size
    assert sw.default_chunk(4000, 160) == 10  # a small grid still makes MIN_TASKS tasks
    assert sw.default_chunk(4000, 5) == 1
    assert sw.default_chunk(10**9, 10**6) == 1


# --------------------------------------------------------------------------- reduction


def test_quantile_matches_numpy_on_finite_values():
    rng = np.random.default_rng(3)
    a = rng.lognormal(size=(501, 40))
    for q in (0.0, 0.05, 0.5, 0.95, 1.0):
        np.testing.assert_array_equal(sw.quantile(a, q), np.quantile(a, q, axis=0))


@pytest.mark.parametrize(
    ("q", "expected"),
    [
        (0.5, 3.0),  # h = 2: the order statistic itself, though the next one is inf
        (0.25, 2.0),  # h = 1
        (0.375, 2.5),  # h = 1.5, between 2 and 3
        (0.6, np.inf),  # h = 2.4: positive weight on +inf
        (0.9, np.inf),  # h = 3.6: between two +inf
        (1.0, np.inf),
    ],
)
def test_quantile_infinite_limit(q, expected):
    a = np.array([np.inf, 2.0, np.inf, 1.0, 3.0])  # sorted: 1, 2, 3, inf, inf; n = 5
    value = sw.quantile(a, q)
    assert value == expected
    assert not np.isnan(value)


def test_quantile_rejects():
    with pytest.raises(ValueError, match=r"q must be in \[0, 1\], got 1.5"):
        sw.quantile([1.0, 2.0], 1.5)
    with pytest.raises(ValueError, match="must not contain NaN or -inf"):
        sw.quantile([1.0, np.nan], 0.5)
    with pytest.raises(ValueError, match="must not contain NaN or -inf"):
        sw.quantile([1.0, -np.inf], 0.5)


@pytest.mark.parametrize("collapse_law", ["load", "displacement"])
def test_reduce_draws_against_numpy(collapse_law, sweep_reference, quantile_reference):
    prob, y = sweep_reference(make_run(collapse_law), GRID)
    stats = sw.reduce_draws(prob, y)
    assert stats.shape == (13, 3, len(sw.STATISTICS))
    assert np.isinf(y).any() and np.isfinite(y).any()  # the grid crosses the hinge
    assert not np.isnan(stats).any()
    named = dict(zip(sw.STATISTICS, np.moveaxis(stats, -1, 0), strict=True))
    n = prob.shape[0]
    # the sweep sums each condition's draws pairwise; against the correctly rounded sum
    # (math.fsum) of n terms >= 0 that is within ceil(log2 n) + 1 roundings (Higham 2002, 4.2)
    rtol = (math.ceil(math.log2(n)) + 1) * np.finfo(float).eps
    for name, a in (("collapse_probability_mean", prob), ("tip_deflection_mean", y)):
        exact = np.apply_along_axis(math.fsum, 0, a) / n
        np.testing.assert_allclose(named[name], exact, rtol=rtol, atol=0, err_msg=name)
    assert np.isinf(named["tip_deflection_mean"]).any()  # a draw at its hinge: the mean is inf
    for q, tag in zip(sw.QUANTILES, ("q05", "q95"), strict=True):
        np.testing.assert_array_equal(named[f"collapse_probability_{tag}"], np.quantile(prob, q, 0))
        np.testing.assert_array_equal(named[f"tip_deflection_{tag}"], quantile_reference(y, q))
    np.testing.assert_array_equal(named["hinge_fraction"], np.isinf(y).sum(axis=0) / y.shape[0])


def test_chunk_statistics_blocks_do_not_change_results():
    run = make_run()
    params = predict.posterior_parameters(run, "ldpe", "everted")
    load = np.linspace(0.0, 0.3, 29)[:, None]
    length = np.array([0.25, 0.3, 0.35])[None, :]
    whole = sw.reduce_draws(*predict.evaluate(params, load, length, 10340.0, 0.0127, 5.08e-5))
    for block in (1, 7, 87, None):
        got = sw.chunk_statistics(params, load, length, 10340.0, 0.0127, 5.08e-5, block=block)
        np.testing.assert_array_equal(got, whole)
    with pytest.raises(ValueError, match="block must be an integer >= 1, got 0"):
        sw.chunk_statistics(params, load, length, 10340.0, 0.0127, 5.08e-5, block=0)


# --------------------------------------------------------------------------- sweeps


@pytest.mark.parametrize("collapse_law", ["load", "displacement"])
def test_sweep_equals_in_memory_result(tmp_path, client, collapse_law, sweep_reference):
    run = make_run(collapse_law)
    grid = sw.parse_grid(GRID)
    out = tmp_path / "sweep.zarr"
    result = sw.sweep(run, grid, out, client=client, chunk=5, max_draws=100)
    # 13 x 3 with at most 5 conditions per chunk: (1, 3) chunks, 13 of them
    assert result["chunk_shape"] == [1, 3]
    assert result["chunks"] == 13 and result["computed"] == list(range(13))
    assert result["evaluations"] == 100 * 39
    prob, y = sweep_reference(run, GRID, max_draws=100)
    ds = read(out)
    expected = sw.reduce_draws(prob, y)
    for j, name in enumerate(sw.STATISTICS):
        assert ds[name].dims == ("load", "length")
        np.testing.assert_array_equal(ds[name].values, expected[..., j], err_msg=name)
    assert bool(ds["done"].all())
    np.testing.assert_array_equal(ds["load"].values, np.linspace(0.0, 0.3, 13))
    assert ds["load"].attrs["units"] == "N"
    assert ds["pressure"].values == pytest.approx(10340.0)
    assert ds["tip_deflection_mean"].attrs["units"] == "m"
    assert ds["collapse_probability_q95"].attrs["units"] == "1"
    assert ds.attrs["collapse_law"] == collapse_law
    assert ds.attrs["run_data_sha256"] == run.attrs["data_sha256"]
    assert ds.attrs["n_draws"] == 100
    summary = json.loads(ds.attrs["grid"])["conditions"]
    assert summary["load"] == {"unit": "N", "varying": True, "size": 13, "first": 0.0, "last": 0.3}
    assert summary["radius"]["first"] == pytest.approx(0.0127) and not summary["radius"]["varying"]
    assert "completed_utc" in ds.attrs


class Interrupt(Exception):
    pass


def interrupt_after(k):
    seen = []

    def progress(info):
        seen.append(info["chunk"])
        if len(seen) == k:
            raise Interrupt(f"stopped after {k} chunks")

    return progress, seen


def test_resume_after_interruption_is_bit_identical(tmp_path, client):
    run = make_run("displacement")
    grid = sw.parse_grid(GRID)
    full = tmp_path / "full.zarr"
    sw.sweep(run, grid, full, client=client, chunk=4)
    part = tmp_path / "part.zarr"
    progress, seen = interrupt_after(4)
    with pytest.raises(Interrupt):
        sw.sweep(run, grid, part, client=client, chunk=4, progress=progress)
    done_before = set(np.flatnonzero(read(part)["done"].values).tolist())
    assert done_before == set(seen)
    chunks = sw.chunk_shape(grid.shape, 4)
    n_chunks = math.prod(-(-s // c) for s, c in zip(grid.shape, chunks, strict=True))
    assert 0 < len(done_before) < n_chunks

    resumed = []  # no chunk given: the resume takes the store's chunks
    result = sw.sweep(run, grid, part, client=client, progress=resumed.append)
    computed = set(result["computed"])
    assert computed == set(range(n_chunks)) - done_before  # finished chunks not recomputed
    assert len(resumed) == len(computed)
    assert result["skipped"] == len(done_before)
    a, b = read(full), read(part)
    for name in sw.STATISTICS:
        np.testing.assert_array_equal(a[name].values, b[name].values, err_msg=name)
    assert bool(b["done"].all())


def test_resume_keeps_finished_chunks_untouched(tmp_path, client):
    run = make_run()
    grid = sw.parse_grid(GRID)
    out = tmp_path / "s.zarr"
    progress, seen = interrupt_after(2)
    with pytest.raises(Interrupt):
        sw.sweep(run, grid, out, client=client, chunk=3, progress=progress)
    first = seen[0]
    region = sweep_store._region(first, grid.dims, grid.shape, sw.chunk_shape(grid.shape, 3))
    marker = zarr.open_array(str(out), path="hinge_fraction", mode="r+")
    index = tuple(region[d] for d in grid.dims)
    marker[index] = -1.0  # a value no computation gives: it survives only if not recomputed
    sw.sweep(run, grid, out, client=client, chunk=3)
    ds = read(out)
    assert (ds["hinge_fraction"].isel(region).values == -1.0).all()
    rest = ds["hinge_fraction"].values.copy()
    rest[index] = 0.0
    assert (rest >= 0).all() and not np.isnan(rest).any()


def test_resume_refuses_other_inputs(tmp_path, client):
    run = make_run()
    grid = sw.parse_grid(GRID)
    out = tmp_path / "s.zarr"
    sw.sweep(run, grid, out, client=client, chunk=13)
    with pytest.raises(sw.SweepError, match="another grid"):
        sw.sweep(run, sw.parse_grid(_with(pressure="11 kPa")), out, client=client, chunk=13)
    with pytest.raises(sw.SweepError, match="another run"):
        sw.sweep(make_run(seed=2), grid, out, client=client, chunk=13)
    with pytest.raises(sw.SweepError, match="another run"):
        sw.sweep(run, grid, out, client=client, chunk=13, max_draws=50)
    with pytest.raises(sw.SweepError, match=r"another chunking \(--chunk\)"):
        sw.sweep(run, grid, out, client=client, chunk=6)
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("not a store")
    with pytest.raises(sw.SweepError, match="not a readable sweep store"):
        sw.sweep(run, grid, other, client=client)
    plain = tmp_path / "plain.zarr"
    xr.Dataset({"a": ("x", [1.0])}).to_zarr(plain, consolidated=False)
    with pytest.raises(sw.SweepError, match="not an evertcal sweep store"):
        sw.sweep(run, grid, plain, client=client)


def test_sweep_rejects_unknown_group(tmp_path, client):
    with pytest.raises(ValueError, match="material 'pvc' is not in the run"):
        sw.sweep(make_run(), sw.parse_grid(_with(material="pvc")), tmp_path / "s", client=client)
    with pytest.raises(TypeError, match="grid must be a Grid"):
        sw.sweep(make_run(), GRID, tmp_path / "s", client=client)
    assert not (tmp_path / "s").exists()


# --------------------------------------------------------------------------- client


class FakeClient:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


class FakeCluster:
    def __init__(self, **kwargs):
        self.kwargs = kwargs


def test_make_client_passes_the_scheduler_address(monkeypatch):
    import distributed

    monkeypatch.setattr(distributed, "Client", FakeClient)
    monkeypatch.setattr(distributed, "LocalCluster", FakeCluster)
    remote = sw.make_client("tcp://10.1.2.3:8786")
    assert remote.args == ("tcp://10.1.2.3:8786",) and remote.kwargs == {}
    local = sw.make_client(workers=3)
    cluster = local.args[0]
    assert isinstance(cluster, FakeCluster)
    assert cluster.kwargs["n_workers"] == 3
    assert cluster.kwargs["threads_per_worker"] == 1
    assert cluster.kwargs["processes"] is True
    assert sw.make_client().args[0].kwargs["n_workers"] == os.cpu_count()


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"workers": 0}, "workers must be an integer >= 1, got 0"),
        ({"workers": 1.5}, "workers must be an integer >= 1, got 1.5"),
        ({"scheduler": "tcp://h:8786", "workers": 2}, "applies to a local cluster only"),
        ({"scheduler": " "}, "scheduler must be an address"),
    ],
)
def test_make_client_rejects(kwargs, match):
    with pytest.raises(ValueError, match=match):
        sw.make_client(**kwargs)


def test_store_made_anew_at_the_same_path_gets_fresh_handles(tmp_path, client, sweep_reference):
    """Workers cache open arrays per store; a new store at the same path must not reuse them."""
    import shutil

    run = make_run()
    grid = sw.parse_grid(GRID)
    out = tmp_path / "again.zarr"
    sw.sweep(run, grid, out, client=client, chunk=6)
    shutil.rmtree(out)
    sw.sweep(run, grid, out, client=client, chunk=13)  # other zarr chunks at the same path
    expected = sw.reduce_draws(*sweep_reference(run, GRID))
    ds = read(out)
    for j, name in enumerate(sw.STATISTICS):
        np.testing.assert_array_equal(ds[name].values, expected[..., j], err_msg=name)
