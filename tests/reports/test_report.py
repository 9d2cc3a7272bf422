"""The calibration report: its sections follow the data, its images exist, its numbers check out.

Fast tests use the data alone (the seed validation) or HTML pieces; the slow ones render
reports of short real calibration runs (see conftest.py) through ``evertcal report``.
"""

import html as htmllib
import re

import numpy as np
import pandas as pd
import pytest

from evertcal.cli import main
from evertcal.datasets import default_materials_path, default_path, load, load_default
from evertcal.reports.calibration_report import SCENE_TITLES, SECTION_TITLES, seed_validation_rows
from evertcal.reports.html import Figures, page, slug, table
from evertcal.reports.rounding import format_pm

PNG = b"\x89PNG\r\n\x1a\n"


def _h2(text: str) -> list[str]:
    return [htmllib.unescape(h) for h in re.findall(r"<h2>(.*?)</h2>", text)]


def _sections(text: str) -> dict[str, str]:
    return {
        htmllib.unescape(h): body
        for h, body in re.findall(r'<section id="[^"]*"><h2>(.*?)</h2>(.*?)</section>', text, re.S)
    }


def _images(text: str) -> list[str]:
    return re.findall(r'<img src="([^"]+)"', text)


# --------------------------------------------------------------------------- fast: HTML pieces


def test_page_has_unique_ids_and_a_table_of_contents():
    text = page("t", [("A b", "<p>1</p>"), ("A b", "<p>2</p>"), ("C", "<p>3</p>")])
    assert re.findall(r'<section id="([^"]+)">', text) == ["a-b", "a-b-2", "c"]
    assert re.findall(r'<a href="#([^"]+)">', text) == ["a-b", "a-b-2", "c"]
    assert slug("Validation against the seed") == "validation-against-the-seed"


def test_table_escapes_cells_and_marks_classes():
    text = table(["a<b", "c"], [["<x>", ("ok", "pass")]])
    assert '<th class="l">a&lt;b</th>' in text
    assert '<td class="l">&lt;x&gt;</td>' in text
    assert '<span class="pass">ok</span>' in text


def test_figures_beside_the_page_or_embedded(tmp_path):
    (tmp_path / "f.png").write_bytes(PNG + b"rest")
    beside = Figures(tmp_path).figure("f.png", "a caption")
    assert '<img src="f.png"' in beside and "<figcaption>a caption</figcaption>" in beside
    figs = Figures(tmp_path, embed=True)
    inline = figs.figure("f.png", "a caption")
    assert '<img src="data:image/png;base64,iVBORw0KGgpyZXN0"' in inline  # base64 of the bytes
    assert figs.inline('<img src="f.png">') == '<img src="data:image/png;base64,iVBORw0KGgpyZXN0">'


# --------------------------------------------------------------------------- fast: seed validation


@pytest.fixture(scope="module")
def bundled():
    return load_default()


def test_seed_validation_covers_every_scene_of_the_bundled_data(bundled):
    rows = seed_validation_rows(bundled)
    scenes = {r["scene"] for r in rows}
    assert scenes == {"load_sweep", "length_sweep", "pressure_sweep", "profile", "obstacle", "all"}
    # everything the data can answer is answered: the tip slope only where it was measured
    missing = {r["quantity"] for r in rows if r["here"] is None}
    slopes = "tip_slope" in bundled and np.isfinite(bundled["tip_slope"].values).any()
    assert missing == (set() if slopes else {"tip_slope_error"})
    assert all(np.isfinite(r["seed"]) for r in rows)


