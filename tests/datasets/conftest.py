"""Shared fixtures for the datasets tests: a small valid table and the default data."""

from __future__ import annotations

import copy
import csv
import io

import pytest

HEADER = [
    "material",
    "construction",
    "specimen",
    "scene",
    "load_N",
    "length_m",
    "pressure_kPa",
    "radius_mm",
    "thickness_mm",
    "tip_deflection_mm",
    "position_cm",
    "deflection_mm",
    "collapsed",
]

# A small valid table: a load sweep that collapses, a profile step with markers, an obstacle
# step (no load). Data row i is CSV row i + 2.
ROWS = [
    [
        "LDPE",
        "everted",
        "S1",
        "load_sweep",
        "0.05",
        "0.357",
        "10.34",
        "12.7",
        "0.0508",
        "8.1",
        "",
        "",
        "0",
    ],
    [
        "LDPE",
        "everted",
        "S1",
        "load_sweep",
        "0.10",
        "0.357",
        "10.34",
        "12.7",
        "0.0508",
        "18.3",
        "",
        "",
        "0",
    ],
    [
        "LDPE",
        "everted",
        "S1",
        "load_sweep",
        "0.15",
        "0.357",
        "10.34",
        "12.7",
        "0.0508",
        "",
        "",
        "",
        "1",
    ],
    [
        "nylon",
        "straight",
        "P1",
        "profile",
        "0.155",
        "0.254",
        "10.34",
        "12.7",
        "0.12",
        "",
        "0",
        "9.5",
        "0",
    ],
    [
        "nylon",
        "straight",
        "P1",
        "profile",
        "0.155",
        "0.254",
        "10.34",
        "12.7",
        "0.12",
        "",
        "2.54",
        "8.2",
        "0",
    ],
    [
        "LDPE",
        "everted",
        "O1",
        "obstacle",
        "",
        "0.305",
        "10.34",
        "12.7",
        "0.0508",
        "17",
        "0",
        "17.2",
        "0",
    ],
]


def csv_text(header=None, rows=None) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(HEADER if header is None else header)
    writer.writerows(ROWS if rows is None else rows)
    return buf.getvalue()


class Table:
    """The small valid table and ways to spoil it (tests cannot import conftest)."""

    header = HEADER
    n = len(ROWS)
    text = staticmethod(csv_text)

    @staticmethod
    def rows():
        return copy.deepcopy(ROWS)

    @staticmethod
    def col(name):
        return HEADER.index(name)

    @staticmethod
    def without(name):
        i = HEADER.index(name)
        return [h for j, h in enumerate(HEADER) if j != i], [
            [c for j, c in enumerate(r) if j != i] for r in ROWS
        ]

    @staticmethod
    def renamed(old, new):
        return [new if h == old else h for h in HEADER]


@pytest.fixture
def table():
    return Table()


@pytest.fixture
def write_csv(tmp_path):
    """Write a table (header, rows) to a CSV file and return its path."""

    def write(header=None, rows=None, name="data.csv", text=None):
        path = tmp_path / name
        path.write_text(csv_text(header, rows) if text is None else text, encoding="utf-8")
        return path

    return write


@pytest.fixture(scope="session")
def generated():
    """generate(seed=0): the default dataset and its truth, made once per session."""
    from evertcal.datasets.synthetic import generate

    return generate(seed=0)


@pytest.fixture(scope="session")
def default_ds():
    from evertcal.datasets import load_default

    return load_default()
