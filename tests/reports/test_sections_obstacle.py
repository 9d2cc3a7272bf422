"""The obstacle panel draws each specimen's curve with the run's own physics."""

import json

import numpy as np
import pytest
import xarray as xr

from evertcal.calib.model import Settings, prepare
from evertcal.datasets import load_default
from evertcal.reports import plots, sections_scenes
from evertcal.reports.html import Figures


def _tree(ds, self_weight: str):
    """Draws by hand: every obstacle step's tip load 0.05 N, every modulus 200 MPa."""
    data = prepare(ds)
    n_steps = data.obstacle["n_steps"]
    post = xr.Dataset(
        {
            "obstacle_load": (("chain", "draw", "obstacle_step"), np.full((1, 4, n_steps), 0.05)),
            "specimen_log_modulus": (
                ("chain", "draw", "specimen"),
                np.full((1, 4, len(data.specimens)), np.log(2e8)),
            ),
        },
        coords={"specimen": data.specimens},
    )
    tree = xr.DataTree()
    tree["posterior"] = xr.DataTree(post)
    tree.attrs["settings"] = json.dumps(Settings(self_weight=self_weight).to_dict())
    return tree


def test_a_self_weight_run_draws_its_obstacle_curves_with_the_weight(tmp_path, monkeypatch):
    from evertcal import forward

    ds = load_default()
    # a tube of two 50.8 um LDPE layers weighs about 0.07 N/m (issue figure); per row here
    ds = ds.assign(weight_per_length=("obs", np.linspace(0.05, 0.09, ds.sizes["obs"])))
    ob = prepare(ds).obstacle
    assert ob and np.all(ob["weight"] > 0)
    seen = []
    real = forward.deflection_profile

    def spy(*args, weight_per_length=0.0, **kw):
        seen.append(weight_per_length)
        return real(*args, weight_per_length=weight_per_length, **kw)

    monkeypatch.setattr(forward, "deflection_profile", spy)
    monkeypatch.setattr(plots, "profile_figure", lambda panels, title, path: None)
    figs = Figures(tmp_path)
    for mode, want in (("off", np.zeros(ob["n_steps"])), ("data", ob["weight"][: ob["n_steps"]])):
        seen.clear()
        sections_scenes.obstacle_section(_tree(ds, mode), ds, tmp_path, figs, "load")
        assert len(seen) == ob["n_steps"]
        if mode == "off":
            np.testing.assert_array_equal(seen, want)
        else:
            w = [float(ob["weight"][j]) for j in range(ob["n_steps"])]
            assert seen == pytest.approx(w, rel=1e-12) and min(seen) > 0