def test_collapse_percentage_matches_an_independent_computation(bundled):
    # from the CSV itself: each LDPE everted load sweep's first collapsed load over
    # Q_max = pi p R^3 / L (seed eq. 7), averaged over the sweeps
    df = pd.read_csv(default_path())
    sw = df[(df.scene == "load_sweep") & (df.material == "LDPE") & (df.construction == "everted")]
    first = sw[sw.collapsed == 1].groupby("specimen").first()
    q = first.load_g * 1e-3 * 9.80665
    qmax = np.pi * first.pressure_kPa * 1e3 * (first.radius_mm * 1e-3) ** 3 / first.length_m
    want = 100 * float(np.mean(q / qmax))
    row = next(
        r
        for r in seed_validation_rows(bundled)
        if r["quantity"] == "collapse_ratio"
        and (r["scene"], r["material"], r["construction"]) == ("load_sweep", "LDPE", "everted")
    )
    assert row["here"] == pytest.approx(want, rel=1e-12)
    assert row["seed"] == pytest.approx(80.0)  # "collapsed at 80% of the theoretical maximum"


def test_tip_error_at_the_tensile_modulus_matches_the_forward_model(bundled):
    from evertcal import forward

    df = pd.read_csv(default_path())
    sw = df[(df.scene == "length_sweep") & (df.material == "LDPE")]
    sw = sw[(sw.construction == "everted") & (sw.collapsed == 0)]
    y = forward.tip_deflection(
        sw.load_g.to_numpy() * 1e-3 * 9.80665,
        sw.length_m.to_numpy(),
        sw.pressure_kPa.to_numpy() * 1e3,
        sw.radius_mm.to_numpy() * 1e-3,
        sw.thickness_mm.to_numpy() * 1e-3,
        227e6,  # the bundled materials table: the seed's mean LDPE tensile modulus
    )
    want = 1e3 * float(np.mean(np.abs(sw.tip_deflection_mm.to_numpy() * 1e-3 - y)))
    row = next(
        r
        for r in seed_validation_rows(bundled)
        if r["quantity"] == "tip_deflection_mae"
        and (r["scene"], r["material"], r["construction"]) == ("length_sweep", "LDPE", "everted")
    )
    assert row["here"] == pytest.approx(want, rel=1e-9)


def test_seed_validation_of_one_scene_has_only_its_rows(one_scene_csv):
    ds = load(one_scene_csv, materials=default_materials_path())
    rows = seed_validation_rows(ds)
    assert {r["scene"] for r in rows} == {"load_sweep", "all"}
    assert rows  # the load sweep's numbers are there


def test_report_command_rejects_bad_arguments(tmp_path, capsys):
    with pytest.raises(SystemExit) as err:
        main(["report", "x.nc", "--data", str(default_path()), "--out", str(tmp_path), "--alpha=2"])
    assert err.value.code == 2
    assert "--alpha must lie in (0, 1), got 2.0" in capsys.readouterr().err
    with pytest.raises(SystemExit) as err:
        missing = str(tmp_path / "none.nc")
        main(["report", missing, "--data", str(default_path()), "--out", str(tmp_path), "--quiet"])
    assert err.value.code == 2
    assert "none.nc: no such run file" in capsys.readouterr().err


# --------------------------------------------------------------------------- slow: real runs


@pytest.mark.slow
def test_bundled_report_has_each_section_once(bundled_report, bundled):
    text = (bundled_report / "index.html").read_text(encoding="utf-8")
    heads = _h2(text)
    scenes = [SCENE_TITLES[s] for s in SCENE_TITLES if s in set(bundled["scene"].values)]
    assert len(scenes) == 5
    want = [SECTION_TITLES["data"], SECTION_TITLES["physics"], *scenes]
    want += [SECTION_TITLES[k] for k in ("parameters", "comparison", "probability")]
    want += [SECTION_TITLES[k] for k in ("diagnostics", "validation", "numerics", "provenance")]
    assert heads == want


@pytest.mark.slow
def test_bundled_report_images_are_pngs_beside_the_page(bundled_report):
    text = (bundled_report / "index.html").read_text(encoding="utf-8")
    srcs = _images(text)
    assert len(srcs) >= 20
    for src in srcs:
        data = (bundled_report / src).read_bytes()
        assert data[:8] == PNG and len(data) > 5000, src
    for scene in ("load_sweep", "length_sweep", "pressure_sweep"):
        assert f"sweep_{scene}.png" in srcs
    assert {"profile.png", "obstacle.png", "collapse_map_load.png", "rank_load.png"} <= set(srcs)
    # the per-group adequacy table: every group of both runs, none flagged on these data
    assert "Model adequacy per group" in text
    assert text.count("LDPE, everted</td>") >= 2 and "MISFIT" not in text


