"""``sweep`` warns where its grid leaves the calibrated range, as predict does (issue 15).

The command line's side: the warning comes before the sweep starts. The ``with_data``
fixture (tests/conftest.py) gives the hand-made run a known calibrated range.
"""

from evertcal.calib import fit
from evertcal.calib import sweep as sw
from evertcal.cli import main

# the grid of tests/calib/test_sweep_extrapolation.py; %s is the longest length, m
GRID = """material: LDPE
construction: everted
load: {start: 0.01, stop: 0.2, num: 5, unit: N}
length: {start: 0.25, stop: %s, num: 4, unit: m}
pressure: 10.34 kPa
radius: 12.7 mm
thickness: 0.0508 mm
"""


def test_cli_sweep_warns_before_sweeping(hand_run, with_data, tmp_path, monkeypatch, capsys):
    run = fit.save_run(with_data(hand_run()), tmp_path / "run.nc")
    grid = tmp_path / "grid.yaml"
    grid.write_text(GRID % "0.6")

    def interrupted(*a, **k):
        raise KeyboardInterrupt

    monkeypatch.setattr(sw, "make_client", lambda *a, **k: None)
    monkeypatch.setattr(sw, "_close", lambda c: None)
    monkeypatch.setattr(sw, "sweep", interrupted)
    code = main(["sweep", str(run), "--grid", str(grid), "--out", str(tmp_path / "s.zarr")])
    assert code == 130
    err = capsys.readouterr().err
    assert "WARNING: extrapolation: the grid's length 0.6 m is above the calibrated" in err
    assert err.index("WARNING") < err.index("interrupted")
