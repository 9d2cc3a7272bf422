"""Load measurement and materials tables: validated, converted to SI, as xarray.

``load`` reads a tidy table (CSV, Parquet or a pandas DataFrame) in the schema
of :mod:`.schema`, checks it, converts every physical column to SI and returns
an :class:`xarray.Dataset` over one dimension, ``obs`` (one entry per row).
Units are converted here and nowhere else: everything downstream is SI.

Validation is all-or-nothing. Every problem found is collected, and if there
is any, one :class:`~.errors.DataError` is raised naming the file, the 1-based
row (the header is row 1) and the column of each; nothing is returned. Rows
are numbered as lines of the CSV file: a blank line still counts as a row (and
is skipped), and a record whose quoted field spans several lines is numbered
by its first line. For Parquet files and DataFrames, rows are numbered as if
the table were written to CSV with a header.
"""

from __future__ import annotations

import csv
import difflib
import hashlib
import io
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr

from .errors import DataError, DataWarning, Problem
from .schema import (
    CONSTRUCTIONS,
    IDENTITY_COLUMNS,
    LAYERS,
    MATERIAL_QUANTITIES,
    PASSTHROUGH_COLUMNS,
    PLAUSIBLE_PRESSURE,
    QUANTITIES,
    SCENES,
    STANDARD_GRAVITY,
    Quantity,
    si_factor,
    split_column,
)

__all__ = ["SCHEMA_VERSION", "load", "load_materials"]

SCHEMA_VERSION = "evertcal.datasets/1"
"""Written to the dataset's attrs; bumped when the layout of the dataset changes."""

_REQUIRED = ("load", "length", "pressure", "radius", "thickness")
_MISSING = frozenset({"", "na", "n/a", "nan", "null", "none"})
_SAME = " (rows with equal conditions form one step; a 'step' column can separate them)"
_TRUE = frozenset({"1", "1.0", "true", "t", "yes", "y"})
_FALSE = frozenset({"0", "0.0", "false", "f", "no", "n"})


@dataclass
class _Table:
    """A table as text: header, records and their 1-based row numbers."""

    source: str
    header: list[str]
    records: list[list[str]]
    rows: np.ndarray
    sha256: str

    def column(self, index: int) -> np.ndarray:
        return np.array([rec[index].strip() for rec in self.records], dtype=object)


@dataclass
class _Column:
    """A recognized unit-suffixed column."""

    name: str
    index: int
    quantity: Quantity
    unit: str
    factor: float


def _source_name(path) -> str:
    return os.fspath(path)


def _read_csv(path: Path) -> _Table:
    raw = path.read_bytes()
    text = raw.decode("utf-8-sig")
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = [h.strip() for h in next(reader)]
    except StopIteration:
        raise DataError(
            str(path), [Problem(1, None, "the file is empty (no header row)")]
        ) from None
    records, rows, problems = [], [], []
    start = reader.line_num + 1
    for rec in reader:
        line, start = start, reader.line_num + 1
        if not any(cell.strip() for cell in rec):
            continue  # blank line
        if len(rec) != len(header):
            problems.append(
                Problem(line, None, f"has {len(rec)} fields, the header has {len(header)}")
            )
            continue
        records.append(rec)
        rows.append(line)
    if problems:
        raise DataError(str(path), problems)
    return _Table(
        str(path),
        header,
        records,
        np.asarray(rows, dtype=np.int64),
        hashlib.sha256(raw).hexdigest(),
    )


def _cell_text(value) -> str:
    if value is None or (not isinstance(value, str) and pd.isna(value)):
        return ""
    return str(value)


def _from_frame(frame: pd.DataFrame, source: str) -> _Table:
    header = [str(c).strip() for c in frame.columns]
    records = [[_cell_text(v) for v in row] for row in frame.itertuples(index=False, name=None)]
    digest = hashlib.sha256(frame.to_csv(index=False).encode()).hexdigest()
    rows = np.arange(2, len(records) + 2, dtype=np.int64)
    return _Table(source, header, records, rows, digest)