@pytest.mark.slow
def test_bundled_report_numbers_are_the_runs_rounded(bundled_report, bundled_runs):
    from evertcal.calib import fit

    text = htmllib.unescape((bundled_report / "index.html").read_text(encoding="utf-8"))
    s = fit.summary(fit.load_run(bundled_runs["load"]))
    v = s["modulus[LDPE]"]
    assert format_pm(v["mean"] / 1e6, v["sd"] / 1e6, unit="MPa") in text
    v = s["sigma[nylon,straight]"]
    assert format_pm(v["mean"] * 1e3, v["sd"] * 1e3, unit="mm") in text
    cmp = fit.compare({law: fit.load_run(p) for law, p in bundled_runs.items()})
    other = cmp["ranking"][1]
    assert format_pm(cmp["elpd_diff"][other], cmp["dse"][other]) in text
    assert "eqs. 8-9 (sin theta0, 'seed-eq8')</b> reproduces" in text


@pytest.mark.slow
def test_one_scene_report_has_no_other_scene_and_no_empty_section(
    one_scene_csv, one_scene_run, tmp_path
):
    out = tmp_path / "rep"
    args = ["report", str(one_scene_run), "--data", str(one_scene_csv)]
    args += ["--materials", str(default_materials_path()), "--out", str(out)]
    assert main([*args, "--embed", "--quiet"]) == 0
    text = (out / "index.html").read_text(encoding="utf-8")
    heads = _h2(text)
    assert [h for h in heads if h in SCENE_TITLES.values()] == ["Load sweep"]
    assert SECTION_TITLES["comparison"] not in heads  # one run: nothing to compare
    assert SECTION_TITLES["numerics"] not in heads  # no --bench: nothing timed here
    for head, body in _sections(text).items():
        assert re.search(r"<(table|figure|p)\b", body), head
    srcs = _images(text)
    assert srcs and all(s.startswith("data:image/png;base64,") for s in srcs)  # --embed


def test_bands_are_quantiles_and_survive_the_hinge():
    from evertcal.reports.plots import BAND_QUANTILES, bands

    rng = np.random.default_rng(0)
    x = rng.normal(size=(400, 7))
    b = bands(x)
    assert list(b) == list(BAND_QUANTILES)
    for q, v in b.items():
        np.testing.assert_array_equal(v, np.quantile(x, q, axis=0))
    x[:30, 0] = np.inf  # 7.5 % of the draws beyond their hinge: the 95 % quantile is off scale
    b = bands(x)
    assert not any(np.isnan(v).any() for v in b.values())
    assert b[0.95][0] > 1e9 and b[0.5][0] == np.quantile(x[:, 0], 0.5)


def test_seed_conditions_are_the_seeds_with_the_datas_geometry(bundled):
    from evertcal.reports.calibration_report import seed_conditions

    c = seed_conditions(bundled, "nylon")
    # Mechanics of Materials: "length of 0.357 m, internal pressure of 10.34 kPa, and applied
    # tip load of 0.155 N"; the nylon wall is 0.12 mm and the radius 12.7 mm in the data
    assert (c["load"], c["length"], c["pressure"]) == pytest.approx((0.155, 0.357, 10.34e3))
    assert (c["radius"], c["thickness"]) == pytest.approx((12.7e-3, 0.12e-3))


def test_seed_consistency_table_states_both_cvs_and_the_synthetic_caveat():
    from evertcal.datasets import load_default
    from evertcal.reports.sections_validation import consistency_table

    ds = load_default()
    text = consistency_table(ds)
    # the seed's numbers (datasets.seed.collapse_consistency): CVs 4.0 % and 15.6 %
    assert "4.0%" in text and "15.6%" in text and "F(2, 2)" in text
    assert "bundled synthetic data" in text
    assert "When the world is not the model" in text and "study power" in text
    other = ds.assign_attrs(sha256="another table")
    assert "bundled synthetic data" not in consistency_table(other)
