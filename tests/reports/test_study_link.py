"""The report's model-adequacy note points to the misspecification study's table in the README."""

from pathlib import Path

import xarray as xr

from evertcal.calib import adequacy
from evertcal.reports import sections_diagnostics as diag

README = Path(__file__).resolve().parents[2] / "README.md"


def test_the_adequacy_note_names_the_readme_section_with_the_study(monkeypatch):
    row = {"material": "LDPE", "construction": "everted", "n": 9, "flagged": False, "reasons": []}
    row |= {f"p_{k}": 0.5 for k in adequacy.STATISTICS}
    monkeypatch.setattr(adequacy, "check", lambda tree: [row])
    tree = xr.DataTree.from_dict(
        {"observed_data": xr.Dataset(), "posterior_predictive": xr.Dataset()}
    )
    html = diag._adequacy_table({"load": tree})
    assert f"&ldquo;{diag.STUDY_SECTION}&rdquo;" in html
    assert "evertcal study misspecification" in html
    headings = [line[3:].strip() for line in README.read_text().splitlines() if line[:3] == "## "]
    assert diag.STUDY_SECTION in headings
