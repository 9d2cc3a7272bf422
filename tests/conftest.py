"""Fixtures shared by tests: a run built by hand (`hand_run`), and a short data file.

Also the helpers that both the library tests under tests/calib and the command-line
tests under tests/cli need (test modules cannot import each other or this file): the
sweeps' dask client and in-memory reference, calibration rows for a hand-made run, and
fake SBC replications.

And a guard: a test not marked ``slow`` fails if it, or any of its fixtures, calls a
sampler (:data:`SAMPLERS`), so that ``pytest -m "not slow"`` never samples.
"""

import math
import sys

import numpy as np
import pytest


def _small_data(folder):
    """The bundled data's first LDPE everted load sweep, as a CSV in ``folder``."""
    import pandas as pd

    from evertcal.datasets import default_path

    frame = pd.read_csv(default_path())
    frame = frame[frame["scene"] == "load_sweep"]
    first = frame["specimen"].iloc[0]
    path = folder / "data.csv"
    frame[frame["specimen"] == first].to_csv(path, index=False)
    return path


@pytest.fixture
def hand_run():
    """:func:`evertcal.testing.hand_run` without calibration data (a run as load_run sees it)."""
    from evertcal.testing import hand_run

    def make(draws=20, chains=2, materials=("LDPE", "nylon"), seed=0, nan_in=None):
        return hand_run(
            draws=draws, chains=chains, materials=materials, seed=seed, nan_in=nan_in, data=False
        )

    return make


@pytest.fixture
def short_data(tmp_path):
    return _small_data(tmp_path)


@pytest.fixture(scope="module")
def client():
    """A dask client on two worker threads of this process, for the sweep tests."""
    from evertcal.calib import sweep as sw

    c = sw.make_client(workers=2, processes=False)
    yield c
    sw._close(c)


def _sweep_reference(run, spec, max_draws=None):
    """In-memory result: predict.evaluate over the whole grid at once, reduced with numpy."""
    from evertcal.calib import predict
    from evertcal.calib import sweep as sw

    grid = sw.parse_grid(spec)
    params = predict.posterior_parameters(
        run, grid.material, grid.construction, max_draws=max_draws
    )
    shape = grid.shape
    args = []
    for name in sw.CONDITIONS:
        c = grid.conditions[name]
        if c.varying:
            axis = grid.dims.index(name)
            args.append(c.values.reshape([-1 if i == axis else 1 for i in range(len(shape))]))
        else:
            args.append(c.values[0])
    prob, y = predict.evaluate(params, *args)
    return prob, y


@pytest.fixture
def sweep_reference():
    """``(run, spec, max_draws=None) -> (prob, y)``: a sweep's grid evaluated in memory."""
    return _sweep_reference


def _quantile_reference(a, q):
    """np.quantile (linear) where all draws are finite; the +inf limit rule from order stats."""
    n = a.shape[0]
    finite = np.isfinite(a).all(axis=0)
    out = np.full(a.shape[1:], np.nan)
    out[finite] = np.quantile(a[:, finite], q, axis=0)
    s = np.sort(a[:, ~finite], axis=0)
    h = (n - 1) * q
    k = math.floor(h)
    g = h - k
    lo, hi = s[k], s[min(k + 1, n - 1)]
    out[~finite] = np.where(np.isinf(hi) & (g > 0), np.inf, lo)
    return out


@pytest.fixture
def quantile_reference():
    """``(a, q) -> quantiles over axis 0``, as a sweep reduces draws that may be +inf."""
    return _quantile_reference


def _with_data(run):
    """The run, with calibration rows of LDPE/everted at L = 0.25-0.36 m, p = 7-28 kPa."""
    import xarray as xr

    rows = {
        "load": [0.04, 0.2],
        "length": [0.25, 0.36],
        "pressure": [7e3, 28e3],
        "radius": [0.0127, 0.0127],
        "thickness": [50.8e-6, 50.8e-6],
    }
    data = xr.Dataset(
        {k: ("obs", np.asarray(v)) for k, v in rows.items()},
        coords={"material": ("obs", ["LDPE"] * 2), "construction": ("obs", ["everted"] * 2)},
    )
    run["evertcal_data"] = xr.DataTree(data)
    return run


@pytest.fixture
def with_data():
    """``run -> run`` with calibration rows of LDPE/everted (a known calibrated range)."""
    return _with_data


def _fake_sbc_results(design, ranks_of, n=24):
    rng = np.random.default_rng(1)
    out = []
    for i in range(n):
        out.append(
            {
                "rep": i,
                "tries": 1,
                "ranks": {q.label: int(ranks_of(rng, q)) for q in design.quantities()},
                "divergences": 0,
                "min_ess_bulk": 250.0,
                "wall_s": 1.0,
            }
        )
    return out


@pytest.fixture
def fake_sbc_results():
    """``(design, ranks_of, n=24) -> replications``: SBC results with ranks from ranks_of."""
    return _fake_sbc_results


