"""load() and load_materials(): SI conversion, dataset layout, and every validation error."""

from __future__ import annotations

import hashlib
import re

import numpy as np
import pandas as pd
import pytest
import xarray as xr

from evertcal.datasets import DataError, DataWarning, load, load_materials

G0 = 9.80665
PSI = 0.45359237 * G0 / 0.0254**2


# --- a valid table -------------------------------------------------------------------------


def test_valid_table_layout_and_si_values(write_csv, table):
    path = write_csv()
    ds = load(path)
    assert isinstance(ds, xr.Dataset)
    assert dict(ds.sizes) == {"obs": table.n}
    for c in ("material", "construction", "specimen", "scene", "step", "row"):
        assert c in ds.coords
    np.testing.assert_array_equal(ds["row"].values, np.arange(2, table.n + 2))
    np.testing.assert_allclose(ds["load"].values[:3], [0.05, 0.10, 0.15], rtol=1e-15)
    assert np.isnan(ds["load"].values[5])  # obstacle: the load is unknown
    np.testing.assert_allclose(ds["pressure"].values, 10340.0, rtol=1e-15)
    np.testing.assert_allclose(ds["radius"].values, 0.0127, rtol=1e-15)
    np.testing.assert_allclose(
        ds["tip_deflection"].values[[0, 1, 5]], [8.1e-3, 18.3e-3, 17e-3], rtol=1e-15
    )
    assert np.isnan(ds["tip_deflection"].values[2])
    np.testing.assert_allclose(ds["position"].values[3:], [0.0, 0.0254, 0.0], rtol=1e-15)
    assert ds["collapsed"].dtype == bool
    assert ds["collapsed"].values.tolist() == [False, False, True, False, False, False]
    assert ds["step"].values.tolist() == [0, 1, 2, 0, 0, 0]  # markers share their step
    assert ds["load"].attrs["units"] == "N" and ds["load"].attrs["source_column"] == "load_N"
    assert ds["deflection"].attrs["units"] == "m"
    assert ds.attrs["source"] == str(path)
    assert ds.attrs["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()


def test_optional_columns_absent_give_nan(write_csv, table):
    header, data = table.without("tip_deflection_mm")
    keep = [i for i, h in enumerate(header) if h not in ("position_cm", "deflection_mm")]
    header = [header[i] for i in keep]
    data = [[r[i] for i in keep] for r in data if r[3] != "obstacle"]
    ds = load(write_csv(header, data))
    for name in ("tip_deflection", "position", "deflection"):
        assert np.isnan(ds[name].values).all()
        assert ds[name].attrs["source_column"] == ""


@pytest.mark.parametrize(
    ("old", "new", "scale", "quantity"),
    [
        ("load_N", "load_g", 1e-3 * G0, "load"),
        ("load_N", "load_gf", 1e-3 * G0, "load"),
        ("pressure_kPa", "pressure_psi", PSI, "pressure"),
        ("length_m", "length_cm", 1e-2, "length"),
        ("length_m", "length_in", 0.0254, "length"),
        ("radius_mm", "radius_cm", 1e-2, "radius"),
        ("tip_deflection_mm", "tip_deflection_in", 0.0254, "tip_deflection"),
    ],
)
def test_units_convert_to_si(write_csv, old, new, scale, quantity, table):
    data = table.rows()
    i = table.col(old)
    for k, r in enumerate(data):  # a plausible value in the new unit (1.5 psi = 10.34 kPa)
        if r[i]:
            r[i] = f"{(1.5 if quantity != 'length' else 0.25) + 0.01 * k:.2f}"
        r[table.col("position_cm")] = "0" if r[table.col("position_cm")] else ""
    ds = load(write_csv(table.renamed(old, new), data))
    raw = np.array([float(r[i]) if r[i] else np.nan for r in data])
    np.testing.assert_allclose(ds[quantity].values, raw * scale, rtol=1e-14)
    assert ds[quantity].attrs["source_column"] == new


def test_dataframe_and_parquet_inputs(tmp_path, table):
    frame = pd.read_csv(pd.io.common.StringIO(table.text()))
    ds = load(frame)
    assert ds.attrs["source"] == "<DataFrame>"
    np.testing.assert_allclose(ds["load"].values[:3], [0.05, 0.10, 0.15])
    pytest.importorskip("pyarrow")
    path = tmp_path / "data.parquet"
    frame.to_parquet(path)
    ds2 = load(path)
    xr.testing.assert_equal(ds.drop_attrs(), ds2.drop_attrs())


def test_blank_lines_keep_row_numbers(write_csv, table):
    text = table.text().splitlines()
    text.insert(3, "")  # a blank line after data row 2 (CSV row 3)
    bad = text[5].split(",")  # CSV row 6 now holds ROWS[3]
    bad[table.col("load_N")] = "abc"
    text[5] = ",".join(bad)
    with pytest.raises(DataError, match="row 6, column 'load_N': not a finite number: 'abc'"):
        load(write_csv(text="\n".join(text) + "\n"))


def test_explicit_step_column(write_csv, table):
    header = [*table.header, "step"]
    data = [[*r, s] for r, s in zip(table.rows(), ["0", "1", "2", "0", "0", "0"], strict=True)]
    ds = load(write_csv(header, data))
    assert ds["step"].values.tolist() == [0, 1, 2, 0, 0, 0]
    data[1][-1] = "0"  # step 0 twice with different loads
    with pytest.raises(DataError, match=r"row 3, column 'step': rows of step 0 .* different"):
        load(write_csv(header, data))
    data[1][-1], data[2][-1] = "2", "1"
    with pytest.raises(DataError, match="row 4, column 'step': step 1 follows step 2"):
        load(write_csv(header, data))
    data[1][-1], data[2][-1] = "1", "x"
    with pytest.raises(DataError, match="row 4, column 'step': must be an integer"):
        load(write_csv(header, data))


# --- the error cases of the issue -----------------------------------------------------------


def test_missing_required_column(write_csv, table):
    header, data = table.without("pressure_kPa")
    path = write_csv(header, data)
    with pytest.raises(
        DataError,
        match=r"row 1, column 'pressure_<unit>': missing required "
        r"column 'pressure_<unit>'",
    ) as err:
        load(path)
    assert str(path) in str(err.value)
    assert (err.value.row, err.value.column) == (1, "pressure_<unit>")
    header, data = table.without("scene")
    with pytest.raises(DataError, match="row 1, column 'scene': missing required column"):
        load(write_csv(header, data))


def test_a_table_without_a_collapsed_column_records_deflections_only(write_csv, table):
    # a scene that records deflections only needs no collapse column: every row held
    header, data = table.without("collapsed")
    ds = load(write_csv(header, data))
    assert ds.attrs["collapse_observed"] == 0
    assert not ds["collapsed"].values.any()


def test_unknown_unit(write_csv, table):
    with pytest.raises(DataError, match="row 1, column 'length_furlongz': unknown unit"):
        load(write_csv(table.renamed("length_m", "length_furlongz")))


def test_unit_of_wrong_kind(write_csv, table):
    with pytest.raises(
        DataError, match="row 1, column 'length_kPa': unit 'kPa' is of the wrong kind for length"
    ):
        load(write_csv(table.renamed("length_m", "length_kPa")))
    with pytest.raises(DataError, match=r"column 'pressure_mm': .*wrong kind"):
        load(write_csv(table.renamed("pressure_kPa", "pressure_mm")))


def test_bare_quantity_without_unit(write_csv, table):
    with pytest.raises(DataError, match="column 'length' needs a unit suffix"):
        load(write_csv(table.renamed("length_m", "length")))


def test_same_quantity_twice(write_csv, table):
    header = [*table.header, "length_cm"]
    data = [[*r, "35.7"] for r in table.rows()]
    with pytest.raises(DataError, match="both 'length_m' and 'length_cm' give length"):
        load(write_csv(header, data))


def test_non_numeric_value(write_csv, table):
    data = table.rows()
    data[2][table.col("length_m")] = "0.35x"
    path = write_csv(rows=data)
    with pytest.raises(
        DataError,
        match=re.escape(f"{path}, row 4, column 'length_m': not a finite number: '0.35x'"),
    ):
        load(path)
    data[2][table.col("length_m")] = "inf"
    with pytest.raises(DataError, match="row 4, column 'length_m': not a finite number"):
        load(write_csv(rows=data))


def test_negative_value(write_csv, table):
    data = table.rows()
    data[1][table.col("load_N")] = "-0.1"
    with pytest.raises(DataError, match=r"row 3, column 'load_N': negative value -0\.1 N"):
        load(write_csv(rows=data))
    data = table.rows()
    data[0][table.col("pressure_kPa")] = "0"
    with pytest.raises(DataError, match=r"row 2, column 'pressure_kPa': zero .* must be > 0"):
        load(write_csv(rows=data))


def test_unknown_construction(write_csv, table):
    data = table.rows()
    data[4][table.col("construction")] = "curved"
    with pytest.raises(
        DataError,
        match="row 6, column 'construction': unknown construction "
        "'curved'; allowed: everted, straight",
    ):
        load(write_csv(rows=data))


def test_unknown_scene(write_csv, table):
    data = table.rows()
    data[0][table.col("scene")] = "load_swep"
    with pytest.raises(
        DataError,
        match=r"row 2, column 'scene': unknown scene 'load_swep'.*did you mean 'load_sweep'",
    ):
        load(write_csv(rows=data))


def test_sweep_continues_after_collapse(write_csv, table):
    data = table.rows()
    extra = list(data[2])
    extra[table.col("load_N")], extra[table.col("collapsed")] = "0.16", "0"
    data.insert(3, extra)  # CSV row 5, after the collapse at row 4
    with pytest.raises(
        DataError,
        match="row 5, column 'collapsed': specimen 'S1' \\(load_sweep"
        "\\) continues after it collapsed at row 4",
    ):
        load(write_csv(rows=data))


def test_collapse_only_on_some_rows_of_a_step(write_csv, table):
    data = table.rows()
    data[4][table.col("collapsed")] = "1"  # second marker of the profile step
    with pytest.raises(DataError, match=r"row 6, column 'collapsed': step 0 .* some rows only"):
        load(write_csv(rows=data))


def test_pressure_in_wrong_unit_warns(write_csv, table):
    data = table.rows()
    for r in data:
        r[table.col("pressure_kPa")] = "10.34"
    path = write_csv(table.renamed("pressure_kPa", "pressure_Pa"), data)
    with pytest.warns(
        DataWarning,
        match=r"row 2, column 'pressure_Pa': pressure 10.34 Pa .* "
        r"was it given in the wrong unit",
    ):
        ds = load(path)
    assert ds.sizes["obs"] == table.n  # it still loads, in full
    for r in data:
        r[table.col("pressure_kPa")] = "10340"
    with pytest.warns(DataWarning, match="outside the plausible range"):
        load(write_csv(rows=data))


# --- further checks -------------------------------------------------------------------------


def test_every_problem_is_reported_at_once(write_csv, table):
    data = table.rows()
    data[0][table.col("load_N")] = "heavy"
    data[3][table.col("scene")] = "profil"
    data[5][table.col("collapsed")] = "maybe"
    with pytest.raises(DataError) as err:
        load(write_csv(rows=data))
    assert [(p.row, p.column) for p in err.value.problems] == [
        (2, "load_N"),
        (5, "scene"),
        (7, "collapsed"),
    ]
    assert "2 more problem(s)" in str(err.value)


def test_scene_specific_requirements(write_csv, table):
    data = table.rows()
    data[0][table.col("load_N")] = ""
    with pytest.raises(
        DataError, match="row 2, column 'load_N': load is required on 'load_sweep' rows"
    ):
        load(write_csv(rows=data))
    data = table.rows()
    data[5][table.col("tip_deflection_mm")] = ""
    with pytest.raises(
        DataError,
        match="row 7, column 'tip_deflection_mm': obstacle rows need the imposed tip deflection",
    ):
        load(write_csv(rows=data))
    data = table.rows()
    data[0][table.col("radius_mm")] = ""
    with pytest.raises(DataError, match="row 2, column 'radius_mm': radius is required"):
        load(write_csv(rows=data))


def test_marker_checks(write_csv, table):
    data = table.rows()
    data[4][table.col("deflection_mm")] = ""
    with pytest.raises(
        DataError,
        match="row 6, column 'deflection_mm': a marker row with a position needs a deflection",
    ):
        load(write_csv(rows=data))
    data = table.rows()
    data[4][table.col("position_cm")] = "30"
    with pytest.raises(
        DataError,
        match=r"row 6, column 'position_cm': marker position 30 cm "
        r"lies beyond the tube length 0\.254 m",
    ):
        load(write_csv(rows=data))
    header, data = table.without("deflection_mm")
    with pytest.raises(DataError, match="'position_cm' needs a 'deflection_<unit>' column"):
        load(write_csv(header, data))


def test_collapsed_values(write_csv, table):
    data = table.rows()
    for r, v in zip(data, ["false", "FALSE", "true", "0", "no", "0"], strict=True):
        r[table.col("collapsed")] = v
    assert load(write_csv(rows=data))["collapsed"].values.tolist() == [
        False,
        False,
        True,
        False,
        False,
        False,
    ]
    data[0][table.col("collapsed")] = ""
    with pytest.raises(
        DataError, match="row 2, column 'collapsed': must be 0/1 or true/false, got an empty cell"
    ):
        load(write_csv(rows=data))


def test_ragged_rows_and_empty_files(write_csv, table):
    text = table.text() + "LDPE,everted,S9\n"
    with pytest.raises(DataError, match="row 8: has 3 fields, the header has 13"):
        load(write_csv(text=text))
    with pytest.raises(DataError, match="row 1: the file is empty"):
        load(write_csv(text=""))
    with pytest.raises(DataError, match="no data rows"):
        load(write_csv(rows=[]))


def test_unrecognized_columns_warn_and_notes_pass(write_csv, table):
    header = [*table.header, "notes", "temperature_C"]
    data = [[*r, "fine", "21"] for r in table.rows()]
    with pytest.warns(DataWarning, match="ignored unrecognized column.*'temperature_C'"):
        ds = load(write_csv(header, data))
    assert "notes" not in ds and "temperature_C" not in ds


def test_missing_file_and_wrong_type(tmp_path):
    with pytest.raises(FileNotFoundError):
        load(tmp_path / "nope.csv")
    with pytest.raises(TypeError, match=r"path or a pandas\.DataFrame"):
        load(42)


# --- materials ------------------------------------------------------------------------------

MATERIALS = "material,tensile_modulus_MPa\nLDPE,227\nnylon,495\n"


def test_load_materials_and_join(write_csv):
    mats = load_materials(write_csv(text=MATERIALS, name="m.csv"))
    assert mats["tensile_modulus"].sel(material="nylon").item() == pytest.approx(495e6)
    assert mats["tensile_modulus"].attrs["units"] == "Pa"
    ds = load(write_csv(), materials=mats)
    np.testing.assert_allclose(
        ds["tensile_modulus"].values, [227e6, 227e6, 227e6, 495e6, 495e6, 227e6]
    )
    with pytest.warns(DataWarning, match="no tensile modulus for material.*'nylon'"):
        ds = load(
            write_csv(),
            materials=write_csv(text="material,tensile_modulus_GPa\nLDPE,0.227\n", name="m2.csv"),
        )
    assert np.isnan(ds["tensile_modulus"].values[3])
    assert ds["tensile_modulus"].values[0] == pytest.approx(227e6)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("material,modulus_MPa\nLDPE,227\n", "missing required column 'tensile_modulus_<unit>'"),
        ("material,tensile_modulus_mm\nLDPE,227\n", "column 'tensile_modulus_mm': .*wrong kind"),
        ("material,tensile_modulus_MPa\nLDPE,-227\n", "row 2, .*negative value"),
        ("material,tensile_modulus_MPa\nLDPE,soft\n", "row 2, .*not a finite number"),
        (
            "material,tensile_modulus_MPa\nLDPE,227\nLDPE,230\n",
            "row 3, column 'material': material 'LDPE' repeats row 2",
        ),
        ("material,tensile_modulus_MPa\nLDPE,\n", "row 2, .*the tensile modulus is required"),
    ],
)
def test_materials_errors(write_csv, text, match):
    with pytest.raises(DataError, match=match):
        load_materials(write_csv(text=text, name="m.csv"))
