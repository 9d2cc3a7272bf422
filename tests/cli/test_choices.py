"""The command line's choices are those of the modules that own them, and its command list."""

import argparse

import pytest

from evertcal import bench, cli
from evertcal.calib import design_core, fit, model
from evertcal.calib import predict as pr
from evertcal.cli import args as cli_args
from evertcal.cli import predict as predict_cmd
from evertcal.forward import _validate


def _subparsers(parser):
    (action,) = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    return action.choices


def _choices(command, dest):
    sub = _subparsers(cli.build_parser())[command]
    (action,) = [a for a in sub._actions if a.dest == dest]
    return tuple(action.choices)


@pytest.mark.parametrize(
    ("command", "dest", "owner"),
    [
        ("forward", "law", _validate.LAWS),
        ("calibrate", "law", _validate.LAWS),
        ("calibrate", "collapse_law", model.COLLAPSE_LAWS),
        ("calibrate", "sampler", fit.SAMPLERS),
        ("allowable", "solve_for", pr.SOLVE_FOR),
        ("sbc", "law", (*model.COLLAPSE_LAWS, "both")),
        ("bench", "what", bench.NAMES),
        ("design", "goal", design_core.GOALS),
    ],
)
def test_choices_are_the_owners(command, dest, owner):
    assert _choices(command, dest) == tuple(owner)


def test_prediction_conditions_are_the_predict_modules():
    assert predict_cmd.CONDITIONS == pr.CONDITIONS


def test_beam_quantities_are_units_kinds():
    from evertcal.datasets.units import KINDS

    assert {kind for kind, _ in cli_args._BEAM.values()} <= set(KINDS)


def test_every_command_is_in_the_one_list():
    names = set(_subparsers(cli.build_parser()))
    assert names == {
        "forward",
        "bench",
        "calibrate",
        "compare",
        "demo",
        "predict",
        "allowable",
        "contact",
        "report",
        "sbc",
        "sweep",
        "study",
        "design",
    }
    # each module of the list registers its own commands, and no module is left out
    import pkgutil

    modules = {m.name for m in pkgutil.iter_modules(cli.__path__)} - {"args"}
    assert modules == {m.__name__.rsplit(".", 1)[1] for m in cli.COMMANDS}


def test_a_wrong_choice_names_the_owners_values(capsys):
    with pytest.raises(SystemExit) as err:
        cli.main(["sbc", "--law", "nope"])
    assert err.value.code == 2
    assert "'load', 'displacement', 'both'" in capsys.readouterr().err


def test_building_the_parser_imports_no_model_code():
    import subprocess
    import sys

    code = (
        "import sys; from evertcal.cli import build_parser; build_parser(); "
        "print(sorted(m for m in ('evertcal.calib.model', 'pymc', 'xarray', 'dask') "
        "if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