# --- no sampling outside slow tests -----------------------------------------------------------
#
# `pytest -m "not slow"` must not sample at all. For every test not marked slow, the samplers'
# entry points fail the test, whether the test or one of its fixtures (of any scope) calls them.
# The entry points are patched when their module is first imported (importing nutpie costs
# about 3 s, so a session that never uses it should not pay for it), and each wrapper asks
# which test is running: a module-scoped fixture is set up inside its first test.

SAMPLERS = {
    "pymc": ("sample", "sample_smc", "fit"),
    "pymc.variational.inference": ("Inference.fit",),  # pm.ADVI(...).fit, and pm.fit's core
    "nutpie": ("sample",),
}
"""Sampler entry points (module: attributes) that a test not marked slow may not call."""

_RUNNING: dict = {"item": None}


def _refuse(module: str, attr: str, original):
    import functools

    @functools.wraps(original)
    def guarded(*args, **kwargs):
        item = _RUNNING["item"]
        if item is not None and item.get_closest_marker("slow") is None:
            pytest.fail(
                f"{item.nodeid} is not marked slow but calls {module}.{attr} (directly or "
                "through a fixture): mark it @pytest.mark.slow if it must sample, or give it "
                "a sample-free fixture such as evertcal.testing.hand_run",
                pytrace=True,
            )
        return original(*args, **kwargs)

    guarded.__sampling_guard__ = True
    return guarded


def _guard_module(name: str) -> None:
    module = sys.modules[name]
    for path in SAMPLERS[name]:
        *owner_path, attr = path.split(".")
        owner = module
        for part in owner_path:
            owner = getattr(owner, part)
        original = getattr(owner, attr)
        if not getattr(original, "__sampling_guard__", False):
            setattr(owner, attr, _refuse(name, path, original))


class _GuardOnImport:
    """A meta-path finder that lets a sampler module import as usual, then guards it."""

    def find_spec(self, name, path=None, target=None):
        if name not in SAMPLERS:
            return None
        for finder in sys.meta_path:
            if finder is self or not hasattr(finder, "find_spec"):
                continue
            spec = finder.find_spec(name, path, target)
            if spec is not None and spec.loader is not None:
                run = spec.loader.exec_module

                def exec_module(module, run=run, name=name):
                    run(module)
                    _guard_module(name)

                spec.loader.exec_module = exec_module
                return spec
        return None


@pytest.fixture(scope="session", autouse=True)
def _no_sampling_unless_slow():
    finder = _GuardOnImport()
    sys.meta_path.insert(0, finder)
    for name in SAMPLERS:
        if name in sys.modules:
            _guard_module(name)
    yield
    sys.meta_path.remove(finder)


# --- cheap compiles outside slow tests ---------------------------------------------------------
#
# A test not marked slow evaluates graphs a few times (values, gradients against finite
# differences or numpy twins) and never samples, so compiling them for speed does not pay:
# PyTensor's rewrites and numba code generation cost 0.5-3 s a graph, which was most of
# these tests' time. They compile with FAST_COMPILE (the Python linker, fewer rewrites)
# and still assert the same values at the same tolerances. Tests that choose a mode or a
# linker themselves (tests/calib/test_ops.py, test_weight_ops.py) keep it; slow tests,
# which sample, keep the default mode, the one the command line uses.

CHEAP_MODE = "FAST_COMPILE"
"""PyTensor mode of the graphs compiled in a test not marked slow."""


def _compile_mode(item):
    """``pytensor.config.change_flags(mode=CHEAP_MODE)`` for a test not marked slow, if the
    session has imported PyTensor (every test module that builds graphs imports it at
    collection, before the first test runs)."""
    import contextlib

    if item.get_closest_marker("slow") is not None or "pytensor" not in sys.modules:
        return contextlib.nullcontext()
    import pytensor

    return pytensor.config.change_flags(mode=CHEAP_MODE)


@pytest.hookimpl(wrapper=True)
def pytest_runtest_protocol(item, nextitem):
    _RUNNING["item"] = item
    try:
        with _compile_mode(item):  # setup included: a module fixture compiles in its first test
            return (yield)
    finally:
        _RUNNING["item"] = None


# --- two workers: `pytest -n auto --dist loadgroup` ----------------------------------------------
#
# `make test` runs the suite on every CPU with pytest-xdist. Its "loadgroup" scheduler keeps the
# tests of one group on one worker, so that a module's fixtures (a model compiled once, a short
# fit) are built once, not on every worker. A group is a test file, except the report tests:
# their session fixtures (tests/reports/conftest.py: two sampled runs and the report written
# from them) serve every file of that folder, so the folder is one group.
SHARED_FOLDERS = ("reports",)
"""Folders under tests/ whose session fixtures serve all their files: one xdist group each."""


def _group(item) -> str:
    from pathlib import Path

    path = item.path.resolve()
    here = Path(__file__).resolve().parent
    if not path.is_relative_to(here):  # a test collected from elsewhere: its own file
        return str(path)
    rel = path.relative_to(here)
    return rel.parts[0] if rel.parts[0] in SHARED_FOLDERS else rel.as_posix()


def pytest_collection_modifyitems(config, items):
    for item in items:
        item.add_marker(pytest.mark.xdist_group(_group(item)))
