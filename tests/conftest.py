"""Fixtures shared by tests: a run built by hand (`hand_run`), and a short data file."""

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