def _read(data) -> _Table:
    """Read a path (CSV or Parquet) or a DataFrame into a text table."""
    if isinstance(data, pd.DataFrame):
        return _from_frame(data, "<DataFrame>")
    if not isinstance(data, (str, os.PathLike)):
        raise TypeError(f"expected a path or a pandas.DataFrame, got {type(data).__name__}")
    path = Path(data)
    if not path.is_file():
        raise FileNotFoundError(f"no such data file: {path}")
    if path.suffix.lower() in (".parquet", ".pq"):
        table = _from_frame(pd.read_parquet(path), str(path))
        table.sha256 = hashlib.sha256(path.read_bytes()).hexdigest()
        return table
    return _read_csv(path)


def _suggest(value: str, allowed) -> str:
    close = difflib.get_close_matches(value, allowed, n=1)
    return f"; did you mean '{close[0]}'?" if close else ""


def _header(
    table: _Table, quantities: dict[str, Quantity], required_text, required_q, optional_text=()
):
    """Recognize the columns; return (text columns, unit columns, ignored names)."""
    problems: list[Problem] = []
    text: dict[str, int] = {}
    units: dict[str, _Column] = {}
    ignored: list[str] = []
    seen: dict[str, int] = {}
    for i, name in enumerate(table.header):
        if name in seen:
            problems.append(Problem(1, name, f"duplicate column (also column {seen[name] + 1})"))
            continue
        seen[name] = i
        if name in required_text or name in optional_text:
            text[name] = i
            continue
        try:
            parsed = split_column(name, quantities)
        except ValueError as exc:
            problems.append(Problem(1, name, str(exc)))
            continue
        if parsed is None:
            if name.lower() not in PASSTHROUGH_COLUMNS:
                ignored.append(name)
            continue
        quantity, unit = parsed
        if quantity.name in units:
            other = units[quantity.name].name
            problems.append(
                Problem(1, name, f"both '{other}' and '{name}' give {quantity.name}; keep one")
            )
            continue
        try:
            factor = si_factor(quantity, unit)
        except ValueError as exc:
            problems.append(Problem(1, name, str(exc)))
            continue
        units[quantity.name] = _Column(name, i, quantity, unit, factor)
    for name in required_text:
        if name not in text:
            problems.append(Problem(1, name, f"missing required column '{name}'"))
    for qname in required_q:
        if qname not in units and not any(
            p.column and p.column.startswith(qname + "_") for p in problems
        ):
            si = quantities[qname].si_unit
            problems.append(
                Problem(
                    1,
                    f"{qname}_<unit>",
                    f"missing required column '{qname}_<unit>' (for example '{qname}_{si}')",
                )
            )
    if ("position" in units) != ("deflection" in units):
        have, need = (
            ("position", "deflection") if "position" in units else ("deflection", "position")
        )
        problems.append(
            Problem(
                1,
                units[have].name,
                f"marker column '{units[have].name}' needs a '{need}_<unit>' column beside it",
            )
        )
    if problems:
        raise DataError(table.source, problems)
    return text, units, ignored


def _numbers(strings: np.ndarray):
    """Parse text to float: (values, missing, bad) with NaN where missing or bad."""
    lowered = np.array([s.lower() for s in strings], dtype=object)
    missing = np.isin(lowered, list(_MISSING))
    values = pd.to_numeric(
        pd.Series(np.where(missing, None, strings), dtype=object), errors="coerce"
    ).to_numpy(dtype=np.float64, na_value=np.nan, copy=True)
    bad = ~missing & ~np.isfinite(values)
    values[bad] = np.nan
    return values, missing, bad


def _physical(table: _Table, col: _Column, problems: list[Problem]):
    """Parse, check and convert one unit-suffixed column: (SI values, missing mask)."""
    strings = table.column(col.index)
    values, missing, bad = _numbers(strings)
    for i in np.flatnonzero(bad):
        problems.append(
            Problem(int(table.rows[i]), col.name, f"not a finite number: '{strings[i]}'")
        )
    q = col.quantity
    if q.lower is not None:
        with np.errstate(invalid="ignore"):
            low = values <= q.lower if q.strict else values < q.lower
        for i in np.flatnonzero(low):
            what = "negative value" if values[i] < 0 else "zero"
            op = ">" if q.strict else ">="
            problems.append(
                Problem(
                    int(table.rows[i]),
                    col.name,
                    f"{what} {strings[i]} {col.unit}: {q.name} must be {op} {q.lower:g} {col.unit}",
                )
            )
    return values * col.factor, missing


