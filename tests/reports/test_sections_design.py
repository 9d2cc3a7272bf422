"""The report's section on what to measure next, from a design on hand-made runs."""

import numpy as np
import xarray as xr

from evertcal.calib.design import design
from evertcal.calib.design_candidates import parse_candidates
from evertcal.reports.html import Figures
from evertcal.reports.sections_design import design_panels, design_section
from evertcal.testing import hand_run

SPEC = {
    "candidates": [
        {
            "material": "LDPE",
            "construction": "everted",
            "scene": "load_sweep",
            "length": ["0.357 m", "0.5 m"],
            "pressure": ["10.34 kPa", "20 kPa", "27.58 kPa"],
            "radius": "12.7 mm",
            "thickness": "0.0508 mm",
            "step": "1 g",
        }
    ]
}


def _runs():
    runs = []
    for law in ("load", "displacement"):
        run = hand_run(law, draws=60, chains=1, seed=3)
        post = run["posterior"].to_dataset()
        if "construction" not in post.dims:
            post = post.assign_coords(construction=["everted", "straight"])
        shape = (1, 60, post.sizes["material"], 2)
        post["sigma"] = (("chain", "draw", "material", "construction"), np.full(shape, 2e-3))
        run["posterior"] = xr.DataTree(post)
        run.attrs["data_sha256"] = "same"
        runs.append(run)
    return runs


def test_panels_put_pressure_on_the_axis_and_lengths_as_series():
    result = design(_runs(), parse_candidates(SPEC), n_sim=12, max_draws=60)
    (panel,) = design_panels(result)
    assert panel["xlabel"] == "pressure, kPa"
    assert len(panel["series"]) == 2  # one per length
    for s in panel["series"]:
        np.testing.assert_allclose(s["x"], [10.34, 20.0, 27.58])
    # every candidate's utility is on the map once
    shown = sorted(u for s in panel["series"] for u in s["utility"])
    assert shown == sorted(r["utility"] for r in result["candidates"])


def test_section_has_the_best_three_and_the_map(tmp_path):
    result = design(_runs(), parse_candidates(SPEC), n_sim=12, max_draws=60)
    html = design_section({"discriminate": result}, tmp_path, Figures(tmp_path))
    assert (tmp_path / "design_discriminate.png").stat().st_size > 1000
    assert html.count("<tr>") == 4  # header and three candidates
    assert "Best three for deciding the collapse law" in html
