"""The report's validation-against-the-seed and provenance sections."""

from __future__ import annotations

import platform
from datetime import UTC, datetime
from importlib.metadata import PackageNotFoundError, version

from .html import table
from .report_common import fmt_mean
from .seed_validation import seed_validation_rows

__all__ = ["provenance_section", "validation_section"]


def validation_section(ds) -> str:
    """Each number the seed reports beside the same number from the data."""
    rows = []
    for r in seed_validation_rows(ds):
        unit = r["unit"]
        seed = f"{r['seed']:.4g} {unit}"
        if r["here"] is None:
            here, diff = "-", "-"
        else:
            here = fmt_mean(r["here"], r["se"], unit=unit)
            diff = fmt_mean(r["here"] - r["seed"], r["se"], unit=unit)
        group = ", ".join(x for x in (r["material"], r["construction"]) if x)
        rows.append([r["quantity"], r["scene"], group, r["at"], seed, here, diff, r["note"]])
    return (
        table(
            ["quantity", "scene", "group", "at", "seed", "here ± s.e.", "here - seed", "from"],
            rows,
            left=4,
        )
        + '<p class="note">"here": the same number computed from these data, ± its standard '
        "error over the steps, sweeps or markers it averages (± inf from a single one). Errors "
        "are of eq. 1 at the tensile modulus, as in the seed; collapse percentages are the swept "
        "variable at the collapsed step over its theoretical value, and the averages over all "
        "experiments are mean collapse factors (Q L / pi p R^3 at collapse); collapse "
        "displacements are the tip deflections at the last held step. Relative obstacle errors "
        "are sum |error| / sum |deflection| per step, a definition the seed does not state.</p>"
    )


def _version(pkg: str) -> str:
    try:
        return version(pkg)
    except PackageNotFoundError:
        return "not installed"


def provenance_section(runs: dict, ds, extra: dict | None) -> str:
    """Versions, settings, data hash and dates."""
    rows = [
        ["report created (UTC)", datetime.now(UTC).isoformat(timespec="seconds")],
        ["data", ds.attrs.get("source", "")],
        ["data SHA-256", ds.attrs.get("sha256", "")],
        ["python", platform.python_version()],
    ]
    pkgs = ("evertcal", "numpy", "scipy", "xarray", "pymc", "pytensor", "arviz", "nutpie")
    rows += [[pkg, _version(pkg)] for pkg in (*pkgs, "matplotlib")]
    rows += [[k, v] for k, v in (extra or {}).items()]
    for n, t in runs.items():
        same = t.attrs.get("data_sha256", "") == ds.attrs.get("sha256", "")
        rows += [
            [f"run {n}: created (UTC)", t.attrs.get("created_utc", "")],
            [f"run {n}: evertcal", t.attrs.get("evertcal_version", "")],
            [f"run {n}: settings", t.attrs.get("settings", "")],
            [f"run {n}: sampler", t.attrs.get("sampler", "")],
            [
                f"run {n}: data SHA-256",
                t.attrs.get("data_sha256", "") + ("" if same else " (not the data above)"),
            ],
        ]
    return table(["item", "value"], rows, left=2)