def _identity(table: _Table, text: dict[str, int], problems: list[Problem]):
    out = {}
    for name in IDENTITY_COLUMNS:
        values = table.column(text[name])
        if name in ("construction", "scene"):
            values = np.array([v.lower() for v in values], dtype=object)
            allowed = CONSTRUCTIONS if name == "construction" else SCENES
            for i in np.flatnonzero(~np.isin(values, allowed) & (values != "")):
                problems.append(
                    Problem(
                        int(table.rows[i]),
                        name,
                        f"unknown {name} '{values[i]}'; allowed: {', '.join(allowed)}"
                        + _suggest(values[i], allowed),
                    )
                )
        for i in np.flatnonzero(values == ""):
            problems.append(Problem(int(table.rows[i]), name, f"empty; every row needs a {name}"))
        out[name] = values
    return out


# identity columns with free-text labels (construction and scene have fixed vocabularies)
_LABELLED = ("material", "specimen")


def _label_key(label: str) -> str:
    """What a label looks like once printed and read back: no spaces, no case, NFKC."""
    import unicodedata

    return "".join(unicodedata.normalize("NFKC", label).casefold().split())


def _check_labels_and_duplicates(
    table: _Table, ident: dict, missing: dict, problems: list[Problem]
) -> None:
    """Refuse labels that would print alike, and rows that repeat another row exactly.

    Results are keyed by label (``modulus[LDPE]``): two materials ``LD PE`` and ``LDPE``,
    or two specimens ``S1`` and ``s1``, would be told apart by a space or a case a reader
    misses, so they are refused, naming both and where each first appears. A row whose
    every cell equals an earlier row's (the same specimen, scene, step and reading entered
    twice) is refused, naming both rows, if it carries a reading (a tip or marker
    deflection, or a tip slope): it would count that reading twice. A genuine repeat
    reading can say so in a ``note`` column, which makes the rows differ.
    """
    reading = ~(missing["tip_deflection"] & missing["deflection"] & missing["tip_slope"])
    for name in _LABELLED:
        first: dict[str, int] = {}
        seen: dict[str, str] = {}
        for i, label in enumerate(ident[name]):
            if label == "" or label in first:
                continue
            first[label] = i
            key = _label_key(label)
            other = seen.setdefault(key, label)
            if other != label:
                problems.append(
                    Problem(
                        int(table.rows[i]),
                        name,
                        f"{name} {label!r} would print like {name} {other!r} (first in row "
                        f"{int(table.rows[first[other]])}): they differ only in spaces or "
                        "case; use one spelling, or names that differ visibly",
                    )
                )
    earlier: dict[tuple, int] = {}
    for i, rec in enumerate(table.records):
        if not reading[i]:
            continue
        key = tuple(cell.strip() for cell in rec)
        if key in earlier:
            problems.append(
                Problem(
                    int(table.rows[i]),
                    None,
                    f"repeats row {int(table.rows[earlier[key]])} exactly (the same specimen, "
                    "scene, step and reading twice); remove one, or say in a 'note' column "
                    "why it is a second reading",
                )
            )
        else:
            earlier[key] = i


def _collapsed(table: _Table, index: int, problems: list[Problem]) -> np.ndarray:
    strings = table.column(index)
    out = np.zeros(len(strings), dtype=bool)
    for i, s in enumerate(strings):
        low = s.lower()
        if low in _TRUE:
            out[i] = True
        elif low not in _FALSE:
            got = f"'{s}'" if s else "an empty cell"
            problems.append(
                Problem(int(table.rows[i]), "collapsed", f"must be 0/1 or true/false, got {got}")
            )
    return out


def _key(row: tuple) -> tuple:
    return tuple(None if (isinstance(v, float) and np.isnan(v)) else v for v in row)


