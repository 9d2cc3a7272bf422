"""Argument helpers shared by the subcommands: quantities with units, beam, --seed, --json.

Choices are not typed out here: :class:`Choices` reads them from the module that
owns them when argparse first needs them (checking a value, or ``--help``), so
building the parser imports nothing heavy. Add them with :func:`add_choice`,
which gives a metavar (argparse would otherwise list the choices, and import
their owner, while the parser is built) and lists them in the help instead.
"""

from __future__ import annotations

import argparse
import importlib

__all__ = [
    "Choices",
    "add_beam_args",
    "add_choice",
    "add_cluster_args",
    "add_group_args",
    "add_json",
    "add_max_draws",
    "add_seed",
    "positive_int",
    "quantity",
]


class Choices:
    """The allowed values of an option, read lazily from ``module.name`` (plus ``extra``).

    ``module`` is relative to the ``evertcal`` package, e.g. ``".calib.model"``.
    """

    def __init__(self, module: str, name: str, extra: tuple = ()):
        self.module, self.name, self.extra = module, name, tuple(extra)

    @property
    def values(self) -> tuple:
        """The owner's values (imported on first use), then ``extra``."""
        owner = importlib.import_module(self.module, package=__package__.rpartition(".")[0])
        return (*getattr(owner, self.name), *self.extra)

    def __contains__(self, value) -> bool:
        return value in self.values

    def __iter__(self):
        return iter(self.values)

    def __len__(self) -> int:
        return len(self.values)

    def __repr__(self) -> str:
        return f"Choices({self.module!r}, {self.name!r}, extra={self.extra!r})"


COLLAPSE_LAWS = Choices(".calib.model", "COLLAPSE_LAWS")
CURVATURE_LAWS = Choices(".forward._validate", "LAWS")
SAMPLERS = Choices(".calib.fit", "SAMPLERS")
DISCREPANCIES = Choices(".calib.discrepancy", "DISCREPANCIES")


def add_choice(
    p: argparse.ArgumentParser, *flags: str, choices: Choices, metavar: str, help: str = "", **kw
) -> None:
    """Add an option (or positional) whose values are ``choices``, listed in its help."""
    text = f"{help}; one of %(choices)s" if help else "one of %(choices)s"
    if "default" in kw:
        text += " (default %(default)s)"
    p.add_argument(*flags, choices=choices, metavar=metavar, help=text, **kw)


def quantity(kind: str, name: str):
    """An argparse ``type`` that reads a value with a unit (``"10.34kPa"``) into SI."""

    def convert(text: str) -> float:
        try:
            # imported when a value is read: the datasets package loads xarray
            from ..datasets.units import parse

            return parse(text, kind, name)
        except ValueError as err:
            raise argparse.ArgumentTypeError(str(err)) from None

    return convert


def positive_int(name: str):
    """An argparse ``type`` for an integer >= 1."""

    def convert(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{name} must be an integer >= 1, got {text!r}"
            ) from None
        if value < 1:
            raise argparse.ArgumentTypeError(f"{name} must be an integer >= 1, got {text!r}")
        return value

    return convert


_BEAM = {
    "load": ("force", "e.g. 0.155N or 15.8g"),
    "length": ("length", "e.g. 0.357m"),
    "pressure": ("pressure", "gauge, e.g. 10.34kPa"),
    "radius": ("length", "e.g. 12.7mm"),
    "thickness": ("length", "e.g. 0.0508mm"),
    "modulus": ("pressure", "e.g. 227MPa"),
}


def add_beam_args(
    p: argparse.ArgumentParser,
    names=("load", "length", "pressure", "radius", "thickness", "modulus"),
    *,
    required=True,
) -> None:
    """Add ``--load``, ``--length``, ... (those in ``names``) as quantities in SI units.

    ``required`` is True, False, or the set of names that are required.
    """
    for name in names:
        kind, example = _BEAM[name]
        need = required if isinstance(required, bool) else name in required
        p.add_argument(f"--{name}", type=quantity(kind, f"--{name}"), required=need, help=example)


def add_group_args(p: argparse.ArgumentParser) -> None:
    """Add the run file and its ``--material`` / ``--construction`` group."""
    p.add_argument("run", help="run file (netCDF) written by evertcal calibrate")
    p.add_argument("--material", required=True, help="a material of the run, e.g. LDPE")
    p.add_argument("--construction", required=True, help="a construction of the run, e.g. everted")


def add_seed(p: argparse.ArgumentParser, help: str = "random seed (default 0)") -> None:
    """Add ``--seed`` (an integer, default 0)."""
    p.add_argument("--seed", type=int, default=0, help=help)


def add_json(p: argparse.ArgumentParser, help: str = "print JSON in SI units") -> None:
    """Add ``--json``."""
    p.add_argument("--json", action="store_true", help=help)


def add_cluster_args(p: argparse.ArgumentParser, task: str) -> None:
    """Add ``--scheduler`` and ``--workers``: one ``task`` per dask task, as ``sweep`` runs."""
    p.add_argument(
        "--scheduler",
        default=None,
        help=f"address of a running dask scheduler (e.g. tcp://host:8786): one {task} per "
        "task on its workers",
    )
    p.add_argument(
        "--workers",
        type=positive_int("--workers"),
        default=None,
        help=f"a local dask cluster of N single-threaded worker processes, one {task} per "
        "task (compilation is single-threaded: 2 on 2 cores); default: one after the other "
        "in this process",
    )


def add_max_draws(p: argparse.ArgumentParser, type=int, help=None) -> None:
    """Add ``--max-draws``."""
    p.add_argument(
        "--max-draws", type=type, default=None, help=help or "use at most this many draws"
    )
