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