def _steps(table, ident, values, units, collapsed, step_index, problems) -> np.ndarray:
    """Step index of every row within its (material, construction, specimen, scene).

    Given explicitly by a ``step`` column, or else a new step starts whenever
    the conditions (load, length, pressure, radius, thickness, and on obstacle
    rows the imposed tip deflection) change. Also checks that no sweep
    continues after its tube collapsed.
    """
    n = len(table.records)
    groups: dict[tuple, list[int]] = {}
    for i in range(n):
        groups.setdefault(tuple(ident[c][i] for c in IDENTITY_COLUMNS), []).append(i)
    conditions = [
        _key(
            tuple(float(values[q][i]) for q in _REQUIRED)
            + ((float(values["tip_deflection"][i]),) if ident["scene"][i] == "obstacle" else ())
        )
        for i in range(n)
    ]
    steps = np.zeros(n, dtype=np.int64)
    hint = _SAME if step_index is None else ""
    if step_index is not None:
        strings = table.column(step_index)
        parsed, missing, bad = _numbers(strings)
        for i in range(n):
            if missing[i] or bad[i] or parsed[i] < 0 or parsed[i] != np.floor(parsed[i]):
                problems.append(
                    Problem(
                        int(table.rows[i]), "step", f"must be an integer >= 0, got '{strings[i]}'"
                    )
                )
        if problems:
            return steps
        steps[:] = parsed.astype(np.int64)
    for (_m, _c, specimen, scene), idx in groups.items():
        if step_index is None:
            s = 0
            for j, i in enumerate(idx):
                if j and conditions[i] != conditions[idx[j - 1]]:
                    s += 1
                steps[i] = s
        else:
            for j, i in enumerate(idx[1:], start=1):
                prev = idx[j - 1]
                if steps[i] < steps[prev]:
                    problems.append(
                        Problem(
                            int(table.rows[i]),
                            "step",
                            f"step {steps[i]} follows step {steps[prev]} of "
                            f"specimen '{specimen}' ({scene}); steps must not "
                            "go backwards",
                        )
                    )
                elif steps[i] == steps[prev] and conditions[i] != conditions[prev]:
                    problems.append(
                        Problem(
                            int(table.rows[i]),
                            "step",
                            f"rows of step {steps[i]} of specimen '{specimen}' "
                            f"({scene}) have different conditions",
                        )
                    )
        collapse_row = None
        for j, i in enumerate(idx):
            if collapse_row is None:
                if collapsed[i]:
                    collapse_row = i
                    prev = idx[j - 1] if j else None
                    if prev is not None and steps[prev] == steps[i]:
                        problems.append(
                            Problem(
                                int(table.rows[i]),
                                "collapsed",
                                f"step {steps[i]} of specimen '{specimen}' "
                                f"({scene}) is collapsed on some rows only{hint}",
                            )
                        )
                continue
            if steps[i] == steps[collapse_row]:
                if not collapsed[i]:
                    problems.append(
                        Problem(
                            int(table.rows[i]),
                            "collapsed",
                            f"step {steps[i]} of specimen '{specimen}' "
                            f"({scene}) is collapsed on some rows only{hint}",
                        )
                    )
                continue
            problems.append(
                Problem(
                    int(table.rows[i]),
                    "collapsed",
                    f"specimen '{specimen}' ({scene}) continues after it collapsed at row "
                    f"{table.rows[collapse_row]}; a collapsed tube ends its sweep (give a new "
                    "tube a new specimen name)",
                )
            )
            break
    return steps


