"""Labels that would print alike and exact duplicate rows are refused at load time (issue 15)."""

import pandas as pd
import pytest

from evertcal.datasets import DataError, default_path, load


@pytest.fixture
def frame():
    f = pd.read_csv(default_path())
    return f[f["scene"] == "load_sweep"].reset_index(drop=True)


def test_materials_differing_only_in_a_space_are_refused_naming_both(frame):
    f = frame.copy()
    nylon = f["material"] == "nylon"
    f.loc[nylon, "material"] = "LD PE"
    first_ldpe = int(f.index[f["material"] == "LDPE"][0]) + 2  # header is row 1
    first_bad = int(f.index[nylon][0]) + 2
    with pytest.raises(DataError, match=r"material 'LD PE' would print like material 'LDPE'") as e:
        load(f)
    msg = str(e.value)
    assert f"row {first_bad}" in msg and f"first in row {first_ldpe}" in msg
    assert msg.count("would print like") == 1  # once per label, not once per row


def test_specimens_differing_only_in_case_are_refused(frame):
    f = frame.copy()
    name = f["specimen"].iloc[-1]
    f.loc[f["specimen"] == name, "specimen"] = name.upper()
    f.loc[f.index[:2], "specimen"] = name  # the same sweep's first rows spelled the other way
    with pytest.raises(DataError, match=rf"specimen '{name.upper()}' would print like"):
        load(f)


def test_distinct_labels_still_load(frame):
    f = frame.copy()
    f.loc[f["material"] == "nylon", "material"] = "PET"
    ds = load(f)
    assert set(ds["material"].values.tolist()) == {"LDPE", "PET"}


def test_an_exact_duplicate_row_is_refused_naming_both_rows(frame):
    f = pd.concat([frame.iloc[:5], frame.iloc[[3]], frame.iloc[5:]], ignore_index=True)
    with pytest.raises(
        DataError, match=r"row 7: repeats row 5 exactly \(the same specimen, scene, step"
    ):
        load(f)


def test_duplicates_in_a_csv_are_numbered_as_lines(frame, tmp_path):
    path = tmp_path / "d.csv"
    lines = frame.to_csv(index=False).splitlines()
    path.write_text("\n".join([*lines[:3], lines[2], *lines[3:]]) + "\n")
    with pytest.raises(DataError, match=rf"{path}, row 4: repeats row 3 exactly"):
        load(path)


def test_a_second_reading_with_a_note_is_accepted(frame):
    f = pd.concat([frame.iloc[:4], frame.iloc[[3]], frame.iloc[4:]], ignore_index=True)
    f["note"] = ""
    f.loc[4, "note"] = "second reading"
    ds = load(f)
    assert ds.sizes["obs"] == len(frame) + 1
