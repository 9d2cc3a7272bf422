"""A small calibration under ``straight_near_hinge="elastica"`` runs through nutpie."""

import numpy as np
import pytest

from evertcal.calib import fit
from evertcal.calib.model import Settings
from evertcal.datasets import load_default


@pytest.mark.slow
def test_elastica_calibration_samples_the_load_sweep():
    ds = load_default()
    ds = ds.isel(obs=np.flatnonzero(ds["scene"].values == "load_sweep"))
    settings = Settings(straight_near_hinge="elastica")
    tree = fit.calibrate(ds, settings, draws=200, tune=300, chains=2, seed=3, progress=False)
    assert fit.run_settings(tree).straight_near_hinge == "elastica"
    diag = fit.diagnostics(tree)
    assert fit.diagnostic_errors(diag) == []
    post = tree["posterior"]
    for name in ("modulus_ratio", "sigma", "collapse_factor"):
        assert np.isfinite(post[name].values).all(), name
    # the straight tubes held beyond the small-rotation Q_max without any scaling: their
    # collapse factors' posterior reaches above 1
    assert float(post["specimen_collapse_factor"].max()) > 1