def _check_rows(table, ident, values, missing, units, problems) -> None:
    """Per-row requirements that depend on the scene."""
    scene = ident["scene"]
    obstacle = scene == "obstacle"
    for qname in ("length", "pressure", "radius", "thickness"):
        col = units[qname]
        for i in np.flatnonzero(missing[qname]):
            problems.append(
                Problem(int(table.rows[i]), col.name, f"{qname} is required on every row")
            )
    load_col = units["load"]
    for i in np.flatnonzero(missing["load"] & ~obstacle):
        problems.append(
            Problem(
                int(table.rows[i]),
                load_col.name,
                f"load is required on '{scene[i]}' rows (only obstacle rows, "
                "where the load is unknown, may leave it empty)",
            )
        )
    tip = units.get("tip_deflection")
    tip_name = tip.name if tip else "tip_deflection_<unit>"
    for i in np.flatnonzero(obstacle & np.isnan(values["tip_deflection"])):
        problems.append(
            Problem(int(table.rows[i]), tip_name, "obstacle rows need the imposed tip deflection")
        )
    if "position" in units:
        pos, dfl = values["position"], values["deflection"]
        for i in np.flatnonzero(np.isnan(pos) != np.isnan(dfl)):
            has, lacks = (
                ("position", "deflection") if np.isnan(dfl[i]) else ("deflection", "position")
            )
            problems.append(
                Problem(
                    int(table.rows[i]),
                    units[lacks].name,
                    f"a marker row with a {has} needs a {lacks} too",
                )
            )
        length = values["length"]
        with np.errstate(invalid="ignore"):
            beyond = pos > length * (1 + 1e-9)
        col = units["position"]
        for i in np.flatnonzero(beyond):
            problems.append(
                Problem(
                    int(table.rows[i]),
                    col.name,
                    f"marker position {pos[i] / col.factor:g} {col.unit} lies "
                    f"beyond the tube length {length[i]:g} m",
                )
            )


def _pressure_warning(table, values, units) -> str | None:
    p = values["pressure"]
    lo, hi = PLAUSIBLE_PRESSURE
    with np.errstate(invalid="ignore"):
        odd = np.flatnonzero((p < lo) | (p > hi))
    if not odd.size:
        return None
    col, i = units["pressure"], odd[0]
    return (
        f"{table.source}, row {table.rows[i]}, column '{col.name}': pressure "
        f"{p[i] / col.factor:g} {col.unit} = {p[i]:g} Pa lies outside the plausible range "
        f"{lo:g} Pa to {hi:g} Pa for an inflated tube ({odd.size} row(s)); was it given "
        "in the wrong unit?"
    )


def _self_weight(table, ident, values, missing, mats, notes):
    """Per-row self-weight w in N/m, and how it was found (schema docstring, "Self-weight").

    The row's own value, else the material's areal density x g0 x 2 pi R x layers, else 0.
    """
    n = len(table.records)
    given = ~missing["weight_per_length"]
    w = np.where(given, values["weight_per_length"], 0.0)
    from_density = np.zeros(n, dtype=bool)
    if mats is not None and "areal_density" in mats:
        density = dict(
            zip(
                mats["material"].values.tolist(),
                mats["areal_density"].values.tolist(),
                strict=True,
            )
        )
        rho = np.array([density.get(m, np.nan) for m in ident["material"]], dtype=np.float64)
        layers = np.array([LAYERS.get(c, 0) for c in ident["construction"]], dtype=np.float64)
        from_density = ~given & np.isfinite(rho)
        circumference = 2.0 * np.pi * values["radius"]
        w = np.where(from_density, rho * STANDARD_GRAVITY * circumference * layers, w)
    neglected = ~given & ~from_density
    used = [
        label
        for label, mask in (("given per row", given), ("from areal density", from_density))
        if mask.any()
    ]
    if not used:
        return w, "neglected"
    how = " and ".join(used)
    if neglected.any():
        i = int(np.flatnonzero(neglected)[0])
        how += f"; neglected on {int(neglected.sum())} row(s)"
        notes.append(
            f"{table.source}, row {table.rows[i]}: self-weight neglected (w = 0) on "
            f"{int(neglected.sum())} row(s), from this one (material {ident['material'][i]!r}), "
            "while other rows have it: give their weight_per_length, or the material's "
            "areal density"
        )
    return w, how


def _materials_table(materials) -> xr.Dataset:
    return materials if isinstance(materials, xr.Dataset) else load_materials(materials)


