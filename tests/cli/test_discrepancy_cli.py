"""``evertcal calibrate --discrepancy``: its choices, its default, and the run's record of it."""

import argparse

import pytest

from evertcal import cli
from evertcal.calib import discrepancy, fit
from evertcal.cli import main


def _option(dest):
    (sub,) = [a for a in cli.build_parser()._actions if isinstance(a, argparse._SubParsersAction)]
    (action,) = [a for a in sub.choices["calibrate"]._actions if a.dest == dest]
    return action


def test_choices_are_the_modules_and_the_default_is_off():
    action = _option("discrepancy")
    assert tuple(action.choices) == discrepancy.DISCREPANCIES
    assert action.default == "none"


@pytest.mark.parametrize("kind", ["none", "hsgp"])
def test_calibrate_passes_the_choice_into_the_settings(
    monkeypatch, hand_run, short_data, tmp_path, kind
):
    seen = []

    def fake(ds, settings, **kw):
        seen.append(settings)
        return hand_run(draws=200)

    monkeypatch.setattr(fit, "calibrate", fake)
    out = tmp_path / "run.nc"
    args = ["calibrate", str(short_data), "--out", str(out), "--json"]
    assert main([*args, "--discrepancy", kind]) == 0
    assert seen[0].discrepancy == kind


def test_an_unknown_kind_is_refused_before_anything_runs(monkeypatch, short_data, tmp_path, capsys):
    monkeypatch.setattr(fit, "calibrate", lambda *a, **k: pytest.fail("sampled"))
    with pytest.raises(SystemExit):
        main(["calibrate", str(short_data), "--out", str(tmp_path / "r.nc"), "--discrepancy", "gp"])
    assert "invalid choice: 'gp'" in capsys.readouterr().err
