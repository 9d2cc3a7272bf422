"""Fixtures shared by tests: a run built by hand (`hand_run`), and a short data file."""

import json

import numpy as np
import pytest
import xarray as xr


def _make_run(draws=20, chains=2, materials=("LDPE", "nylon"), seed=0, nan_in=None):
    """A saveable run of known draws with the attributes load_run checks."""
    from evertcal.calib.model import Settings

    rng = np.random.default_rng(seed)
    shape = (chains, draws)
    post = xr.Dataset(
        {
            "modulus": (
                ("chain", "draw", "material"),
                2e8 * np.exp(0.05 * rng.normal(size=(*shape, len(materials)))),
            ),
            "collapse_scatter": (("chain", "draw"), 0.05 + 0.02 * rng.random(shape)),
        },
        coords={"chain": np.arange(chains), "draw": np.arange(draws), "material": list(materials)},
    )
    if nan_in is not None and draws:
        post[nan_in].values[0, -1, ...] = np.nan
    tree = xr.DataTree.from_dict({"posterior": post})
    tree.attrs.update(
        {
            "schema": "evertcal.run/1",
            "evertcal_version": "test",
            "created_utc": "2026-01-01T00:00:00+00:00",
            "settings": json.dumps(Settings().to_dict()),
            "excluded_rows": "{}",
        }
    )
    return tree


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
    return _make_run


@pytest.fixture
def short_data(tmp_path):
    return _small_data(tmp_path)
