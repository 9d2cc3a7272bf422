"""Self-weight in the data: a row's weight_per_length, or the material's areal density."""

from __future__ import annotations

import math

import numpy as np
import pytest

from evertcal.datasets import DataError, DataWarning, load, load_materials
from evertcal.datasets.schema import LAYERS, MATERIAL_QUANTITIES, QUANTITIES, si_factor

G0 = 9.80665
# the seed's LDPE: about 920 kg/m^3 (a handbook value) times the 50.8 um wall
LDPE_AREAL = 920.0 * 50.8e-6  # kg/m^2, 46.7 g/m^2
MATERIALS = f"material,tensile_modulus_MPa,areal_density_g/m^2\nLDPE,227,{LDPE_AREAL * 1e3}\n"


def _with_column(table, name, cells):
    header = [*table.header, name]
    rows = [[*r, c] for r, c in zip(table.rows(), cells, strict=True)]
    return header, rows


def test_seed_ldpe_everted_weighs_about_0p07_newton_per_metre(write_csv, table):
    assert LDPE_AREAL * 1e3 == pytest.approx(46.7, abs=0.05)
    mats = write_csv(text=MATERIALS + "nylon,495,\n", name="m.csv")
    with pytest.warns(DataWarning, match=r"row 5: self-weight neglected .*'nylon'"):
        ds = load(write_csv(), materials=mats)
    assert ds.attrs["self_weight"] == "from areal density; neglected on 2 row(s)"
    R = 0.0127
    want = LDPE_AREAL * G0 * 2 * math.pi * R * LAYERS["everted"]
    assert LAYERS == {"everted": 2, "straight": 1}
    assert want == pytest.approx(0.073, abs=5e-4)  # the "about 0.07 N/m"
    w = ds["weight_per_length"].values
    ldpe = ds["material"].values == "LDPE"
    np.testing.assert_allclose(w[ldpe], want, rtol=1e-13)
    # nylon (straight) has no areal density here: its rows are neglected, and it says so
    assert (w[~ldpe] == 0).all()
    assert ds["weight_per_length"].attrs["units"] == "N/m"


def test_straight_tube_carries_one_layer(write_csv, table):
    mats = write_csv(
        text="material,tensile_modulus_MPa,areal_density_g_m2\nLDPE,227,50\n", name="m.csv"
    )
    rows = table.rows()
    c = table.col("construction")
    for r in rows:
        r[0], r[c] = "LDPE", "straight"
    ds = load(write_csv(rows=rows), materials=mats)
    np.testing.assert_allclose(
        ds["weight_per_length"].values, 50e-3 * G0 * 2 * math.pi * 0.0127 * 1, rtol=1e-13
    )
    assert ds.attrs["self_weight"] == "from areal density"


def test_no_weight_given_is_neglected(write_csv):
    ds = load(
        write_csv(),
        materials=write_csv(
            text="material,tensile_modulus_MPa\nLDPE,227\nnylon,495\n", name="m.csv"
        ),
    )
    assert (ds["weight_per_length"].values == 0).all()
    assert ds.attrs["self_weight"] == "neglected"
    assert "areal_density" not in load_materials(
        write_csv(text="material,tensile_modulus_MPa\nLDPE,227\n", name="m2.csv")
    )
    assert load(write_csv()).attrs["self_weight"] == "neglected"


@pytest.mark.parametrize(
    ("column", "scale"),
    [
        ("weight_per_length_N/m", 1.0),
        ("weight_per_length_N_m", 1.0),
        ("weight_per_length_mN/m", 1e-3),
        ("weight_per_length_g/m", 1e-3 * G0),
        ("weight_per_length_g_m", 1e-3 * G0),
    ],
)
def test_rows_give_their_own_weight(write_csv, table, column, scale):
    cells = ["0.07", "0.07", "0.07", "0.2", "0.2", "0.05"]
    ds = load(write_csv(*_with_column(table, column, cells)))
    np.testing.assert_allclose(
        ds["weight_per_length"].values, np.array(cells, dtype=float) * scale, rtol=1e-14
    )
    assert ds.attrs["self_weight"] == "given per row"
    assert ds["weight_per_length"].attrs["source_column"] == column