def load(path, materials=None) -> xr.Dataset:
    """Load a measurement table, validated and in SI units, as an xarray Dataset.

    Parameters
    ----------
    path : str, os.PathLike or pandas.DataFrame
        A CSV file (``.parquet`` / ``.pq`` files are read with pandas), or a
        DataFrame with the same columns. See :mod:`evertcal.datasets.schema`
        for the columns and units.
    materials : str, os.PathLike, pandas.DataFrame or xarray.Dataset, optional
        A materials table (see :func:`load_materials`). Its tensile modulus is
        joined onto every row as ``tensile_modulus`` (NaN for a material the
        table lacks, with a :class:`DataWarning`); its areal density, if it
        gives one, sets the self-weight of rows that do not give their own.

    Returns
    -------
    xarray.Dataset
        Dimension ``obs``, one entry per row, in file order. Coordinates:
        ``material``, ``construction``, ``specimen``, ``scene`` (str),
        ``step`` (int, the step index within specimen and scene) and ``row``
        (int, the row number in the file). Data variables, all float64 in SI:
        ``load`` [N], ``length`` [m], ``pressure`` [Pa], ``radius`` [m],
        ``thickness`` [m], ``tip_deflection`` [m], ``position`` [m],
        ``deflection`` [m] (NaN where empty or where the file lacks the
        column), ``weight_per_length`` [N/m] (the self-weight: the row's
        own value, else from the material's areal density, else 0; see
        :mod:`.schema`, "Self-weight"), ``collapsed`` (bool), and with
        ``materials`` also ``tensile_modulus`` [Pa]. ``attrs["self_weight"]``
        says how the weight was found (``"neglected"`` when it is 0
        everywhere). Each variable's attrs give ``units`` and
        the ``source_column`` it came from; the dataset's attrs give the
        ``source``, its ``sha256`` and the ``schema`` version. Write
        ``ds["load"]``: ``ds.load`` is xarray's method of that name.

    Raises
    ------
    DataError
        If anything is wrong; the message names the file, the row and the
        column of every problem found. Nothing is returned in that case.
    FileNotFoundError
        If ``path`` does not exist.

    Warns
    -----
    DataWarning
        For a pressure outside 100 Pa – 1 MPa (probably the wrong unit), for
        unrecognized columns (ignored) and for materials without a modulus.

    Notes
    -----
    A load given in a mass unit (``load_g``) is the weight of that mass:
    it is multiplied by standard gravity g0 = 9.80665 m/s^2.
    """
    table = _read(path)
    text, units, ignored = _header(
        table, QUANTITIES, IDENTITY_COLUMNS, _REQUIRED, ("step", "collapsed")
    )
    problems: list[Problem] = []
    ident = _identity(table, text, problems)
    n = len(table.records)
    values, missing = {}, {}
    for q in QUANTITIES:
        if q in units:
            values[q], missing[q] = _physical(table, units[q], problems)
        else:
            values[q], missing[q] = np.full(n, np.nan), np.ones(n, dtype=bool)
    # without a ``collapsed`` column the table records deflections only: every row is a
    # held step, and no collapse observation exists (``collapse_observed`` = 0)
    collapse_observed = "collapsed" in text
    if collapse_observed:
        collapsed = _collapsed(table, text["collapsed"], problems)
    else:
        collapsed = np.zeros(len(table.records), dtype=bool)
    _check_rows(table, ident, values, missing, units, problems)
    _check_labels_and_duplicates(table, ident, missing, problems)
    if not problems:
        steps = _steps(table, ident, values, units, collapsed, text.get("step"), problems)
    if problems:
        raise DataError(table.source, sorted(problems, key=lambda p: p.row))
    if not table.records:
        raise DataError(table.source, [Problem(1, None, "the table has no data rows")])

    notes = []
    if ignored:
        notes.append(
            f"{table.source}, row 1: ignored unrecognized column(s) {', '.join(map(repr, ignored))}"
        )
    pressure_note = _pressure_warning(table, values, units)
    if pressure_note:
        notes.append(pressure_note)
    mats = _materials_table(materials) if materials is not None else None
    values["weight_per_length"], self_weight = _self_weight(
        table, ident, values, missing, mats, notes
    )
    data_vars = {}
    for qname, q in QUANTITIES.items():
        attrs = {
            "units": q.si_unit,
            "long_name": q.description,
            "source_column": units[qname].name if qname in units else "",
        }
        if qname == "weight_per_length":
            attrs["self_weight"] = self_weight
        data_vars[qname] = ("obs", values[qname], attrs)
    data_vars["collapsed"] = ("obs", collapsed, {"long_name": "tube collapsed at this step"})
    if mats is not None:
        lookup = dict(
            zip(
                mats["material"].values.tolist(),
                mats["tensile_modulus"].values.tolist(),
                strict=True,
            )
        )
        absent = sorted(set(ident["material"]) - set(lookup))
        if absent:
            notes.append(
                f"{mats.attrs.get('source', '<materials>')}: no tensile modulus for "
                f"material(s) {', '.join(map(repr, absent))}; tensile_modulus is NaN "
                "for their rows"
            )
        modulus = np.array([lookup.get(m, np.nan) for m in ident["material"]], dtype=np.float64)
        data_vars["tensile_modulus"] = (
            "obs",
            modulus,
            {
                "units": "Pa",
                "long_name": "tensile Young's modulus (prior information)",
                "source_column": mats["tensile_modulus"].attrs.get("source_column", ""),
            },
        )
    coords = {name: ("obs", ident[name].astype(str)) for name in IDENTITY_COLUMNS}
    coords["step"] = ("obs", steps)
    coords["row"] = ("obs", table.rows.copy(), {"long_name": "row number in the source file"})
    ds = xr.Dataset(
        data_vars,
        coords=coords,
        attrs={
            "source": table.source,
            "sha256": table.sha256,
            "schema": SCHEMA_VERSION,
            "collapse_observed": int(collapse_observed),
            "self_weight": self_weight,
        },
    )
    for note in notes:
        warnings.warn(note, DataWarning, stacklevel=2)
    return ds


