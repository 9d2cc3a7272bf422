"""``evertcal calibrate`` reads the physics options into the model settings."""

import pytest

from evertcal import cli


def _args(*extra):
    return cli.build_parser().parse_args(["calibrate", "data.csv", "--out", "run.nc", *extra])


def test_self_weight_defaults_off_and_reads_data():
    assert _args().self_weight == "off"
    assert _args("--self-weight", "data").self_weight == "data"


def test_an_unknown_self_weight_is_refused(capsys):
    with pytest.raises(SystemExit):
        _args("--self-weight", "on")
    assert "invalid choice: 'on'" in capsys.readouterr().err


def test_accuracies_are_read_with_their_units_into_si():
    args = _args("--pressure-accuracy", "0.345kPa", "--radius-accuracy", "0.1mm")
    assert args.pressure_accuracy == pytest.approx(345.0, rel=1e-12)
    assert args.radius_accuracy == pytest.approx(1e-4, rel=1e-12)
    assert _args().pressure_accuracy == 0.0 and _args().radius_accuracy == 0.0


def test_an_accuracy_of_the_wrong_kind_is_refused(capsys):
    with pytest.raises(SystemExit):
        _args("--pressure-accuracy", "0.3mm")
    assert "--pressure-accuracy" in capsys.readouterr().err