def test_a_rows_own_weight_wins_over_the_areal_density(write_csv, table):
    cells = ["0.05", "", "0", "0.2", "0.2", ""]
    mats = write_csv(text=MATERIALS + "nylon,495,100\n", name="m.csv")
    ds = load(write_csv(*_with_column(table, "weight_per_length_N/m", cells)), materials=mats)
    everted = LDPE_AREAL * G0 * 2 * math.pi * 0.0127 * 2
    np.testing.assert_allclose(
        ds["weight_per_length"].values, [0.05, everted, 0.0, 0.2, 0.2, everted], rtol=1e-13
    )
    assert ds.attrs["self_weight"] == "given per row and from areal density"


def test_rows_left_without_weight_beside_others_warn(write_csv, table):
    cells = ["0.07", "0.07", "0.07", "", "", "0.07"]
    with pytest.warns(
        DataWarning, match=r"row 5: self-weight neglected \(w = 0\) on 2 row\(s\).*'nylon'"
    ):
        ds = load(write_csv(*_with_column(table, "weight_per_length_N/m", cells)))
    assert ds.attrs["self_weight"] == "given per row; neglected on 2 row(s)"
    assert ds["weight_per_length"].values[3] == 0


def test_areal_density_units():
    q = MATERIAL_QUANTITIES["areal_density"]
    for unit in ("g/m^2", "g_m2", "g/m**2", "kg_m2"):
        assert si_factor(q, unit) == pytest.approx(1e-3 if unit.startswith("g") else 1.0)
    assert si_factor(q, "oz/yd^2") == pytest.approx(0.028349523125 / 0.9144**2)
    # a suffix pint reads as it stands keeps pint's meaning
    assert si_factor(QUANTITIES["pressure"], "mm_Hg") == pytest.approx(133.322387415)


@pytest.mark.parametrize(
    ("column", "cell", "match"),
    [
        (
            "weight_per_length_N",
            "0.07",
            r"row 1, column 'weight_per_length_N': unit 'N' is of the wrong kind for "
            r"weight_per_length.*a force per length \(N/m\) or a mass per length",
        ),
        (
            "weight_per_length_g_m2",
            "0.07",
            r"column 'weight_per_length_g_m2': unit 'g_m2' is of the wrong kind",
        ),
        (
            "weight_per_length_N/furlongz",
            "0.07",
            r"column 'weight_per_length_N/furlongz': unknown unit 'N/furlongz'",
        ),
        (
            "weight_per_length_N/m",
            "-0.07",
            r"row 2, column 'weight_per_length_N/m': negative value -0.07 N/m: "
            r"weight_per_length must be >= 0",
        ),
        (
            "weight_per_length_N/m",
            "heavy",
            r"row 2, column 'weight_per_length_N/m': not a finite number: 'heavy'",
        ),
        (
            "weight_per_length",
            "0.07",
            r"column 'weight_per_length' needs a unit suffix, e.g. 'weight_per_length_N/m'",
        ),
    ],
)
def test_weight_per_length_errors(write_csv, table, column, cell, match):
    cells = ["0.07"] * table.n
    cells[0] = cell
    with pytest.raises(DataError, match=match):
        load(write_csv(*_with_column(table, column, cells)))


@pytest.mark.parametrize(
    ("text", "match"),
    [
        (
            "material,tensile_modulus_MPa,areal_density_g_m\nLDPE,227,46.7\n",
            r"row 1, column 'areal_density_g_m': unit 'g_m' is of the wrong kind for areal_density",
        ),
        (
            "material,tensile_modulus_MPa,areal_density_N/m^2\nLDPE,227,46.7\n",
            r"column 'areal_density_N/m\^2': unit 'N/m\^2' is of the wrong kind",
        ),
        (
            "material,tensile_modulus_MPa,areal_density_g/m^2\nLDPE,227,-46.7\n",
            r"row 2, column 'areal_density_g/m\^2': negative value -46.7 g/m\^2: "
            r"areal_density must be > 0",
        ),
        (
            "material,tensile_modulus_MPa,areal_density_g/m^2\nLDPE,227,0\n",
            r"row 2, column 'areal_density_g/m\^2': zero 0 g/m\^2: areal_density must be > 0",
        ),
        (
            "material,tensile_modulus_MPa,areal_density_g/m^2\nLDPE,227,thin\n",
            r"row 2, column 'areal_density_g/m\^2': not a finite number: 'thin'",
        ),
        (
            "material,tensile_modulus_MPa,areal_density_g/m^2,areal_density_g_m2\nLDPE,227,46.7,46.7\n",
            r"both 'areal_density_g/m\^2' and 'areal_density_g_m2' give areal_density",
        ),
    ],
)
def test_areal_density_errors(write_csv, text, match):
    with pytest.raises(DataError, match=match):
        load_materials(write_csv(text=text, name="m.csv"))


