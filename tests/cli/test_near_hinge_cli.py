"""``evertcal calibrate --near-hinge``: the option reaches the model's settings."""

import pytest

from evertcal.calib import fit, model
from evertcal.cli import main


class _Stop(ValueError):
    pass


@pytest.mark.parametrize(("extra", "want"), [([], "scaled"), (["--near-hinge", "hinge"], "hinge")])
def test_near_hinge_option_sets_the_settings(
    monkeypatch, short_data, tmp_path, capsys, extra, want
):
    seen = {}

    def calibrate(ds, settings, **kwargs):
        seen["settings"] = settings
        raise _Stop("stopped before sampling")

    monkeypatch.setattr(fit, "calibrate", calibrate)
    argv = ["calibrate", str(short_data), "--out", str(tmp_path / "run.nc"), *extra]
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2 and "stopped before sampling" in capsys.readouterr().err
    assert seen["settings"].straight_near_hinge == want
    # the run records it: the settings are saved with every run
    assert seen["settings"].to_dict()["straight_near_hinge"] == want


def test_near_hinge_choices_are_the_models(capsys):
    with pytest.raises(SystemExit):
        main(["calibrate", "x.csv", "--out", "y.nc", "--near-hinge", "xi/f"])
    err = capsys.readouterr().err
    assert "invalid choice: 'xi/f'" in err
    for name in model.NEAR_HINGE:
        assert name in err