def load_materials(path) -> xr.Dataset:
    """Load a materials table: each material's tensile modulus, in Pa.

    Parameters
    ----------
    path : str, os.PathLike or pandas.DataFrame
        A table with columns ``material`` and ``tensile_modulus_<unit>``
        (a pressure unit, e.g. ``tensile_modulus_MPa``), one row per material,
        and optionally ``areal_density_<unit>`` (a mass per area, e.g.
        ``areal_density_g/m^2`` or ``areal_density_g_m2``; empty where not known).

    Returns
    -------
    xarray.Dataset
        Dimension ``material``; variable ``tensile_modulus`` [Pa], and
        ``areal_density`` [kg/m^2] when the table gives it. The seed's
        values (227 MPa LDPE, 495 MPa nylon) are prior information, not the
        effective bending modulus.

    Raises
    ------
    DataError
        For a missing column, a bad unit, a non-numeric or non-positive
        modulus or areal density, an empty or repeated material name.
    """
    table = _read(path)
    text, units, ignored = _header(table, MATERIAL_QUANTITIES, ("material",), ("tensile_modulus",))
    problems: list[Problem] = []
    names = table.column(text["material"])
    modulus, absent = _physical(table, units["tensile_modulus"], problems)
    col = units["tensile_modulus"]
    density_col = units.get("areal_density")
    if density_col is not None:
        density, _ = _physical(table, density_col, problems)
    first: dict[str, int] = {}
    for i, name in enumerate(names):
        row = int(table.rows[i])
        if not name:
            problems.append(Problem(row, "material", "empty; every row needs a material"))
        elif name in first:
            problems.append(
                Problem(row, "material", f"material '{name}' repeats row {first[name]}")
            )
        else:
            first[name] = row
        if absent[i]:
            problems.append(Problem(row, col.name, "the tensile modulus is required"))
    if problems:
        raise DataError(table.source, sorted(problems, key=lambda p: p.row))
    if ignored:
        warnings.warn(
            f"{table.source}, row 1: ignored unrecognized column(s) "
            f"{', '.join(map(repr, ignored))}",
            DataWarning,
            stacklevel=2,
        )
    data_vars = {
        "tensile_modulus": (
            "material",
            modulus,
            {"units": "Pa", "long_name": "tensile Young's modulus", "source_column": col.name},
        )
    }
    if density_col is not None:
        data_vars["areal_density"] = (
            "material",
            density,
            {
                "units": "kg/m^2",
                "long_name": "areal density of the wall (NaN where not known)",
                "source_column": density_col.name,
            },
        )
    return xr.Dataset(
        data_vars,
        coords={"material": names.astype(str)},
        attrs={"source": table.source, "sha256": table.sha256, "schema": SCHEMA_VERSION},
    )