def test_materials_table_carries_areal_density(write_csv):
    mats = load_materials(write_csv(text=MATERIALS + "nylon,495,\n", name="m.csv"))
    assert mats["areal_density"].attrs["units"] == "kg/m^2"
    assert mats["areal_density"].sel(material="LDPE").item() == pytest.approx(LDPE_AREAL)
    assert np.isnan(mats["areal_density"].sel(material="nylon").item())
    # the dataset from load_materials joins as the file does
    with pytest.warns(DataWarning, match="self-weight neglected"):
        ds_a = load(write_csv(), materials=mats)
    with pytest.warns(DataWarning, match="self-weight neglected"):
        ds_b = load(
            write_csv(), materials=write_csv(text=MATERIALS + "nylon,495,\n", name="m2.csv")
        )
    np.testing.assert_array_equal(ds_a["weight_per_length"], ds_b["weight_per_length"])


def _bundled_with_weight(tmp_path):
    """The bundled load-sweep rows with a weight_per_length column (LDPE everted only)."""
    import pandas as pd

    from evertcal.datasets import default_path

    frame = pd.read_csv(default_path())
    small = frame[frame["scene"] == "load_sweep"].copy()
    everted = (small["material"] == "LDPE") & (small["construction"] == "everted")
    small["weight_per_length_N/m"] = np.where(everted, 0.073, 0.0)
    path = tmp_path / "weighted.csv"
    small.to_csv(path, index=False)
    return path, small


def test_the_model_data_take_a_table_with_weight(tmp_path):
    from evertcal.calib.model import Settings, build_model, prepare
    from evertcal.datasets import default_materials_path

    path, small = _bundled_with_weight(tmp_path)
    ds = load(path, default_materials_path())
    assert ds.attrs["self_weight"] == "given per row"
    np.testing.assert_allclose(ds["weight_per_length"].values, small["weight_per_length_N/m"])
    plain_path = tmp_path / "plain.csv"
    small.drop(columns="weight_per_length_N/m").to_csv(plain_path, index=False)
    data = prepare(ds)
    plain = prepare(load(plain_path, default_materials_path()))
    # the weight is carried beside the plain table's data, which it leaves unchanged; the
    # model uses it only under Settings(self_weight="data") (tests/calib/test_physics.py)
    weight_keys = {"weight", "weight_held", "weight_collapsed", "lo_weighted", "hi_weighted"}
    for term in ("tip", "collapse"):
        assert getattr(data, term).keys() == getattr(plain, term).keys()
        for key, value in getattr(data, term).items():
            if key not in weight_keys:
                np.testing.assert_array_equal(value, getattr(plain, term)[key])
    assert np.any(data.tip["weight"] > 0) and not np.any(plain.tip["weight"])
    off, plain_model = build_model(data, Settings()), build_model(plain, Settings())
    point = off.initial_point()
    assert off.compile_logp()(point) == plain_model.compile_logp()(point)


@pytest.mark.slow
def test_calibrate_runs_on_a_table_with_weight(tmp_path, capsys):
    import json

    from evertcal.cli import main
    from evertcal.datasets import default_materials_path

    path, _ = _bundled_with_weight(tmp_path)
    out = tmp_path / "run.nc"
    args = ["calibrate", str(path), "--materials", str(default_materials_path())]
    args += ["--out", str(out), "--draws", "100", "--tune", "100", "--chains", "2", "--json"]
    assert main(args) == 0
    captured = capsys.readouterr()
    doc = json.loads(captured.out)
    assert "modulus[LDPE]" in doc["parameters"] and out.exists()
    # the table has weight but --self-weight was not given: the command and the run say so
    assert "self-weight neglected (w = 0 in the model, though the data give" in captured.err
    from evertcal.calib import fit, physics

    record = physics.run_record(fit.load_run(out))
    assert record["self_weight"] == "neglected" and "neglected" in record["loads"]
