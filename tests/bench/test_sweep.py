"""The design-sweep benchmark's inputs and its command line."""

import numpy as np
import pytest

from evertcal.bench import sweep as bs
from evertcal.calib import predict
from evertcal.cli import main


def test_benchmark_inputs():
    grid = bs.grid_of_size(25_000)
    assert grid.shape == (bs.N_LOADS, 25_000 // bs.N_LOADS)
    load, length = grid.conditions["load"].values, grid.conditions["length"].values
    # collapse load pi p R^3 / L (Comer and Levy; the seed's Q_max): 0.13-0.32 N, so part of
    # the grid is before the hinge at every length and part is past it at the shorter ones
    q_max = np.pi * 10340.0 * 0.0127**3 / length
    assert load.min() < q_max.min() and q_max.min() < load.max() < q_max.max()
    params = predict.posterior_parameters(bs.synthetic_run(), "ldpe", "everted")
    assert params["modulus"].size == 4000
    with pytest.raises(SystemExit) as err:
        main(["bench", "sweep", "--large", "-1"])
    assert err.value.code == 2
